# bench/: Google Benchmark programs. Figures come from here, never from timed unit tests.
# One executable, guidelock-bench; add sources to GUIDELOCK_BENCH_SOURCES.
# console-bench: guidelock-console's goals in a real browser (sample-to-pixel latency, frames
# per second, the console's CPU, the daemon's loop with and without it); prints JSON.
if(TARGET guidelock-console)
  file(GENERATE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/console-bench
       CONTENT "#!/usr/bin/env bash
# console-bench: the live console's goals, measured in Debian's chromium (see tests/console/).
export CYCLONEDDS_URI=\${CYCLONEDDS_URI:-file://${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml}
exec node ${PROJECT_SOURCE_DIR}/tests/console/console_browser_test.mjs $<TARGET_FILE:guidelockd> \\
  $<TARGET_FILE:guidelockctl> $<TARGET_FILE:guidelock-console> ${PROJECT_SOURCE_DIR}/clients/console/web --bench \"$@\"
"
       FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ
                        WORLD_EXECUTE)
endif()
# rt-latency SECONDS: the RT loop against cyclictest (a script; needs guidelockd, not Google
# Benchmark, so it is generated before the early return).
if(TARGET guidelockd)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS rt_latency.sh.in)
  file(READ ${CMAKE_CURRENT_SOURCE_DIR}/rt_latency.sh.in GL_RT_LATENCY_SCRIPT)
  string(REPLACE "@GUIDELOCKD@" "$<TARGET_FILE:guidelockd>" GL_RT_LATENCY_SCRIPT
         "${GL_RT_LATENCY_SCRIPT}")
  file(GENERATE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/rt-latency CONTENT "${GL_RT_LATENCY_SCRIPT}"
       FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ
                        WORLD_EXECUTE)
  if(GUIDELOCK_BUILD_TESTS)
    # It names itself with the daemon's version line (what guidelockd --version says).
    # Its summary and its JSON, from a one-second run (the figures are not judged here: that
    # is what the program is for). cyclictest needs the RT privileges: skipped without root.
    add_test(NAME rt_latency_output
             COMMAND bash -c "[ $(id -u) -eq 0 ] || exit 77; s=$(${CMAKE_CURRENT_BINARY_DIR}/rt-latency 1) && grep -q '^  guidelockd RT loop wake latency: p50 ' <<<\"$s\" && grep -q '^  cyclictest, same settings: ' <<<\"$s\" && j=$(${CMAKE_CURRENT_BINARY_DIR}/rt-latency 1 --json) && jq -e '.cyclictest.p99 >= 0 and (.goals | has(\"p99\"))' >/dev/null <<<\"$j\" || { echo \"summary: $s\"; echo \"json: $j\"; exit 1; }")
    set_tests_properties(rt_latency_output PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 120)
    add_test(NAME rt_latency_version
             COMMAND bash -c "v=$(${CMAKE_CURRENT_BINARY_DIR}/rt-latency --version) && d=$($<TARGET_FILE:guidelockd> --version) && [ \"$v\" = \"rt-latency \${d#guidelockd }\" ] || { echo \"rt-latency --version: '$v' (guidelockd: '$d')\"; exit 1; }")
  endif()
endif()
if(NOT GUIDELOCK_BUILD_BENCH)
  return()
endif()
set(GUIDELOCK_BENCH_SOURCES
  control_bench.cpp
  sim_bench.cpp
  dsk_bench.cpp
)
set(GUIDELOCK_BENCH_LIBS gl_lock gl_sim gl_rt)
add_executable(guidelock-bench ${GUIDELOCK_BENCH_SOURCES})
target_link_libraries(guidelock-bench PRIVATE ${GUIDELOCK_BENCH_LIBS} benchmark::benchmark
                      benchmark::benchmark_main)

# dds-roundtrip: command round trip next to ddsperf, and the loop's latency with telemetry on/off.
if(NOT TARGET guidelockd OR NOT TARGET gl_client)
  return()
endif()
add_executable(dds-roundtrip dds_roundtrip.cpp)
target_link_libraries(dds-roundtrip PRIVATE gl_client nlohmann_json::nlohmann_json)
target_compile_definitions(dds-roundtrip PRIVATE
  GL_GUIDELOCKD="$<TARGET_FILE:guidelockd>"
  GL_LOOPBACK_XML="${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml"
  GL_GUIDELOCK_PKI="${PROJECT_SOURCE_DIR}/tools/guidelock-pki/guidelock-pki")
add_dependencies(dds-roundtrip guidelockd)

# soak MINUTES [--json] [--check]: the daemon under a control room's load for MINUTES (operator
# cycling it, reliable readers, 100 commands/s from many ids, clients joining and leaving).
add_executable(soak soak.cpp)
target_link_libraries(soak PRIVATE gl_client nlohmann_json::nlohmann_json)
target_compile_definitions(soak PRIVATE
  GL_GUIDELOCKD="$<TARGET_FILE:guidelockd>"
  GL_LOOPBACK_XML="${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml")
target_include_directories(soak PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(soak guidelockd)
if(GUIDELOCK_BUILD_TESTS)
  # One minute of it in make test; the 30-minute run is reported in the notes (README).
  add_test(NAME soak_one_minute COMMAND soak 1 --check)
  set_tests_properties(soak_one_minute PROPERTIES TIMEOUT 300
    ENVIRONMENT "CYCLONEDDS_URI=file://${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml")
endif()

# drift MINUTES [--plant SPEC ...] [--json] [--check]: the daemon cycled while the plant's light
# level drifts (by default the laser x1 -> x0.7 -> x1.2): locks, attempts, faults, and the
# tracked T_max and H against the plant's truth after every lock.
add_executable(drift drift.cpp)
target_link_libraries(drift PRIVATE gl_client nlohmann_json::nlohmann_json fmt::fmt)
target_compile_definitions(drift PRIVATE
  GL_GUIDELOCKD="$<TARGET_FILE:guidelockd>"
  GL_LOOPBACK_XML="${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml")
target_include_directories(drift PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(drift guidelockd)

# snapshot-bench [--seconds S] [--json]: the snapshot goals (RT exec time off and on, a burst
# of 100 requests, a fetch over DDS).
add_executable(snapshot-bench snapshot_bench.cpp)
target_link_libraries(snapshot-bench PRIVATE gl_client nlohmann_json::nlohmann_json)
target_include_directories(snapshot-bench PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(snapshot-bench PRIVATE
  GL_GUIDELOCKD="$<TARGET_FILE:guidelockd>"
  GL_GUIDELOCKCTL="$<TARGET_FILE:guidelockctl>"
  GL_LOOPBACK_XML="${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml")
add_dependencies(snapshot-bench guidelockd guidelockctl)
