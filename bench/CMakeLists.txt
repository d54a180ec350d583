# bench/: Google Benchmark programs. Figures come from here, never from timed unit tests.
# One executable, guidelock-bench; add sources to GUIDELOCK_BENCH_SOURCES.
if(NOT GUIDELOCK_BUILD_BENCH)
  return()
endif()
set(GUIDELOCK_BENCH_SOURCES
  sim_bench.cpp
)
set(GUIDELOCK_BENCH_LIBS gl_sim)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/control_bench.cpp AND TARGET gl_lock)
  list(APPEND GUIDELOCK_BENCH_SOURCES control_bench.cpp)
  list(APPEND GUIDELOCK_BENCH_LIBS gl_lock)
endif()
add_executable(guidelock-bench ${GUIDELOCK_BENCH_SOURCES})
target_link_libraries(guidelock-bench PRIVATE ${GUIDELOCK_BENCH_LIBS} benchmark::benchmark
                      benchmark::benchmark_main)
