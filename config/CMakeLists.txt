# config/: the DDS configurations (loopback, network) and the build's version.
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
