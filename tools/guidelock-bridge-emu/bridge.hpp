// The DSK6713IF bridge's firmware behaviour (docs/dsk-bridge-protocol.md), driving the simulated
// cavity of sim/ in place of the analog front end. No I/O and no clock: bytes from the host go
// in through receive(), advance() runs one tick of the sample clock, and the bytes for the host
// come out of output(). The emulator (main.cpp) paces it in real time over a pty; the tests
// drive it directly.
//
// What it does, as the protocol document specifies for the real bridge:
//   - not streaming: a HELLO every hello_period; DAC output zero;
//   - CONFIG start: checks the block size, lead and timeout (ERROR unsupported_config if not
//     possible), answers HELLO (streaming), then sends one ADC block per block of samples;
//   - DAC blocks are applied at their sample index; a block that arrives after its index is
//     dropped whole (ERROR late_dac); a sample without a value is output as zero, or as the
//     last value if that came in a DAC_HOLD block (at most kMaxHoldSamples; a DAC block or a
//     lost host frame ends it; counted as a held sample either way), and after dac_timeout
//     samples without any value the output is zero and the bridge reports that the host is
//     gone (ERROR dac_timeout) until DAC blocks return;
//   - corrupted host frames are skipped (ERROR crc, at most one per tick), host sequence gaps
//     are reported (ERROR sequence_gap);
//   - a HEARTBEAT with the counters every heartbeat_period.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "rt/dsk/protocol.hpp"
#include "sim/cavity.hpp"
#include "sim/plant.hpp"

namespace gl::tools::bridge {

struct BridgeOptions {
  std::uint16_t firmware_version = 1;
  int max_block_size = rt::dsk::kMaxBlockSize;       // [samples]
  int max_lead_samples = 4096;                       // [samples]
  int idle_tick_samples = 20;                        // advance() step while not streaming [samples]
  double hello_period_s = 0.1;                       // HELLO while not streaming [s]
  double heartbeat_period_s = 0.1;                   // HEARTBEAT while streaming [s]
  std::uint8_t version = rt::dsk::kProtocolVersion;  // version byte of every frame sent
  bool holds = true;  // applies DAC_HOLD blocks, and says so in HELLO (kHelloHolds)
};

struct BridgeCounters {
  std::uint64_t adc_blocks = 0;
  std::uint64_t dac_blocks = 0;  // applied (stored in time)
  rt::dsk::Heartbeat heartbeat;  // what the HEARTBEAT frames carry
  std::uint64_t early_dac_blocks = 0;
  std::uint64_t max_late_samples = 0;  // the latest a late DAC block arrived [samples]
  // Late DAC blocks by how late: <= 20, 40, 100, 200, 1000, more samples.
  std::array<std::uint64_t, 6> late_histogram{};
  std::uint64_t sequence_gaps = 0;
};

class Bridge {
 public:
  Bridge(const sim::CavityOptions& cavity, std::uint64_t seed, const BridgeOptions& options = {});
  // A plant whose light level drifts as it runs (sim::Plant, `--plant KEY*=FACTOR@SECONDS`): the
  // drift is applied before every tick, at the simulated time of its first sample.
  Bridge(const sim::Plant& plant, std::uint64_t seed, const BridgeOptions& options = {});

  // Bytes from the host.
  void receive(std::span<const std::uint8_t> bytes);
  // One tick: block_size samples while streaming (one ADC frame out), idle_tick_samples
  // otherwise. Returns the number of samples simulated.
  int advance();

  // Bytes for the host, oldest first; consume() removes what was sent.
  std::span<const std::uint8_t> output() const noexcept { return out_; }
  void consume(std::size_t n);
  void discard_output() { out_.clear(); }

  // As at power-up: stream stopped, DAC schedule empty, output zero (disconnect, reset).
  void reset_link();
  // Frames sent from now on carry this version byte (fault injection).
  void set_version(std::uint8_t v) noexcept { options_.version = v; }

  bool streaming() const noexcept { return streaming_; }
  int block_size() const noexcept { return block_size_; }
  std::uint64_t sample_index() const noexcept { return next_sample_; }
  std::int16_t dac_output() const noexcept { return dac_now_; }
  double sample_rate_hz() const noexcept { return cavity_.options().sample_rate_hz; }
  const BridgeCounters& counters() const noexcept { return counters_; }
  const sim::Cavity& cavity() const noexcept { return cavity_; }
  rt::dsk::Hello hello() const noexcept;

 private:
  static constexpr std::size_t kSchedule = 16384;  // > max lead + 2 max blocks [samples]

  void handle(const rt::dsk::Frame& f);
  void on_config(const rt::dsk::Config& c);
  void on_dac(const rt::dsk::Frame& f);
  void end_hold() noexcept;
  std::int16_t dac_for(std::uint64_t n);
  void send_hello();
  void send_error(rt::dsk::ErrorCode code, std::uint32_t detail, std::uint64_t index);
  template <class Encode>
  void emit(Encode&& encode);

  BridgeOptions options_;
  sim::Cavity cavity_;
  sim::PlantDrift drift_;
  std::uint64_t simulated_ = 0;  // samples the cavity has run, idle ticks included
  rt::dsk::Parser parser_;
  std::vector<std::uint8_t> out_;
  std::array<std::uint8_t, rt::dsk::kMaxFrameBytes> frame_{};
  std::vector<rt::AdcFrame> block_;

  bool streaming_ = false;
  int block_size_ = 0;
  int lead_ = 0;
  std::uint32_t timeout_samples_ = 0;
  std::uint64_t next_sample_ = 0;  // the next sample the clock produces
  std::uint16_t tx_seq_ = 0;
  bool have_rx_seq_ = false;
  std::uint16_t rx_seq_ = 0;
  bool crc_reported_ = false;  // one ERROR crc per tick at most
  std::uint64_t crc_seen_ = 0;
  // The parser's lifetime counts when the stream last (re)started (the heartbeat's zero).
  std::uint64_t stream_base_crc_ = 0, stream_base_discarded_ = 0;

  // DAC schedule: value and tag (sample index + 1; 0 = empty) per sample, modulo kSchedule.
  std::vector<std::int16_t> dac_value_;
  std::vector<std::uint64_t> dac_tag_;
  // The hold epoch the value was scheduled in if it came in a DAC_HOLD block, else 0. A value
  // may be held over a gap only while its epoch is current; end_hold() starts a new one.
  std::vector<std::uint32_t> dac_hold_;
  std::uint32_t hold_epoch_ = 1;
  bool dac_seen_ = false;
  bool timed_out_ = false;
  std::uint64_t last_valid_ = 0;
  std::int16_t dac_now_ = 0;
  bool hold_now_ = false;  // dac_now_ came from a DAC_HOLD block: held over a gap
  std::uint64_t next_hello_ = 0;
  std::uint64_t next_heartbeat_ = 0;

  BridgeCounters counters_;
};

}  // namespace gl::tools::bridge
