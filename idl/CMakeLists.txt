# idl/: the DDS topic types (compiled once by idlc into this library) and the thin RAII layer over
# Cyclone's C API that the daemon and the clients share.
idlc_generate(TARGET gl_idl_types FILES guidelock.idl DEFAULT_EXTENSIBILITY final)

# The loopback-only configuration every program uses unless CYCLONEDDS_URI is set.
file(READ ${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml GL_LOOPBACK_XML)
configure_file(embedded_config.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/gen/idl/embedded_config.hpp @ONLY)

find_package(OpenSSL 3 REQUIRED)  # the DDS Security files are checked before Cyclone sees them
add_library(gl_idl dds.cpp presence.cpp security.cpp wire.cpp)
# PRIVATE: the generated C sources are compiled here, once; consumers see the header through
# the build directory ("idl/guidelock.h").
target_link_libraries(gl_idl PRIVATE gl_idl_types OpenSSL::Crypto fmt::fmt PUBLIC CycloneDDS::ddsc)
target_include_directories(gl_idl PUBLIC ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/gen
                                         ${PROJECT_BINARY_DIR})

gl_add_test(NAME idl_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/idl_wire_test.cpp ${PROJECT_SOURCE_DIR}/tests/unit/idl_presence_test.cpp
  LIBS gl_idl)
