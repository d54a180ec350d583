# daemon/: guidelockd, a thin executable over gl_daemon (start-up, supervisor, systemd
# notification, the DDS side), so the pieces are testable without the binary. The configuration
# it runs with comes from setup/.

add_library(gl_daemon
  app.cpp
  command_server.cpp
  dds_bridge.cpp
  log.cpp
  notify.cpp
  publisher.cpp
  snapshots.cpp
  supervisor.cpp
  tracked_state.cpp
)
target_include_directories(gl_daemon PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_daemon PUBLIC gl_setup gl_rt gl_snapshot gl_params gl_version gl_idl spdlog::spdlog
                                       nlohmann_json::nlohmann_json tomlplusplus::tomlplusplus)

add_executable(guidelockd main.cpp)
target_link_libraries(guidelockd PRIVATE gl_daemon CLI11::CLI11)
install(TARGETS guidelockd RUNTIME DESTINATION ${CMAKE_INSTALL_SBINDIR})

gl_add_test(NAME daemon_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/daemon_app_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/daemon_command_server_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/daemon_supervisor_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/daemon_client_table_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/daemon_log_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/daemon_snapshots_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/daemon_tracked_state_test.cpp
  LIBS gl_daemon)

# systemd/: the unit and the default configuration, installed with the binary. Every path follows
# the prefix of the install itself (cmake --install build --prefix P, or CMAKE_INSTALL_PREFIX),
# so they are worked out when installing, not when configuring:
#   binary         P/sbin/guidelockd                       (CMAKE_INSTALL_SBINDIR)
#   unit           P/lib/systemd/system/guidelockd.service (GUIDELOCK_INSTALL_UNIT_DIR overrides)
#   configuration  P/etc/guidelock/, /etc/guidelock/ for P = /usr   (GUIDELOCK_INSTALL_CONFIG_DIR overrides)
# with the unit's ExecStart and --config naming those. Packagers add DESTDIR, which moves the
# files but not the paths written into the unit.
set(GUIDELOCK_INSTALL_CONFIG_DIR "" CACHE PATH
    "Where the default configuration is installed (empty: from the install prefix)")
set(GUIDELOCK_INSTALL_UNIT_DIR "" CACHE PATH
    "Where guidelockd.service is installed (empty: PREFIX/lib/systemd/system)")
install(CODE "
  set(prefix \"\${CMAKE_INSTALL_PREFIX}\")
  set(config_dir \"${GUIDELOCK_INSTALL_CONFIG_DIR}\")
  if(NOT config_dir)
    if(prefix STREQUAL \"/usr\")
      set(config_dir \"/etc/guidelock\")
    else()
      set(config_dir \"\${prefix}/etc/guidelock\")
    endif()
  endif()
  set(unit_dir \"${GUIDELOCK_INSTALL_UNIT_DIR}\")
  if(NOT unit_dir)
    set(unit_dir \"\${prefix}/lib/systemd/system\")
  endif()
  set(GUIDELOCK_UNIT_EXEC \"\${prefix}/${CMAKE_INSTALL_SBINDIR}/guidelockd\")
  set(GUIDELOCK_UNIT_CONFIG \"\${config_dir}/guidelock.toml\")
  # ConfigurationDirectory= makes /etc/guidelock: only where the configuration is.
  if(config_dir STREQUAL \"/etc/guidelock\")
    set(GUIDELOCK_UNIT_CONFIG_DIRECTORY \"ConfigurationDirectory=guidelock\")
  else()
    set(GUIDELOCK_UNIT_CONFIG_DIRECTORY
        \"# (no ConfigurationDirectory=: the configuration is in \${config_dir}, not /etc)\")
  endif()
  configure_file(\"${PROJECT_SOURCE_DIR}/systemd/guidelockd.service.in\"
                 \"${CMAKE_CURRENT_BINARY_DIR}/install-unit/guidelockd.service\" @ONLY)
  file(INSTALL \"${CMAKE_CURRENT_BINARY_DIR}/install-unit/guidelockd.service\"
       DESTINATION \"\${unit_dir}\")
  # The configuration is the commissioners' once installed: a reinstall leaves an existing
  # guidelock.toml alone and puts the shipped one next to it as guidelock.toml.dist.
  file(INSTALL \"${PROJECT_SOURCE_DIR}/systemd/guidelock.toml\" DESTINATION \"\${config_dir}\"
       RENAME guidelock.toml.dist)
  set(cfg \"\$ENV{DESTDIR}\${config_dir}/guidelock.toml\")
  if(NOT EXISTS \"\${cfg}\")
    file(INSTALL \"${PROJECT_SOURCE_DIR}/systemd/guidelock.toml\" DESTINATION \"\${config_dir}\")
  else()
    message(STATUS \"Keeping: \${cfg} (the shipped one is guidelock.toml.dist)\")
  endif()
  # The network DDS configuration of docs/security.md, next to it.
  file(INSTALL \"${PROJECT_SOURCE_DIR}/config/cyclonedds-network.xml\"
       DESTINATION \"\${config_dir}\")
")

# The same unit pointing at the build tree, for `systemd-analyze verify` (it checks ExecStart).
set(GUIDELOCK_UNIT_EXEC "$<TARGET_FILE:guidelockd>")
set(GUIDELOCK_UNIT_CONFIG "${PROJECT_SOURCE_DIR}/systemd/guidelock.toml")
set(GUIDELOCK_UNIT_CONFIG_DIRECTORY "ConfigurationDirectory=guidelock")
configure_file(${PROJECT_SOURCE_DIR}/systemd/guidelockd.service.in
               ${CMAKE_CURRENT_BINARY_DIR}/guidelockd.service.gen.in @ONLY)
file(GENERATE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/test-unit/guidelockd.service
     INPUT ${CMAKE_CURRENT_BINARY_DIR}/guidelockd.service.gen.in)

gl_add_test(NAME daemon_process_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/integration/daemon_process_test.cpp
  LIBS Threads::Threads nlohmann_json::nlohmann_json)
if(TARGET daemon_process_tests)
  target_compile_definitions(daemon_process_tests PRIVATE GUIDELOCKD_PATH="$<TARGET_FILE:guidelockd>"
                                                          GL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(daemon_process_tests guidelockd)
endif()

if(GUIDELOCK_BUILD_TESTS)
  add_test(NAME install_into_a_prefix
           COMMAND bash ${PROJECT_SOURCE_DIR}/tests/integration/install_test.sh ${PROJECT_BINARY_DIR})
  add_test(NAME systemd_unit_verifies
           COMMAND bash ${PROJECT_SOURCE_DIR}/tests/integration/systemd_verify.sh
                   ${CMAKE_CURRENT_BINARY_DIR}/test-unit/guidelockd.service)
endif()
