# guidelock-pki: the test/commissioning PKI for DDS Security (a bash script over openssl).
install(PROGRAMS guidelock-pki DESTINATION bin)
