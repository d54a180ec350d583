# guidelock-pki: the test/commissioning PKI for DDS Security (a bash script over openssl).
install(PROGRAMS guidelock-pki DESTINATION ${CMAKE_INSTALL_BINDIR})

if(GUIDELOCK_BUILD_TESTS)
  add_test(NAME pki_cli COMMAND bash ${PROJECT_SOURCE_DIR}/tests/integration/pki_cli_test.sh
                                ${PROJECT_SOURCE_DIR})
endif()
