# clients/: guidelockctl and the client library the benchmarks share.
add_library(gl_client client.cpp messages_json.cpp)
target_include_directories(gl_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_client PUBLIC gl_idl gl_version fmt::fmt nlohmann_json::nlohmann_json)

add_executable(guidelockctl guidelockctl.cpp)
target_link_libraries(guidelockctl PRIVATE gl_client gl_lock gl_snapshot_file CLI11::CLI11 nlohmann_json::nlohmann_json)
install(TARGETS guidelockctl RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# The client's local checks (no participant).
gl_add_test(NAME client_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/clients_client_test.cpp
  LIBS gl_client)

# guidelockd and guidelockctl over real Cyclone DDS on loopback.
gl_add_test(NAME dds_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/integration/dds_test.cpp
  LIBS gl_client nlohmann_json::nlohmann_json)
if(TARGET dds_tests)
  target_include_directories(dds_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/integration)
  target_compile_definitions(dds_tests PRIVATE GL_GUIDELOCKD="$<TARGET_FILE:guidelockd>"
                                               GL_GUIDELOCKCTL="$<TARGET_FILE:guidelockctl>")
  add_dependencies(dds_tests guidelockd guidelockctl)
endif()

# DDS Security on loopback: refusals of unusable files, roles. The PKIs (tools/guidelock-pki)
# are made once per ctest run by the fixture security_pki, not by every test process.
if(GUIDELOCK_BUILD_TESTS)
  set(GL_PKI ${PROJECT_SOURCE_DIR}/tools/guidelock-pki/guidelock-pki)
  set(GL_PKI_DIR ${CMAKE_CURRENT_BINARY_DIR}/security-pki)
  add_executable(security_tests ${PROJECT_SOURCE_DIR}/tests/integration/security_test.cpp)
  target_link_libraries(security_tests PRIVATE gl_client GTest::gtest GTest::gtest_main)
  target_include_directories(security_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/integration)
  target_compile_definitions(security_tests PRIVATE GL_GUIDELOCKD="$<TARGET_FILE:guidelockd>"
    GL_GUIDELOCKCTL="$<TARGET_FILE:guidelockctl>" GL_GUIDELOCK_PKI="${GL_PKI}"
    GL_SECURITY_PKI_DIR="${GL_PKI_DIR}")
  add_dependencies(security_tests guidelockd guidelockctl)
  gtest_discover_tests(security_tests DISCOVERY_TIMEOUT 60
    PROPERTIES ENVIRONMENT "CYCLONEDDS_URI=file://${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml"
               FIXTURES_REQUIRED security_pki
               # One cavity ("sectest", fixed by the shared PKIs): one daemon of it at a time.
               RESOURCE_LOCK guidelock_sectest)
  add_test(NAME security_pki_make
    COMMAND bash -c "set -e; rm -rf '${GL_PKI_DIR}'; p='${GL_PKI}'; d='${GL_PKI_DIR}'; \
$p --out $d/pki --cavities sectest; $p --out $d/other --cavities sectest; \
$p --out $d/domain7 --cavities sectest --domain 7; \
$p --out $d/expired --cavities sectest --not-before 20200101000000Z --not-after 20200102000000Z")
  set_tests_properties(security_pki_make PROPERTIES FIXTURES_SETUP security_pki)
  add_test(NAME security_pki_remove COMMAND ${CMAKE_COMMAND} -E rm -rf ${GL_PKI_DIR})
  set_tests_properties(security_pki_remove PROPERTIES FIXTURES_CLEANUP security_pki)
endif()

# Two test hosts in network namespaces joined by a veth pair (skipped where namespaces cannot be
# created): plain DDS, and DDS Security with a PKI from tools/guidelock-pki.
if(GUIDELOCK_BUILD_TESTS)
  foreach(mode plain secure)
    add_test(NAME netns_${mode}
             COMMAND bash ${PROJECT_SOURCE_DIR}/tests/integration/netns_test.sh ${mode}
                     $<TARGET_FILE:guidelockd> $<TARGET_FILE:guidelockctl> ${PROJECT_SOURCE_DIR})
    set_tests_properties(netns_${mode} PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 180
      ENVIRONMENT "CYCLONEDDS_URI=file://${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml")
  endforeach()
endif()

# A client on another vendor's DDS (Fast DDS), built from the same IDL.
if(GUIDELOCK_BUILD_TESTS)
  add_subdirectory(${PROJECT_SOURCE_DIR}/tests/interop ${CMAKE_CURRENT_BINARY_DIR}/interop)
endif()

# guidelock-console: the live console in the browser and /metrics (clients/console/).
find_package(prometheus-cpp CONFIG REQUIRED COMPONENTS core)
set(GL_CONSOLE_WEB ${CMAKE_CURRENT_SOURCE_DIR}/console/web)
set(GL_UPLOT ${GL_CONSOLE_WEB}/node_modules/uplot/dist)
if(NOT EXISTS ${GL_UPLOT}/uPlot.iife.min.js)
  message(FATAL_ERROR "uPlot is missing (${GL_UPLOT}): run scripts/install-deps (make build does)")
endif()
# path=url=content type, separated by |; text types are served as UTF-8.
set(GL_CONSOLE_ASSETS "${GL_CONSOLE_WEB}/index.html=/=text/html|\
${GL_CONSOLE_WEB}/console.js=/static/console.js=text/javascript|\
${GL_CONSOLE_WEB}/console.css=/static/console.css=text/css|\
${GL_UPLOT}/uPlot.iife.min.js=/static/uPlot.iife.min.js=text/javascript|\
${GL_UPLOT}/uPlot.min.css=/static/uPlot.min.css=text/css")
set(GL_CONSOLE_ASSET_FILES ${GL_CONSOLE_WEB}/index.html ${GL_CONSOLE_WEB}/console.js
  ${GL_CONSOLE_WEB}/console.css ${GL_UPLOT}/uPlot.iife.min.js ${GL_UPLOT}/uPlot.min.css)
add_custom_command(
  OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/console_assets.cpp
  COMMAND ${CMAKE_COMMAND} "-DFILES=${GL_CONSOLE_ASSETS}"
          -DOUT=${CMAKE_CURRENT_BINARY_DIR}/console_assets.cpp
          -P ${CMAKE_CURRENT_SOURCE_DIR}/console/embed.cmake
  VERBATIM
  DEPENDS ${GL_CONSOLE_ASSET_FILES} ${CMAKE_CURRENT_SOURCE_DIR}/console/embed.cmake
  COMMENT "Embedding the console's page")

add_library(gl_console_core console/trace_store.cpp console/model.cpp console/views.cpp
  console/metrics.cpp console/server.cpp ${CMAKE_CURRENT_BINARY_DIR}/console_assets.cpp)
target_link_libraries(gl_console_core PUBLIC gl_client gl_snapshot_file gl_lock prometheus-cpp::core Threads::Threads)

add_executable(guidelock-console console/main.cpp)
target_link_libraries(guidelock-console PRIVATE gl_console_core CLI11::CLI11)
install(TARGETS guidelock-console RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

gl_add_test(NAME console_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/clients_console_test.cpp
  LIBS gl_console_core)

# The console in a real browser (Debian's chromium driven by puppeteer-core), and its /metrics
# read by a Prometheus parser and cross-checked with guidelockctl status --json.
if(GUIDELOCK_BUILD_TESTS)
  add_test(NAME console_browser
           COMMAND node ${PROJECT_SOURCE_DIR}/tests/console/console_browser_test.mjs
                   $<TARGET_FILE:guidelockd> $<TARGET_FILE:guidelockctl>
                   $<TARGET_FILE:guidelock-console> ${GL_CONSOLE_WEB}
                   --screenshot ${CMAKE_CURRENT_BINARY_DIR}/console.png)
  add_test(NAME console_metrics
           COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/console/metrics_test.py
                   $<TARGET_FILE:guidelockd> $<TARGET_FILE:guidelockctl>
                   $<TARGET_FILE:guidelock-console>)
  set_tests_properties(console_browser console_metrics PROPERTIES TIMEOUT 300
    ENVIRONMENT "CYCLONEDDS_URI=file://${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml")
endif()
