# guidelock-sim: the offline studies (studies/) and the velocity calibration (setup/) on the
# simulated cavity, one subcommand per file. To add a subcommand: write <name>.cpp defining
# add_<name>_command(), declare it in commands.hpp, list it below and register it in main.cpp.
add_executable(guidelock-sim
  main.cpp
  common.cpp
  decel.cpp
  lock_campaign.cpp
  montecarlo.cpp
  output.cpp
  plot_snapshot.cpp
  residual.cpp
  robustness.cpp
  scale.cpp
  velocity_cmd.cpp
)
target_link_libraries(guidelock-sim PRIVATE gl_studies gl_setup gl_snapshot gl_version CLI11::CLI11
                                            nlohmann_json::nlohmann_json fmt::fmt)
install(TARGETS guidelock-sim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# The studies as a user runs them: the executable's JSON, plots and configuration snippet.
gl_add_test(NAME sim_cli_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/integration/sim_cli_test.cpp
  LIBS nlohmann_json::nlohmann_json)
if(TARGET sim_cli_tests)
  target_include_directories(sim_cli_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/integration)
  target_compile_definitions(sim_cli_tests PRIVATE GL_GUIDELOCK_SIM="$<TARGET_FILE:guidelock-sim>"
                                                   GL_GUIDELOCKD="$<TARGET_FILE:guidelockd>")
  add_dependencies(sim_cli_tests guidelock-sim guidelockd)
endif()
