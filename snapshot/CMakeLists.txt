# snapshot/: full-rate snapshots around events: the HDF5 file format (write and read), the
# directory with its retention bound, and the taker that copies windows out of the loop's
# history. Non-RT code; the RT side is rt/sample_history.hpp.
find_package(HDF5 REQUIRED COMPONENTS C)

add_library(gl_snapshot
  snapshot.cpp
  store.cpp
  taker.cpp
)
target_include_directories(gl_snapshot PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(gl_snapshot PRIVATE ${HDF5_INCLUDE_DIRS})
target_compile_definitions(gl_snapshot PRIVATE ${HDF5_DEFINITIONS})
target_link_libraries(gl_snapshot PUBLIC gl_rt gl_lock fmt::fmt PRIVATE ${HDF5_C_LIBRARIES})

# gl_setup: the acquisition test configures its controller as guidelockd does.
if("setup" IN_LIST GUIDELOCK_COMPONENTS)
  gl_add_test(NAME snapshot_tests
    SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/snapshot_test.cpp
    LIBS gl_snapshot gl_rt gl_setup)
endif()
if(TARGET snapshot_tests)
  # The test reads the files back with the HDF5 library itself, not only with read_hdf5().
  target_include_directories(snapshot_tests PRIVATE ${HDF5_INCLUDE_DIRS})
  target_link_libraries(snapshot_tests PRIVATE ${HDF5_C_LIBRARIES})
endif()
