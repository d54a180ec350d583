// See state_space.hpp.
#include "sim/state_space.hpp"

#include <cmath>

namespace gl::sim {

Eigen::MatrixXd expm(const Eigen::MatrixXd& m) {
  const double norm = m.cwiseAbs().rowwise().sum().maxCoeff();
  int squarings = 0;
  if (norm > 0.5) squarings = static_cast<int>(std::ceil(std::log2(norm / 0.5)));
  const Eigen::MatrixXd s = m / std::ldexp(1.0, squarings);
  Eigen::MatrixXd term = Eigen::MatrixXd::Identity(m.rows(), m.cols());
  Eigen::MatrixXd sum = term;
  for (int k = 1; k <= 20; ++k) {
    term = term * s / static_cast<double>(k);
    sum += term;
  }
  for (int i = 0; i < squarings; ++i) sum = sum * sum;
  return sum;
}

Discrete discretise_zoh(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, double dt_s) {
  const auto n = a.rows();
  const auto m = b.cols();
  Eigen::MatrixXd aug = Eigen::MatrixXd::Zero(n + m, n + m);
  aug.topLeftCorner(n, n) = a * dt_s;
  aug.topRightCorner(n, m) = b * dt_s;
  const Eigen::MatrixXd e = expm(aug);
  return Discrete{e.topLeftCorner(n, n), e.topRightCorner(n, m)};
}

Eigen::MatrixXd stationary_covariance(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  const auto n = a.rows();
  const Eigen::MatrixXd id = Eigen::MatrixXd::Identity(n, n);
  // vec(A P + P A^T) = (I kron A + A kron I) vec(P).
  Eigen::MatrixXd k = Eigen::MatrixXd::Zero(n * n, n * n);
  for (Eigen::Index i = 0; i < n; ++i) {
    for (Eigen::Index j = 0; j < n; ++j) {
      k.block(i * n, j * n, n, n) += id(i, j) * a;
      k.block(i * n, j * n, n, n) += a(i, j) * id;
    }
  }
  const Eigen::MatrixXd q = b * b.transpose();
  const Eigen::VectorXd rhs = -Eigen::Map<const Eigen::VectorXd>(q.data(), n * n);
  const Eigen::VectorXd p = k.partialPivLu().solve(rhs);
  Eigen::MatrixXd out = Eigen::Map<const Eigen::MatrixXd>(p.data(), n, n);
  return 0.5 * (out + out.transpose());
}

}  // namespace gl::sim
