// The DSK bridge link (docs/dsk-bridge-protocol.md):
//   BM_DskParseAdcFrame     parse + CRC + decode of 20-sample ADC frames (items/s = frames/s;
//                           its inverse is the cost per frame)
//   BM_DskEncodeDacFrame    encode of one 20-sample DAC frame
//   BM_DskBackendSustained  the dsk backend's read_block + write_block over a real pty, fed
//                           as fast as a writer thread can: the sustained frame rate it handles
//                           (items/s = ADC frames/s) against the 10 000 frames/s the 200 kHz
//                           stream needs at 20 samples per block (counter "x_needed")
//   BM_DskLinkBudget        the link rate the stream needs (counters, no timing)
#include <benchmark/benchmark.h>

#include <vector>

#include "rt/dsk/dsk_backend.hpp"
#include "rt/dsk/protocol.hpp"
#include "tests/unit/support/fast_bridge.hpp"

namespace {

using namespace gl::rt;

constexpr int kBlock = gl::test::FastBridge::kBlock;

void BM_DskParseAdcFrame(benchmark::State& state) {
  const int frames = 1000;
  std::vector<std::uint8_t> stream;
  gl::test::FastBridge::append_adc(stream, frames, 0, 0);
  dsk::Parser p;
  std::vector<AdcFrame> out(kBlock);
  std::int64_t n = 0;
  for (auto _ : state) {
    std::size_t off = 0;
    while (off < stream.size()) {
      off += p.feed({stream.data() + off, stream.size() - off});
      dsk::Frame f;
      while (p.next(f) == dsk::ParseEvent::kFrame) {
        dsk::decode_adc(f.payload, out);
        ++n;
      }
    }
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(n);
}
BENCHMARK(BM_DskParseAdcFrame);

void BM_DskEncodeDacFrame(benchmark::State& state) {
  std::vector<std::int16_t> dac(kBlock, 123);
  std::uint8_t buf[dsk::kMaxFrameBytes];
  std::uint16_t seq = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(dsk::encode_dac(buf, seq++, 1000, dac));
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_DskEncodeDacFrame);

void BM_DskBackendSustained(benchmark::State& state) {
  gl::test::FastBridge bridge;
  DskOptions o;
  o.device = bridge.slave_path();
  DskBackend backend(o);
  backend.configure(kBlock);
  backend.start();
  std::vector<AdcFrame> adc(kBlock);
  std::vector<std::int16_t> dac(kBlock, 0);
  std::int64_t ok = 0;
  for (auto _ : state) {
    if (backend.read_block(adc) == BackendStatus::kOk) ++ok;
    backend.write_block(dac, GapPolicy::kZero);
  }
  backend.stop();
  state.SetItemsProcessed(ok);
  const double needed = 200e3 / kBlock;
  state.counters["frames_per_s"] =
      benchmark::Counter(static_cast<double>(ok), benchmark::Counter::kIsRate);
  state.counters["x_needed"] =
      benchmark::Counter(static_cast<double>(ok) / needed, benchmark::Counter::kIsRate);
  state.counters["errors"] = static_cast<double>(backend.health().errors);
}
BENCHMARK(BM_DskBackendSustained)->UseRealTime()->MinTime(1.0);

void BM_DskLinkBudget(benchmark::State& state) {
  const auto block = static_cast<int>(state.range(0));
  dsk::LinkBudget b{};
  for (auto _ : state) benchmark::DoNotOptimize(b = dsk::link_budget(200e3, block, 12e6));
  state.counters["adc_MBaud"] = b.adc_baud * 1e-6;
  state.counters["dac_MBaud"] = b.dac_baud * 1e-6;
  state.counters["adc_frame_us_12M"] = b.adc_frame_time_s * 1e6;
}
BENCHMARK(BM_DskLinkBudget)->Arg(10)->Arg(20)->Arg(40);

}  // namespace
