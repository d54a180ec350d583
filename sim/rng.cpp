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
  return t;
}

}  // namespace

const ZigguratTables kZiggurat = build();

double normal_slow_path(Xoshiro256ss& g, int block, double u) noexcept {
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
    const double x = u * kZiggurat.x[block];
    const double f0 = std::exp(-0.5 * (kZiggurat.x[block] * kZiggurat.x[block] - x * x));
    const double f1 = std::exp(-0.5 * (kZiggurat.x[block + 1] * kZiggurat.x[block + 1] - x * x));
    if (f1 + g.uniform() * (f0 - f1) < 1.0) return x;
    // Rejected: draw again.
    const std::uint64_t r = g.next();
    block = static_cast<int>(r & 0x7F);
    u = static_cast<double>(r >> 11) * 0x1.0p-52 - 1.0;
    if (std::fabs(u) < kZiggurat.ratio[block]) return u * kZiggurat.x[block];
  }
}

}  // namespace gl::sim::detail
