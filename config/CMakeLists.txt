# config/: the project's configuration format (TOML), applied to Options structs through their
# Param tables. Not pure (reads files), so kept out of lock/ and sim/.
add_library(gl_config
  toml_config.cpp
)
target_include_directories(gl_config PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_config PUBLIC tomlplusplus::tomlplusplus fmt::fmt)

# The build's version and git revision (config/version.hpp), regenerated at every build.
set(GL_VERSION_CPP ${CMAKE_CURRENT_BINARY_DIR}/version.cpp)
add_custom_target(gl_version_gen
  COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR} -DOUT=${GL_VERSION_CPP}
          -DVERSION=${PROJECT_VERSION} -P ${CMAKE_CURRENT_SOURCE_DIR}/version.cmake
  BYPRODUCTS ${GL_VERSION_CPP}
  COMMENT "guidelock version and git revision")
add_library(gl_version STATIC ${GL_VERSION_CPP})
add_dependencies(gl_version gl_version_gen)
target_include_directories(gl_version PUBLIC ${PROJECT_SOURCE_DIR})

gl_add_test(NAME config_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/config_test.cpp
  LIBS gl_config)
