cmake_minimum_required(VERSION 3.25)
# C is enabled for idlc's generated sources (DDS topic types).
project(guidelock VERSION 0.1.0 LANGUAGES C CXX)
include(GNUInstallDirs)  # install paths relative to the prefix (sbin, bin; daemon/ for the unit)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(GUIDELOCK_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(GUIDELOCK_TSAN "Build with ThreadSanitizer (threaded parts)" OFF)
option(GUIDELOCK_BUILD_TESTS "Build the unit and integration tests" ON)
option(GUIDELOCK_BUILD_BENCH "Build the Google Benchmark programs" ON)

add_compile_options(-Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
if(GUIDELOCK_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(GUIDELOCK_TSAN)
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)
find_package(CycloneDDS 0.10 REQUIRED)

if(GUIDELOCK_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()
if(GUIDELOCK_BUILD_BENCH)
  find_package(benchmark REQUIRED)
endif()

# gl_add_test(NAME name SOURCES ... LIBS ...): one GoogleTest executable, discovered by ctest.
function(gl_add_test)
  cmake_parse_arguments(T "" "NAME" "SOURCES;LIBS" ${ARGN})
  if(NOT GUIDELOCK_BUILD_TESTS)
    return()
  endif()
  add_executable(${T_NAME} ${T_SOURCES})
  target_link_libraries(${T_NAME} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main GTest::gmock)
  # The tests' shared helpers: "tests/unit/support/...".
  target_include_directories(${T_NAME} PRIVATE ${PROJECT_SOURCE_DIR})
  gtest_discover_tests(${T_NAME} DISCOVERY_TIMEOUT 60
                       PROPERTIES ENVIRONMENT "CYCLONEDDS_URI=file://${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml")
endfunction()

# Libraries, one per folder; each declares its own tests next to it. A subset can be built
# with -DGUIDELOCK_COMPONENTS="params;lock;sim" (dependencies first).
set(GL_ALL_COMPONENTS "params;lock;sim;config;idl;rt;snapshot;setup;studies;daemon;clients;tools;bench")
set(GUIDELOCK_COMPONENTS "${GL_ALL_COMPONENTS}" CACHE STRING "Folders to build")
# A build directory configured before params/, setup/ and studies/ existed cached the old list.
if(GUIDELOCK_COMPONENTS STREQUAL "lock;sim;config;idl;rt;snapshot;daemon;clients;tools;bench")
  set(GUIDELOCK_COMPONENTS "${GL_ALL_COMPONENTS}" CACHE STRING "Folders to build" FORCE)
endif()
foreach(dir ${GUIDELOCK_COMPONENTS})
  if(EXISTS ${PROJECT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()

# The layering (README, Layout; scripts/folder-graph checks the same on the includes): each
# library links only the project libraries listed for it, and no program but guidelockd links
# gl_daemon, directly or through another library. Configuring fails otherwise.
set(GL_ALLOWED_LINKS
  "gl_params:"
  "gl_lock:gl_params"
  "gl_sim:gl_params"
  "gl_rt:gl_params,gl_lock,gl_sim"
  "gl_snapshot_file:gl_params,gl_lock"
  "gl_snapshot:gl_params,gl_lock,gl_rt,gl_snapshot_file"
  "gl_setup:gl_params,gl_lock,gl_sim,gl_rt,gl_snapshot,gl_idl"
  "gl_studies:gl_params,gl_lock,gl_sim,gl_rt,gl_snapshot,gl_setup,gl_version"
  "gl_daemon:gl_params,gl_lock,gl_sim,gl_rt,gl_snapshot,gl_setup,gl_idl,gl_version"
  "gl_client:gl_idl,gl_version"
  "gl_console_core:gl_client,gl_snapshot_file,gl_lock"
  "gl_bridge_emu:gl_rt,gl_sim")
function(gl_project_links target out)  # the gl_* libraries `target` reaches, transitively
  set(seen "")
  set(todo ${target})
  while(todo)
    list(POP_FRONT todo t)
    foreach(prop LINK_LIBRARIES INTERFACE_LINK_LIBRARIES)
      get_target_property(libs ${t} ${prop})
      foreach(l IN LISTS libs)
        if(l MATCHES "^gl_" AND TARGET ${l} AND NOT l IN_LIST seen)
          list(APPEND seen ${l})
          list(APPEND todo ${l})
        endif()
      endforeach()
    endforeach()
  endwhile()
  set(${out} ${seen} PARENT_SCOPE)
endfunction()
foreach(rule IN LISTS GL_ALLOWED_LINKS)
  string(REPLACE ":" ";" parts "${rule}")
  list(GET parts 0 lib)
  set(allowed "")
  list(LENGTH parts n)
  if(n GREATER 1)
    list(GET parts 1 allowed)
    string(REPLACE "," ";" allowed "${allowed}")
  endif()
  if(NOT TARGET ${lib})
    continue()
  endif()
  get_target_property(direct ${lib} LINK_LIBRARIES)
  foreach(l IN LISTS direct)
    if(l MATCHES "^gl_" AND NOT l IN_LIST allowed)
      message(FATAL_ERROR "${lib} links ${l}, which the layering forbids; ${lib} may link: "
                          "${allowed} (top-level CMakeLists.txt, GL_ALLOWED_LINKS)")
    endif()
  endforeach()
endforeach()
foreach(program guidelock-sim guidelock-bridge-emu guidelockctl guidelock-console)
  if(TARGET ${program})
    gl_project_links(${program} reached)
    if(gl_daemon IN_LIST reached)
      message(FATAL_ERROR "${program} links gl_daemon (through: ${reached}); the tools and "
                          "clients use setup/ and studies/, never daemon/")
    endif()
  endif()
endforeach()
# A client reads snapshot files (gl_snapshot_file) without the RT loop, the backends or the
# simulator.
foreach(program guidelockctl guidelock-console)
  if(TARGET ${program})
    gl_project_links(${program} reached)
    foreach(forbidden gl_rt gl_sim gl_snapshot gl_setup)
      if(forbidden IN_LIST reached)
        message(FATAL_ERROR "${program} links ${forbidden} (through: ${reached}); a client links "
                            "gl_client, gl_lock and gl_snapshot_file")
      endif()
    endforeach()
  endif()
endforeach()
if(GUIDELOCK_BUILD_TESTS)
  add_test(NAME folder_graph COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/folder-graph --check
                                     ${PROJECT_SOURCE_DIR})
endif()

# Man pages, made from the programs' own --help and --version by help2man (scripts/man-pages),
# and the bash completion (clients/completion/guidelock.bash), which asks the programs too.
include(GNUInstallDirs)
find_program(HELP2MAN help2man)
if(HELP2MAN AND TARGET guidelockd AND TARGET guidelockctl AND TARGET guidelock-sim
   AND TARGET guidelock-bridge-emu AND TARGET guidelock-console)
  set(GL_MAN ${PROJECT_BINARY_DIR}/man)
  set(GL_MAN_SCRIPT ${PROJECT_SOURCE_DIR}/scripts/man-pages)
  add_custom_command(OUTPUT ${GL_MAN}/guidelockd.8
    COMMAND bash ${GL_MAN_SCRIPT} ${GL_MAN} $<TARGET_FILE:guidelockd> 8
            "the guided-lock control daemon of a suspended optical cavity"
    DEPENDS guidelockd ${GL_MAN_SCRIPT})
  add_custom_command(OUTPUT ${GL_MAN}/guidelockctl.1
    COMMAND bash ${GL_MAN_SCRIPT} ${GL_MAN} $<TARGET_FILE:guidelockctl> 1
            "command and observe guidelockd over DDS"
            arm disarm abort release reset set params status events telemetry
    DEPENDS guidelockctl ${GL_MAN_SCRIPT})
  add_custom_command(OUTPUT ${GL_MAN}/guidelock-sim.1
    COMMAND bash ${GL_MAN_SCRIPT} ${GL_MAN} $<TARGET_FILE:guidelock-sim> 1
            "the studies of the guided lock on the simulated cavity"
            residual velocity-sweep calibrate-velocity decel lock montecarlo robustness
    DEPENDS guidelock-sim ${GL_MAN_SCRIPT})
  add_custom_command(OUTPUT ${GL_MAN}/guidelock-bridge-emu.1
    COMMAND bash ${GL_MAN_SCRIPT} ${GL_MAN} $<TARGET_FILE:guidelock-bridge-emu> 1
            "plays the DSK6713IF serial bridge on a pty"
    DEPENDS guidelock-bridge-emu ${GL_MAN_SCRIPT})
  add_custom_command(OUTPUT ${GL_MAN}/guidelock-console.1
    COMMAND bash ${GL_MAN_SCRIPT} ${GL_MAN} $<TARGET_FILE:guidelock-console> 1
            "the live console in the browser and Prometheus metrics for guidelockd"
    DEPENDS guidelock-console ${GL_MAN_SCRIPT})
  set(GL_PKI_SCRIPT ${PROJECT_SOURCE_DIR}/tools/guidelock-pki/guidelock-pki)
  add_custom_command(OUTPUT ${GL_MAN}/guidelock-pki.1
    COMMAND bash ${GL_MAN_SCRIPT} ${GL_MAN} ${GL_PKI_SCRIPT} 1
            "makes the DDS Security PKI (identities, governance, permissions) for guidelock"
    DEPENDS ${GL_PKI_SCRIPT} ${GL_MAN_SCRIPT} VERBATIM)
  add_custom_target(man ALL DEPENDS ${GL_MAN}/guidelockd.8 ${GL_MAN}/guidelockctl.1
                                    ${GL_MAN}/guidelock-sim.1 ${GL_MAN}/guidelock-bridge-emu.1
                                    ${GL_MAN}/guidelock-console.1 ${GL_MAN}/guidelock-pki.1)
  install(FILES ${GL_MAN}/guidelockd.8 DESTINATION ${CMAKE_INSTALL_MANDIR}/man8)
  install(FILES ${GL_MAN}/guidelockctl.1 ${GL_MAN}/guidelock-sim.1 ${GL_MAN}/guidelock-bridge-emu.1
                ${GL_MAN}/guidelock-console.1 ${GL_MAN}/guidelock-pki.1
          DESTINATION ${CMAKE_INSTALL_MANDIR}/man1)
else()
  message(STATUS "help2man not found: no man pages (scripts/install-deps installs it)")
endif()
# The documentation the man pages point at: the README and docs/ (with the figures).
install(FILES ${PROJECT_SOURCE_DIR}/README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(DIRECTORY ${PROJECT_SOURCE_DIR}/docs/ DESTINATION ${CMAKE_INSTALL_DOCDIR}/docs
        FILES_MATCHING PATTERN "*.md" PATTERN "*.png" PATTERN "data" EXCLUDE)
foreach(name guidelockctl guidelockd guidelock-sim guidelock-bridge-emu guidelock-console
             guidelock-pki)
  install(FILES ${PROJECT_SOURCE_DIR}/clients/completion/guidelock.bash
          DESTINATION ${CMAKE_INSTALL_DATADIR}/bash-completion/completions RENAME ${name})
endforeach()
if(GUIDELOCK_BUILD_TESTS AND TARGET guidelockctl AND TARGET guidelockd)
  # make demo's script: it locks and leaves nothing behind.
  add_test(NAME demo COMMAND bash ${PROJECT_SOURCE_DIR}/tests/integration/demo_test.sh
                             ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
  set_tests_properties(demo PROPERTIES TIMEOUT 180)
endif()
if(GUIDELOCK_BUILD_TESTS AND TARGET guidelockctl AND TARGET guidelock-sim)
  add_test(NAME bash_completion
           COMMAND bash ${PROJECT_SOURCE_DIR}/tests/integration/completion_test.sh
                   ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
endif()
