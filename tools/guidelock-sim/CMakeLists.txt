# guidelock-sim: offline studies on the simulated cavity, one subcommand per file.
# To add a subcommand: write <name>.cpp defining add_<name>_command(), declare it in
# commands.hpp, list it here and register it in main.cpp.
add_executable(guidelock-sim
  main.cpp
  common.cpp
  residual.cpp
)
target_link_libraries(guidelock-sim PRIVATE gl_sim gl_config CLI11::CLI11 nlohmann_json::nlohmann_json)
