# guidelock-sim: offline studies on the simulated cavity, one subcommand per file.
# To add a subcommand: write <name>.cpp defining add_<name>_command(), declare it in
# commands.hpp, list it in gl_studies and register it in main.cpp.
#
# gl_studies holds the study code (and the subcommands), so tests call the same functions the
# tool runs; the executable is main.cpp alone.
add_library(gl_studies
  common.cpp
  residual.cpp
  velocity_cmd.cpp
  campaign.cpp
  decel.cpp
  lock_campaign.cpp
  mc_study.cpp
  montecarlo.cpp
  robustness.cpp
  output.cpp
  plot_snapshot.cpp
)
target_include_directories(gl_studies PUBLIC ${PROJECT_SOURCE_DIR})
# gl_daemon: the campaigns configure the controller as guidelockd does (derive_from_backend).
target_link_libraries(gl_studies PUBLIC gl_sim gl_lock gl_rt gl_snapshot gl_config gl_version gl_daemon CLI11::CLI11
                                        nlohmann_json::nlohmann_json fmt::fmt Threads::Threads)

add_executable(guidelock-sim main.cpp)
target_link_libraries(guidelock-sim PRIVATE gl_studies)
install(TARGETS guidelock-sim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

gl_add_test(NAME studies_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/studies_montecarlo_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/studies_campaign_test.cpp
  LIBS gl_studies)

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
