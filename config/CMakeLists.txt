# config/: the project's configuration format (TOML), applied to Options structs through their
# Param tables. Not pure (reads files), so kept out of lock/ and sim/.
add_library(gl_config
  toml_config.cpp
)
target_include_directories(gl_config PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_config PUBLIC tomlplusplus::tomlplusplus fmt::fmt)

gl_add_test(NAME config_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/config_test.cpp
  LIBS gl_config)
