// A seeded mutation driver for LLVMFuzzerTestOneInput where libFuzzer is not available (g++):
// for `--seconds S` it feeds random bytes, valid bridge streams, and valid streams with bit
// flips, byte insertions and deletions, splices and truncations. Built with ASan and UBSan so
// an out-of-bounds read aborts. The seed is printed, so a failure can be replayed.
//
//   dsk_fuzz_driver [--seconds S] [--seed N]
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <vector>

#include "rt/dsk/protocol.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size);

namespace {

using namespace gl::rt::dsk;

std::vector<std::uint8_t> valid_stream(std::mt19937_64& rng) {
  std::vector<std::uint8_t> s;
  std::uint8_t buf[kMaxFrameBytes];
  const int frames = 1 + static_cast<int>(rng() % 40);
  for (int i = 0; i < frames; ++i) {
    std::size_t n = 0;
    const auto seq = static_cast<std::uint16_t>(i);
    switch (rng() % 6) {
      case 0: {
        gl::rt::AdcFrame a[kMaxBlockSize];
        const std::size_t b = 1 + rng() % kMaxBlockSize;
        for (std::size_t k = 0; k < b; ++k)
          a[k] = {static_cast<std::int16_t>(rng()), static_cast<std::int16_t>(rng())};
        n = encode_adc(buf, seq, rng(), {a, b});
        break;
      }
      case 1: {
        std::int16_t c[kMaxBlockSize];
        const std::size_t b = 1 + rng() % kMaxBlockSize;
        for (std::size_t k = 0; k < b; ++k) c[k] = static_cast<std::int16_t>(rng());
        n = encode_dac(buf, seq, rng(), {c, b});
        break;
      }
      case 2:
        n = encode_hello(buf, seq, rng(), Hello{});
        break;
      case 3:
        n = encode_config(buf, seq, rng(), Config{20, 60, 200, kConfigStart});
        break;
      case 4:
        n = encode_heartbeat(buf, seq, rng(), Heartbeat{});
        break;
      default:
        n = encode_error(buf, seq, rng(), ErrorReport{ErrorCode::kLateDac, 1, 2});
        break;
    }
    s.insert(s.end(), buf, buf + n);
  }
  return s;
}

void mutate(std::vector<std::uint8_t>& s, std::mt19937_64& rng) {
  const int edits = static_cast<int>(rng() % 8);
  for (int e = 0; e < edits && !s.empty(); ++e) {
    const std::size_t at = rng() % s.size();
    switch (rng() % 5) {
      case 0:
        s[at] ^= static_cast<std::uint8_t>(1U << (rng() % 8));
        break;
      case 1:
        s.insert(s.begin() + static_cast<std::ptrdiff_t>(at),
                 static_cast<std::uint8_t>(rng() % 2 ? 0xA5 : rng()));
        break;
      case 2:
        s.erase(s.begin() + static_cast<std::ptrdiff_t>(at));
        break;
      case 3:
        s.resize(at);  // truncation
        break;
      default: {  // a plausible header with a huge or odd length
        const std::uint8_t h[] = {
            0xA5, 0x5A, static_cast<std::uint8_t>(rng() % 4), static_cast<std::uint8_t>(rng()),
            0,    0,    static_cast<std::uint8_t>(rng()),     static_cast<std::uint8_t>(rng() % 8)};
        s.insert(s.begin() + static_cast<std::ptrdiff_t>(at), h, h + sizeof h);
        break;
      }
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  double seconds = 5.0;
  std::uint64_t seed =
      static_cast<std::uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count());
  for (int i = 1; i + 1 < argc; i += 2) {
    if (std::strcmp(argv[i], "--seconds") == 0)
      seconds = std::atof(argv[i + 1]);
    else if (std::strcmp(argv[i], "--seed") == 0)
      seed = std::strtoull(argv[i + 1], nullptr, 10);
    else {
      std::fprintf(stderr, "usage: %s [--seconds S] [--seed N]\n", argv[0]);
      return 2;
    }
  }
  std::printf("dsk_fuzz_driver: seed %llu, %.1f s\n", static_cast<unsigned long long>(seed),
              seconds);
  std::fflush(stdout);
  std::mt19937_64 rng(seed);
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  std::uint64_t inputs = 0, bytes = 0;
  while (std::chrono::steady_clock::now() < end) {
    for (int k = 0; k < 64; ++k) {
      std::vector<std::uint8_t> in;
      in.push_back(static_cast<std::uint8_t>(rng()));  // chunking and reset choice
      if (rng() % 4 == 0) {
        const std::size_t n = rng() % 4096;
        for (std::size_t i = 0; i < n; ++i) in.push_back(static_cast<std::uint8_t>(rng()));
      } else {
        auto s = valid_stream(rng);
        mutate(s, rng);
        in.insert(in.end(), s.begin(), s.end());
      }
      LLVMFuzzerTestOneInput(in.data(), in.size());
      ++inputs;
      bytes += in.size();
    }
  }
  std::printf("dsk_fuzz_driver: %llu inputs, %llu bytes, no invariant violated\n",
              static_cast<unsigned long long>(inputs), static_cast<unsigned long long>(bytes));
  return 0;
}
