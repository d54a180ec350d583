# setup/: from a configuration to a ready controller, loop and backend. The configuration file
# (every section, read the same way by guidelockd and the tools), the settings derived from the
# backend, the velocity calibration on the simulated cavity, and the whole-configuration check.
# Above lock/, sim/ and rt/; below daemon/ and studies/ (scripts/folder-graph).
add_library(gl_setup STATIC
  config.cpp
  options.cpp
  pipeline.cpp
  velocity_calibration.cpp
)
target_include_directories(gl_setup PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_setup PUBLIC gl_rt gl_snapshot gl_sim gl_lock gl_params gl_idl
                                      tomlplusplus::tomlplusplus fmt::fmt)
target_compile_options(gl_setup PRIVATE -ffp-contract=off)  # as gl_sim: the calibration's fits

gl_add_test(NAME setup_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/setup_config_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/setup_velocity_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/setup_key_names_test.cpp
  LIBS gl_setup)
if(TARGET setup_tests)
  target_compile_definitions(setup_tests PRIVATE GL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
