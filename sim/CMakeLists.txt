# sim/: the simulated cavity. Pure: no threads, clocks, I/O or logging.
add_library(gl_sim INTERFACE)
target_include_directories(gl_sim INTERFACE ${PROJECT_SOURCE_DIR})
target_link_libraries(gl_sim INTERFACE Eigen3::Eigen fmt::fmt)
