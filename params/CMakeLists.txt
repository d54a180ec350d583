# params/: the parameter tables every module's Options publish (param_table.hpp), the TOML loader
# that applies a file's section through them, and the suggestion for a mistyped key. Below every
# other library; reads files, so kept out of lock/ and sim/ themselves.
add_library(gl_params STATIC
  suggest.cpp
  toml_loader.cpp
)
target_include_directories(gl_params PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_params PUBLIC tomlplusplus::tomlplusplus fmt::fmt)

gl_add_test(NAME params_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/params_toml_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/params_suggest_test.cpp
  LIBS gl_params)
