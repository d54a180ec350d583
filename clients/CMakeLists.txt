# clients/: guidelockctl and the client library the benchmarks share.
add_library(gl_client client.cpp)
target_include_directories(gl_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_client PUBLIC gl_idl fmt::fmt)

add_executable(guidelockctl guidelockctl.cpp)
target_link_libraries(guidelockctl PRIVATE gl_client CLI11::CLI11 nlohmann_json::nlohmann_json)
install(TARGETS guidelockctl RUNTIME DESTINATION bin)
