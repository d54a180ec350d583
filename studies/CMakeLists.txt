# studies/: the offline studies on the simulated cavity (the statistics campaigns through the
# real loop, the kinematic Monte Carlo), which tools/guidelock-sim wraps in a command line and
# the tests call directly. Offline code: threads, allocation; never in the daemon.
add_library(gl_studies STATIC
  campaign.cpp
  mc_study.cpp
  scale_study.cpp
)
target_include_directories(gl_studies PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_studies PUBLIC gl_setup gl_snapshot gl_rt gl_sim gl_lock gl_params gl_version
                                        Threads::Threads fmt::fmt)

gl_add_test(NAME studies_tests
  SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/studies_montecarlo_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/studies_statistics_test.cpp
          ${PROJECT_SOURCE_DIR}/tests/unit/studies_campaign_test.cpp
  LIBS gl_studies)
