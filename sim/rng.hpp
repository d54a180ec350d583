// Seeded random numbers for the simulator: xoshiro256** (Blackman & Vigna 2018) for uniform bits
// and Marsaglia & Tsang's ziggurat (Doornik's ZIGNOR variant, 128 blocks) for standard normal
// deviates. Written here rather than taken from <random> because std::normal_distribution is
// implementation-defined; with these, a seed reproduces a run bit for bit on any platform with
// IEEE doubles whose libm gives the same exp and log (the tables and the ~1 % of deviates on the
// slow paths use them; glibc's are correctly rounded in practice), and a normal deviate costs
// about 2 ns (one 64-bit draw in ~99 % of calls; the
// fast path's acceptance test is done in integers, with the same results as the float test).
//
// NormalStream draws the same deviates ahead in blocks (the per-sample users: seismic model and
// detector noise): the generator state stays in registers over a block and the draws run back to
// back, off the per-sample dependency chains.
//
// Pure and real-time safe: no allocation, no locks. The ziggurat tables are built once, at static
// initialisation of the library.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>

#include "sim/lanes.hpp"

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
  std::array<double, kBlocks + 1> f;  // exp(-x[i]^2 / 2)
  // The fast path in integers: with u = j 2^-52, |u| < ratio[i] <=> |j| < T = ceil(ratio 2^52)
  // <=> unsigned(j + T - 1) < 2T - 1 (0, 0 when T = 0: never), and u x[i] = j (x[i] 2^-52)
  // exactly (power-of-two scalings), so the deviates are bit for bit those of the float test.
  std::array<std::uint64_t, kBlocks> accept_off;   // T - 1
  std::array<std::uint64_t, kBlocks> accept_span;  // 2T - 1
  std::array<double, kBlocks> x_ulp;               // x[i] 2^-52
};
extern const ZigguratTables kZiggurat;
double normal_slow_path(Xoshiro256ss& g, int block, double u) noexcept;

// The ziggurat's fast path for one 64-bit draw r: true and z the deviate (~99 % of draws), or
// false with the block and u in [-1, 1) for the slow path. Bits 11..63 give u, independent of
// the block bits 0..6.
[[gnu::always_inline]] inline bool normal_fast(std::uint64_t r, double& z, int& block,
                                               double& u) noexcept {
  block = static_cast<int>(r & 0x7F);
  const auto i = static_cast<std::size_t>(block);
  const std::int64_t j = static_cast<std::int64_t>(r >> 11) - (std::int64_t{1} << 52);
  if (static_cast<std::uint64_t>(j) + kZiggurat.accept_off[i] < kZiggurat.accept_span[i]) {
    z = static_cast<double>(j) * kZiggurat.x_ulp[i];
    return true;
  }
  u = static_cast<double>(j) * 0x1.0p-52;
  return false;
}
}  // namespace detail

// A standard normal deviate, N(0, 1).
inline double standard_normal(Xoshiro256ss& g) noexcept {
  double z, u;
  int block;
  if (detail::normal_fast(g.next(), z, block, u)) return z;
  return detail::normal_slow_path(g, block, u);
}

// Standard normal deviates of one generator, drawn kBlock at a time into a buffer. The sequence is
// bit for bit that of repeated standard_normal() calls on Xoshiro256ss(seed, stream): only the
// moment of drawing changes (the generator runs ahead by the unread part of the block), so a
// seed reproduces a run exactly as before. Real-time safe: the buffer is a member.
class NormalStream {
 public:
  static constexpr int kBlock = 256;

  explicit NormalStream(std::uint64_t seed, std::uint64_t stream = 0) noexcept : g_(seed, stream) {}

  // The next N(0, 1) deviate.
  double next() noexcept {
    if (next_ == kBlock) [[unlikely]]
      refill();
    return buf_[static_cast<std::size_t>(next_++)];
  }

  // The next two, in order (one load when they lie in the same block, always when only pairs
  // are drawn after an even number of single draws).
  Lanes next2() noexcept {
    if (next_ > kBlock - 2) [[unlikely]] {
      const double a = next();
      return Lanes{a, next()};
    }
    Lanes p;
    std::memcpy(&p, &buf_[static_cast<std::size_t>(next_)], sizeof p);
    next_ += 2;
    return p;
  }

 private:
  void refill() noexcept;

  Xoshiro256ss g_;
  int next_ = kBlock;
  std::array<double, kBlock> buf_{};
};

}  // namespace gl::sim
