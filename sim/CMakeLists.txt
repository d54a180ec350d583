# sim/: the simulated cavity. Pure: no threads, clocks, I/O or logging.
add_library(gl_sim STATIC
  cavity.cpp
  cavity_options.cpp
  optics_constants.cpp
  plant.cpp
  residual_study.cpp
  rng.cpp
  seismic.cpp
  spectrum.cpp
  state_space.cpp
)
target_include_directories(gl_sim PUBLIC ${PROJECT_SOURCE_DIR})
# No contraction of a * b + c into a fused multiply-add, whatever -march says: a seed gives the
# same bits on processors with and without FMA (docs/simulator.md, Arithmetic).
target_compile_options(gl_sim PRIVATE -ffp-contract=off)
# gl_params only: the plant knows nothing of the control core (scripts/folder-graph).
target_link_libraries(gl_sim PUBLIC gl_params Eigen3::Eigen fmt::fmt)

gl_add_test(NAME sim_tests
  SOURCES
    ${PROJECT_SOURCE_DIR}/tests/unit/sim_optics_test.cpp
    ${PROJECT_SOURCE_DIR}/tests/unit/sim_seismic_test.cpp
    ${PROJECT_SOURCE_DIR}/tests/unit/sim_mechanics_test.cpp
    ${PROJECT_SOURCE_DIR}/tests/unit/sim_options_test.cpp
    ${PROJECT_SOURCE_DIR}/tests/unit/sim_plant_test.cpp
  LIBS gl_sim)
