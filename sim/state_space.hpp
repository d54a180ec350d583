// Small linear-systems helpers for building the simulator's discrete filters at setup time:
// the matrix exponential and the exact zero-order-hold discretisation of x' = A x + B u, and
// the stationary covariance of a system driven by white noise. Setup-time code (allocates).
#pragma once

#include <Eigen/Dense>

namespace gl::sim {

// exp(M) by scaling and squaring with a 20-term Taylor series: after scaling ||M|| <= 1/2, so the
// truncation error is below 1e-25 relative; adequate for the well-damped systems here.
Eigen::MatrixXd expm(const Eigen::MatrixXd& m);

struct Discrete {
  Eigen::MatrixXd phi;    // state transition over one step, exp(A dt)
  Eigen::MatrixXd gamma;  // integral_0^dt exp(A s) B ds: response to an input held over the step
};

// Exact discretisation for an input held constant over each step (zero-order hold).
Discrete discretise_zoh(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, double dt_s);

// Stationary covariance P of x' = A x + B w with w white of two-sided PSD 1 (E[w(t)w(s)] =
// delta(t-s)): solves A P + P A^T + B B^T = 0. A must be Hurwitz.
Eigen::MatrixXd stationary_covariance(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b);

}  // namespace gl::sim
