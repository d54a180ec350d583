# clients/: guidelockctl and the client library the benchmarks share.
add_library(gl_client client.cpp)
target_include_directories(gl_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_client PUBLIC gl_idl gl_version fmt::fmt)

add_executable(guidelockctl guidelockctl.cpp)
target_link_libraries(guidelockctl PRIVATE gl_client gl_lock CLI11::CLI11 nlohmann_json::nlohmann_json)
install(TARGETS guidelockctl RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# The client's local checks (no participant).
gl_add_test(NAME client_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/client_test.cpp
  LIBS gl_client)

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

# DDS Security on loopback: refusals of unusable files, roles. The PKIs (tools/guidelock-pki)
# are made once per ctest run by the fixture security_pki, not by every test process.
if(GUIDELOCK_BUILD_TESTS)
  set(GL_PKI ${PROJECT_SOURCE_DIR}/tools/guidelock-pki/guidelock-pki)
  set(GL_PKI_DIR ${CMAKE_CURRENT_BINARY_DIR}/security-pki)
  add_executable(security_tests ${PROJECT_SOURCE_DIR}/tests/integration/security_test.cpp)
  target_link_libraries(security_tests PRIVATE gl_client GTest::gtest GTest::gtest_main)
  target_include_directories(security_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/integration)
  target_compile_definitions(security_tests PRIVATE GL_GUIDELOCKD="$<TARGET_FILE:guidelockd>"
    GL_GUIDELOCKCTL="$<TARGET_FILE:guidelockctl>" GL_GUIDELOCK_PKI="${GL_PKI}"
    GL_SECURITY_PKI_DIR="${GL_PKI_DIR}")
  add_dependencies(security_tests guidelockd guidelockctl)
  gtest_discover_tests(security_tests DISCOVERY_TIMEOUT 60
    PROPERTIES ENVIRONMENT "CYCLONEDDS_URI=file://${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml"
               FIXTURES_REQUIRED security_pki)
  add_test(NAME security_pki_make
    COMMAND bash -c "set -e; rm -rf '${GL_PKI_DIR}'; p='${GL_PKI}'; d='${GL_PKI_DIR}'; \
$p --out $d/pki --cavities sectest; $p --out $d/other --cavities sectest; \
$p --out $d/domain7 --cavities sectest --domain 7; \
$p --out $d/expired --cavities sectest --not-before 20200101000000Z --not-after 20200102000000Z")
  set_tests_properties(security_pki_make PROPERTIES FIXTURES_SETUP security_pki)
  add_test(NAME security_pki_remove COMMAND ${CMAKE_COMMAND} -E rm -rf ${GL_PKI_DIR})
  set_tests_properties(security_pki_remove PROPERTIES FIXTURES_CLEANUP security_pki)
endif()

# Two test hosts in network namespaces joined by a veth pair (skipped where namespaces cannot be
# created): plain DDS, and DDS Security with a PKI from tools/guidelock-pki.
if(GUIDELOCK_BUILD_TESTS)
  foreach(mode plain secure)
    add_test(NAME netns_${mode}
             COMMAND bash ${PROJECT_SOURCE_DIR}/tests/integration/netns_test.sh ${mode}
                     $<TARGET_FILE:guidelockd> $<TARGET_FILE:guidelockctl> ${PROJECT_SOURCE_DIR})
    set_tests_properties(netns_${mode} PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 180
      ENVIRONMENT "CYCLONEDDS_URI=file://${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml")
  endforeach()
endif()

# A client on another vendor's DDS (Fast DDS), built from the same IDL.
if(GUIDELOCK_BUILD_TESTS)
  add_subdirectory(${PROJECT_SOURCE_DIR}/tests/interop ${CMAKE_CURRENT_BINARY_DIR}/interop)
endif()
