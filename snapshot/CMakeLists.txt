# snapshot/: full-rate snapshots around events: the HDF5 file format (write and read) and the
# directory with its retention bound (gl_snapshot_file, which the clients link), and the taker
# that copies windows out of the loop's history (gl_snapshot). Non-RT code; the RT side is
# rt/sample_history.hpp.
find_package(HDF5 REQUIRED COMPONENTS C)

# The file format and the directory: what a client needs to read a snapshot, without rt/.
add_library(gl_snapshot_file
  snapshot.cpp
  store.cpp
)
target_include_directories(gl_snapshot_file PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(gl_snapshot_file PRIVATE ${HDF5_INCLUDE_DIRS})
target_compile_definitions(gl_snapshot_file PRIVATE ${HDF5_DEFINITIONS})
target_link_libraries(gl_snapshot_file PUBLIC gl_lock fmt::fmt PRIVATE ${HDF5_C_LIBRARIES})

# The taker, which copies windows out of the RT loop's history into files.
add_library(gl_snapshot taker.cpp)
target_link_libraries(gl_snapshot PUBLIC gl_snapshot_file gl_rt gl_lock fmt::fmt)

# gl_setup: the acquisition test configures its controller as guidelockd does.
if("setup" IN_LIST GUIDELOCK_COMPONENTS)
  gl_add_test(NAME snapshot_tests
    SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/snapshot_files_test.cpp
    LIBS gl_snapshot gl_rt gl_setup)
endif()
if(TARGET snapshot_tests)
  # The test reads the files back with the HDF5 library itself, not only with read_hdf5().
  target_include_directories(snapshot_tests PRIVATE ${HDF5_INCLUDE_DIRS})
  target_link_libraries(snapshot_tests PRIVATE ${HDF5_C_LIBRARIES})
endif()
