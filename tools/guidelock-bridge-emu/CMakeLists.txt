# guidelock-bridge-emu: the DSK6713IF bridge emulated over a pty, closed loop with sim/.
# gl_bridge_emu holds the bridge's firmware behaviour (bridge.cpp) so the tests drive the same
# code the emulator runs; the executable adds the pty, the real-time pacing and the faults.
add_library(gl_bridge_emu bridge.cpp)
target_include_directories(gl_bridge_emu PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_bridge_emu PUBLIC gl_rt gl_sim)

add_executable(guidelock-bridge-emu main.cpp)
# gl_setup: --print-lock-config derives the calibration exactly as guidelockd does.
target_link_libraries(guidelock-bridge-emu PRIVATE gl_bridge_emu gl_setup gl_params gl_version
                                                   CLI11::CLI11 fmt::fmt)
install(TARGETS guidelock-bridge-emu RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

gl_add_test(NAME bridge_emu_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/tools_bridge_emu_test.cpp
  LIBS gl_bridge_emu)

# guidelockd on the dsk backend against the emulator over a pty: the lock, and each fault.
if(TARGET guidelockd AND TARGET guidelockctl AND GUIDELOCK_BUILD_TESTS)
  foreach(scenario lock stall disconnect corrupt drop wrong-version)
    add_test(NAME dsk_bridge_${scenario}
             COMMAND bash ${PROJECT_SOURCE_DIR}/tests/integration/dsk_bridge_test.sh
                     ${PROJECT_BINARY_DIR} ${scenario})
    set_tests_properties(dsk_bridge_${scenario} PROPERTIES
      ENVIRONMENT "CYCLONEDDS_URI=file://${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml"
      TIMEOUT 120 RUN_SERIAL TRUE)
  endforeach()
endif()

# --print-lock-config as a user runs it, against the pipeline guidelockd runs.
gl_add_test(NAME bridge_emu_cli_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/integration/bridge_emu_cli_test.cpp
  LIBS gl_setup)
if(TARGET bridge_emu_cli_tests)
  target_include_directories(bridge_emu_cli_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/integration)
  target_compile_definitions(bridge_emu_cli_tests
                             PRIVATE GL_BRIDGE_EMU="$<TARGET_FILE:guidelock-bridge-emu>")
  add_dependencies(bridge_emu_cli_tests guidelock-bridge-emu)
endif()
