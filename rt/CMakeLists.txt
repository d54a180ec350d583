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
)

target_include_directories(gl_rt PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_rt PUBLIC gl_lock gl_sim fmt::fmt Threads::Threads)

gl_add_test(NAME rt_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/rt_spsc_ring_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_seqlock_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_histogram_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_schedule_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_loop_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/rt_sim_backend_test.cpp
  LIBS gl_rt)

# Its own executable: it interposes malloc and friends, which the sanitizers' own allocator
# also does (the two cannot coexist), so sanitizer builds leave it out.
if(NOT GUIDELOCK_SANITIZE AND NOT GUIDELOCK_TSAN)
  gl_add_test(NAME rt_allocation_tests
    SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/rt_allocation_test.cpp
    LIBS gl_rt)
endif()

gl_add_test(NAME rt_acquisition_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/rt_acquisition_test.cpp
  LIBS gl_rt)
