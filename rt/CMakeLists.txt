# rt/: the real-time runtime: the loop, its pacing and overrun policy, thread setup, lock-free
# rings, statistics, and the device backends (one folder each).
add_library(gl_rt
  backend.cpp
  factory.cpp
  histogram.cpp
  loop.cpp
  options.cpp
  rt_thread.cpp
  thread_setup.cpp
  sim/sim_backend.cpp
  dsk/protocol.cpp
  dsk/custom_baud.cpp
  dsk/dsk_backend.cpp
  dsk/dsk_link.cpp
  dsk/hello_check.cpp
)

target_include_directories(gl_rt PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_rt PUBLIC gl_lock gl_sim fmt::fmt Threads::Threads)
# Boost.Asio (serial_port) and Boost.CRC are header-only in Debian's Boost 1.74.
find_package(Boost 1.74 REQUIRED)
target_link_libraries(gl_rt PRIVATE Boost::headers)

gl_add_test(NAME rt_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/rt_spsc_ring_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_seqlock_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_sample_history_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_histogram_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_schedule_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_loop_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_sim_backend_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_dsk_protocol_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_dsk_hello_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_dsk_backend_test.cpp
  LIBS gl_rt)

# The DSK bridge parser's fuzz target (tests/fuzz/), run for a bounded time by a seeded mutation
# driver, compiled together with the protocol under ASan and UBSan so that any read outside the
# parser's data aborts. `make fuzz` runs the same target under libFuzzer (clang).
if(GUIDELOCK_BUILD_TESTS AND NOT GUIDELOCK_TSAN)
  add_executable(dsk_fuzz_driver ${PROJECT_SOURCE_DIR}/tests/fuzz/dsk_fuzz_driver.cpp
                                 ${PROJECT_SOURCE_DIR}/tests/fuzz/dsk_parser_fuzz.cpp
                                 dsk/protocol.cpp)
  target_include_directories(dsk_fuzz_driver PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(dsk_fuzz_driver PRIVATE Boost::headers)
  target_compile_options(dsk_fuzz_driver PRIVATE -fsanitize=address,undefined
                                                 -fno-sanitize-recover=all -fno-omit-frame-pointer)
  target_link_options(dsk_fuzz_driver PRIVATE -fsanitize=address,undefined)
  add_test(NAME dsk_parser_fuzz COMMAND dsk_fuzz_driver --seconds 10 --seed 20261214)
endif()

# Its own executable: it interposes malloc and friends, which the sanitizers' own allocator
# also does (the two cannot coexist), so sanitizer builds leave it out.
if(NOT GUIDELOCK_SANITIZE AND NOT GUIDELOCK_TSAN AND "setup" IN_LIST GUIDELOCK_COMPONENTS)
  # (gl_snapshot comes later in the folder order: linked by name, resolved at generation.)
  # gl_setup: the tracking test configures its controller as guidelockd does.
  gl_add_test(NAME rt_allocation_tests
    SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/rt_allocation_test.cpp
    LIBS gl_rt gl_snapshot gl_setup)
endif()

# The controller configured as guidelockd configures it (gl_setup, a layer above: a test's link).
if("setup" IN_LIST GUIDELOCK_COMPONENTS)
  gl_add_test(NAME rt_acquisition_tests
    SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/rt_acquisition_test.cpp
    LIBS gl_rt gl_setup)
endif()
