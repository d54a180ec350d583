# tools/: offline programs, thin executables over the libraries.
add_subdirectory(guidelock-sim)
add_subdirectory(guidelock-pki)
add_subdirectory(guidelock-bridge-emu)
