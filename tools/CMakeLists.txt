# tools/: offline programs, thin executables over the libraries.
add_subdirectory(guidelock-sim)
