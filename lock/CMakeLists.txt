# lock/: the guided-lock algorithm. Pure: no threads, clocks, I/O or logging.
add_library(gl_lock
  actuated_model.cpp
  attempt_plan.cpp
  controller.cpp
  options.cpp
  passage_detector.cpp
  scale_tracker.cpp
  servo.cpp
  servo_design.cpp
  types.cpp
)
target_include_directories(gl_lock PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_lock PUBLIC gl_params Eigen3::Eigen fmt::fmt)
gl_add_test(NAME servo_tests SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/lock_servo_test.cpp LIBS gl_lock gl_sim)

gl_add_test(NAME lock_tests
  SOURCES
    ${PROJECT_SOURCE_DIR}/tests/unit/lock_planner_test.cpp
    ${PROJECT_SOURCE_DIR}/tests/unit/lock_actuated_model_test.cpp
    ${PROJECT_SOURCE_DIR}/tests/unit/lock_passage_detector_test.cpp
    ${PROJECT_SOURCE_DIR}/tests/unit/lock_controller_test.cpp
    ${PROJECT_SOURCE_DIR}/tests/unit/lock_controller_transitions_test.cpp
    ${PROJECT_SOURCE_DIR}/tests/unit/lock_attempt_plan_test.cpp
    ${PROJECT_SOURCE_DIR}/tests/unit/interface_states_test.cpp
    ${PROJECT_SOURCE_DIR}/tests/unit/lock_options_test.cpp
    ${PROJECT_SOURCE_DIR}/tests/unit/lock_scale_tracker_test.cpp
  LIBS gl_lock gl_sim)

# Its own binary: it replaces the global operator new.
gl_add_test(NAME lock_alloc_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/lock_controller_alloc_test.cpp
  LIBS gl_lock gl_sim)
