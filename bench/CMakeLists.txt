# bench/: Google Benchmark programs. Figures come from here, never from timed unit tests.
if(NOT GUIDELOCK_BUILD_BENCH)
  return()
endif()

add_executable(guidelock-bench
  control_bench.cpp
)
target_link_libraries(guidelock-bench PRIVATE gl_lock gl_sim benchmark::benchmark benchmark::benchmark_main)
