# daemon/: guidelockd, a thin executable over gl_daemon (start-up, configuration, supervisor,
# systemd notification), so the pieces are testable without the binary.
include(GNUInstallDirs)

add_library(gl_daemon
  app.cpp
  config.cpp
  dds_bridge.cpp
  notify.cpp
  options.cpp
  supervisor.cpp
)
target_include_directories(gl_daemon PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_daemon PUBLIC gl_rt gl_config gl_idl spdlog::spdlog nlohmann_json::nlohmann_json
                                       tomlplusplus::tomlplusplus)

add_executable(guidelockd main.cpp)
target_link_libraries(guidelockd PRIVATE gl_daemon CLI11::CLI11)
install(TARGETS guidelockd RUNTIME DESTINATION ${CMAKE_INSTALL_SBINDIR})

gl_add_test(NAME daemon_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/daemon_config_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/daemon_supervisor_test.cpp
  LIBS gl_daemon)
if(TARGET daemon_tests)
  target_compile_definitions(daemon_tests PRIVATE GL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()

# systemd/: the unit and the default configuration, installed with the binary.
set(GUIDELOCK_CONFIG_DIR "/etc/guidelock" CACHE PATH "Where the default configuration is installed")
set(GUIDELOCK_SYSTEMD_UNIT_DIR "${CMAKE_INSTALL_PREFIX}/lib/systemd/system" CACHE PATH
    "Where guidelockd.service is installed")
set(GUIDELOCK_UNIT_EXEC "${CMAKE_INSTALL_FULL_SBINDIR}/guidelockd")
set(GUIDELOCK_UNIT_CONFIG "${GUIDELOCK_CONFIG_DIR}/guidelock.toml")
configure_file(${PROJECT_SOURCE_DIR}/systemd/guidelockd.service.in
               ${CMAKE_CURRENT_BINARY_DIR}/guidelockd.service @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/guidelockd.service
        DESTINATION ${GUIDELOCK_SYSTEMD_UNIT_DIR})
# The configuration is the commissioners' once installed: a reinstall leaves an existing
# guidelock.toml alone and puts the shipped one next to it as guidelock.toml.dist.
install(FILES ${PROJECT_SOURCE_DIR}/systemd/guidelock.toml DESTINATION ${GUIDELOCK_CONFIG_DIR}
        RENAME guidelock.toml.dist)
install(CODE "
  set(cfg \"\$ENV{DESTDIR}${GUIDELOCK_CONFIG_DIR}/guidelock.toml\")
  if(NOT EXISTS \"\${cfg}\")
    message(STATUS \"Installing: \${cfg}\")
    file(COPY_FILE \"${PROJECT_SOURCE_DIR}/systemd/guidelock.toml\" \"\${cfg}\")
  else()
    message(STATUS \"Keeping: \${cfg} (the shipped one is guidelock.toml.dist)\")
  endif()")
# The network DDS configuration of docs/security.md, next to it.
install(FILES ${PROJECT_SOURCE_DIR}/config/cyclonedds-network.xml
        DESTINATION ${GUIDELOCK_CONFIG_DIR})

# The same unit pointing at the build tree, for `systemd-analyze verify` (it checks ExecStart).
set(GUIDELOCK_UNIT_EXEC "$<TARGET_FILE:guidelockd>")
set(GUIDELOCK_UNIT_CONFIG "${PROJECT_SOURCE_DIR}/systemd/guidelock.toml")
configure_file(${PROJECT_SOURCE_DIR}/systemd/guidelockd.service.in
               ${CMAKE_CURRENT_BINARY_DIR}/guidelockd.service.gen.in @ONLY)
file(GENERATE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/test-unit/guidelockd.service
     INPUT ${CMAKE_CURRENT_BINARY_DIR}/guidelockd.service.gen.in)

gl_add_test(NAME daemon_process_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/integration/daemon_process_test.cpp
  LIBS Threads::Threads)
if(TARGET daemon_process_tests)
  target_compile_definitions(daemon_process_tests PRIVATE GUIDELOCKD_PATH="$<TARGET_FILE:guidelockd>"
                                                          GL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(daemon_process_tests guidelockd)
endif()

if(GUIDELOCK_BUILD_TESTS)
  add_test(NAME systemd_unit_verifies
           COMMAND bash ${PROJECT_SOURCE_DIR}/tests/integration/systemd_verify.sh
                   ${CMAKE_CURRENT_BINARY_DIR}/test-unit/guidelockd.service)
endif()
