// Ziggurat tables and the rare paths of the normal generator; see rng.hpp.
#include "sim/rng.hpp"

namespace gl::sim::detail {

namespace {

constexpr double kR = 3.442619855899;       // start of the tail
constexpr double kV = 9.91256303526217e-3;  // area of each block

ZigguratTables build() {
  ZigguratTables t{};
  double f = std::exp(-0.5 * kR * kR);
  t.x[0] = kV / f;  // the base block: area V, tail included
  t.x[1] = kR;
  t.x[ZigguratTables::kBlocks] = 0.0;
  for (int i = 2; i < ZigguratTables::kBlocks; ++i) {
    t.x[i] = std::sqrt(-2.0 * std::log(kV / t.x[i - 1] + f));
    f = std::exp(-0.5 * t.x[i] * t.x[i]);
  }
  for (int i = 0; i < ZigguratTables::kBlocks; ++i) t.ratio[i] = t.x[i + 1] / t.x[i];
  for (int i = 0; i <= ZigguratTables::kBlocks; ++i) t.f[i] = std::exp(-0.5 * t.x[i] * t.x[i]);
  for (int i = 0; i < ZigguratTables::kBlocks; ++i) {
    const auto k = static_cast<std::uint64_t>(std::ceil(t.ratio[i] * 0x1.0p52));
    t.accept_off[i] = k > 0 ? k - 1 : 0;
    t.accept_span[i] = k > 0 ? 2 * k - 1 : 0;
    t.x_ulp[i] = t.x[i] * 0x1.0p-52;
  }
  return t;
}

}  // namespace

const ZigguratTables kZiggurat = build();

namespace {

// Inlined into NormalStream::refill() so that the generator stays a register-resident local there.
[[gnu::always_inline]] inline double slow_path(Xoshiro256ss& g, int block, double u) noexcept {
  for (;;) {
    if (block == 0) {
      // The tail beyond R (Marsaglia 1964).
      double x = 0.0;
      double y = 0.0;
      do {
        x = std::log(g.uniform_open()) / kR;
        y = std::log(g.uniform_open());
      } while (-2.0 * y < x * x);
      return u < 0.0 ? x - kR : kR - x;
    }
    // The wedge: accept x with probability (f(x) - f[i+1]) / (f[i] - f[i+1]).
    const double x = u * kZiggurat.x[block];
    const double f0 = kZiggurat.f[block];
    const double f1 = kZiggurat.f[block + 1];
    if (f1 + g.uniform() * (f0 - f1) < std::exp(-0.5 * x * x)) return x;
    // Rejected: draw again.
    double z;
    if (normal_fast(g.next(), z, block, u)) return z;
  }
}

}  // namespace

double normal_slow_path(Xoshiro256ss& g, int block, double u) noexcept {
  return slow_path(g, block, u);
}

}  // namespace gl::sim::detail

namespace gl::sim {

void NormalStream::refill() noexcept {
  // standard_normal() unrolled over the block on a local copy of the generator.
  Xoshiro256ss g = g_;
  for (double& z : buf_) {
    double u;
    int block;
    if (!detail::normal_fast(g.next(), z, block, u)) z = detail::slow_path(g, block, u);
  }
  g_ = g;
  next_ = 0;
}

}  // namespace gl::sim
