// Seeded random numbers for the simulator: xoshiro256** (Blackman & Vigna 2018) for uniform bits
// and Marsaglia & Tsang's ziggurat (Doornik's ZIGNOR variant, 128 blocks) for standard normal
// deviates. Written here rather than taken from <random> because std::normal_distribution is
// implementation-defined; with these, a seed reproduces a run bit for bit on any platform with
// IEEE doubles, and a normal deviate costs a few nanoseconds (one 64-bit draw in ~99 % of calls).
//
// Pure and real-time safe: no allocation, no locks. The ziggurat tables are built once, at static
// initialisation of the library.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>

namespace gl::sim {

// splitmix64: expands one 64-bit seed into well-mixed state words (Vigna's recommended seeding).
constexpr std::uint64_t splitmix64(std::uint64_t& s) noexcept {
  std::uint64_t z = (s += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

class Xoshiro256ss {
 public:
  // `stream` separates independent generators drawn from one user seed.
  explicit Xoshiro256ss(std::uint64_t seed, std::uint64_t stream = 0) noexcept {
    std::uint64_t s = seed ^ (stream * 0xD1B54A32D192ED03ULL);
    for (auto& w : s_) w = splitmix64(s);
  }

  std::uint64_t next() noexcept {
    const std::uint64_t result = rotl(s_[1] * 5, 7) * 9;
    const std::uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = rotl(s_[3], 45);
    return result;
  }

  // Uniform in [0, 1), 53 random bits.
  double uniform() noexcept { return static_cast<double>(next() >> 11) * 0x1.0p-53; }

  // Uniform in (0, 1): safe for log().
  double uniform_open() noexcept { return (static_cast<double>(next() >> 11) + 0.5) * 0x1.0p-53; }

 private:
  static constexpr std::uint64_t rotl(std::uint64_t x, int k) noexcept {
    return (x << k) | (x >> (64 - k));
  }
  std::array<std::uint64_t, 4> s_{};
};

namespace detail {
struct ZigguratTables {
  static constexpr int kBlocks = 128;
  std::array<double, kBlocks + 1> x;  // block edges
  std::array<double, kBlocks> ratio;  // x[i+1] / x[i]
};
extern const ZigguratTables kZiggurat;
double normal_slow_path(Xoshiro256ss& g, int block, double u) noexcept;
}  // namespace detail

// A standard normal deviate, N(0, 1).
inline double standard_normal(Xoshiro256ss& g) noexcept {
  const std::uint64_t r = g.next();
  const int i = static_cast<int>(r & 0x7F);
  // Bits 11..63 for u in [-1, 1), independent of the block bits 0..6.
  const double u = static_cast<double>(r >> 11) * 0x1.0p-52 - 1.0;
  if (std::fabs(u) < detail::kZiggurat.ratio[i]) return u * detail::kZiggurat.x[i];
  return detail::normal_slow_path(g, i, u);
}

}  // namespace gl::sim
