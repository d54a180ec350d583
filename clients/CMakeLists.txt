# clients/: guidelockctl and the client library the benchmarks share.
add_library(gl_client client.cpp)
target_include_directories(gl_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_client PUBLIC gl_idl fmt::fmt)

add_executable(guidelockctl guidelockctl.cpp)
target_link_libraries(guidelockctl PRIVATE gl_client CLI11::CLI11 nlohmann_json::nlohmann_json)
install(TARGETS guidelockctl RUNTIME DESTINATION bin)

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
