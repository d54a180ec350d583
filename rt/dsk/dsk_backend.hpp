// The DSK6713IF serial bridge backend: ADC blocks in and DAC blocks out over a serial link, in
// the protocol of docs/dsk-bridge-protocol.md (rt/dsk/protocol.hpp).
//
// The bridge's sample clock paces the loop (BackendInfo::paces_loop): read_block() waits for
// the next ADC frame. Each DAC block carries the sample index at which the bridge applies it,
// block_size + dac_lead_samples after the first sample of the ADC block it answers, so the
// output latency is exact whatever the link's jitter, as long as the host answers within the
// lead.
//
// Faults: a sequence or sample-index gap (data were lost), a frame of another protocol version,
// a bridge report of a DAC timeout (it zeroed the output), ADC overflow, early DAC block or
// version mismatch, a read timeout or a lost device make read_block() return kDeviceError or
// kTimeout; the loop then forces the output to zero and latches the fault (rt/loop.hpp).
// Counted but not faults: CRC errors that cost no data, and the bridge's reports of a DAC block
// that missed its index (late, lost or corrupted), for which it output zero one block long (or
// held a servo's DAC_HOLD value);
// persistent misses end in its DAC timeout, which is a fault. The device is reopened
// with exponential backoff by the link thread, a normal-priority thread this backend owns,
// so the RT thread never opens, configures or handshakes. While the link is down, read_block()
// sleeps one block period (so the loop keeps its pace without the device) and reports it.
//
// Threads: the constructor and configure() run at setup (they throw). start(), read_block(),
// write_block() and stop() belong to the RT thread: no allocation, no locks, no system calls
// other than ppoll/read/write on the device and the pacing sleep while it is down. The fd and
// the stream state are owned by whoever the link state says (kUp: the RT thread; otherwise the
// link thread), handed over with release/acquire.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <span>
#include <string>
#include <thread>

#include "params/param_table.hpp"
#include "rt/backend.hpp"
#include "rt/dsk/protocol.hpp"

namespace gl::rt {

struct DskOptions {
  std::string device = "/dev/ttyUSB0";  // the bridge's serial device (or a stable symlink)
  int baud = 12'000'000;                // link rate [bit/s]; [9600, 50e6]; ignored by ptys and
                                        // CDC-ACM devices
  int dac_lead_samples = 60;            // DAC applied this long after the block it answers, beyond
                                        // the block itself [samples]; [0, 4096]
  double dac_timeout_s = 5e-3;          // bridge: no DAC value for this long -> output zero [s];
                                        // [1e-4, 1]
  double read_timeout_s = 20e-3;   // host: no ADC block for this long -> timeout [s]; [1e-3, 1]
  double lost_after_s = 0.5;       // host: timeouts for this long -> reopen the device [s];
                                   // [0.01, 60]
  double connect_timeout_s = 2.0;  // how long a connection attempt waits for HELLO [s];
                                   // [0.05, 60]
  double reconnect_min_s = 0.1;    // first reconnection backoff [s]; [0.01, 10]
  double reconnect_max_s = 5.0;    // backoff cap (doubles each failure) [s]; [0.01, 600]
};

// The keys of [dsk]: numbers and the text `device`.
std::span<const Param<DskOptions>> dsk_params();
ConfigErrors validate(const DskOptions& o);

class DskBackend final : public Backend {
 public:
  static constexpr std::string_view kName = "dsk";

  // Validates `options`; throws std::invalid_argument listing every error.
  explicit DskBackend(const DskOptions& options);
  ~DskBackend() override;
  DskBackend(const DskBackend&) = delete;
  DskBackend& operator=(const DskBackend&) = delete;

  // Opens the device and asks the bridge for its HELLO (stream stopped); throws
  // ConfigException naming the device and what failed (open, no HELLO in time, version,
  // channels, block size the bridge cannot do). Then starts the link thread.
  void configure(int block_size) override;
  BackendInfo info() const noexcept override;
  // The converters' latency past the loop's block: the lead the host asks for and the bridge's
  // own DAC pipeline (HELLO) [samples]. One rule, used by info() and by documented_info().
  static int converter_latency(const DskOptions& o, int bridge_dac_latency_samples) noexcept {
    return o.dac_lead_samples + bridge_dac_latency_samples;
  }
  // The documented bridge's DAC pipeline (docs/dsk-bridge-protocol.md) [samples].
  static constexpr int kDocumentedDacLatencySamples = 1;
  // What info() would say of the documented bridge at `sample_rate_hz`, without opening the
  // device (guidelockd --check-config: a running daemon may be using it).
  static BackendInfo documented_info(const DskOptions& o, double sample_rate_hz) noexcept;
  BackendStatus start() noexcept override;
  BackendStatus read_block(std::span<AdcFrame> frames) noexcept override;
  // gap kHold is sent as DAC_HOLD when the bridge announced it applies those (HELLO kHelloHolds).
  BackendStatus write_block(std::span<const std::int16_t> dac, GapPolicy gap) noexcept override;
  BackendStatus stop() noexcept override;
  BackendHealth health() const noexcept override;

  // Called on the link thread (never the RT thread) with a sentence for the log: link lost,
  // reconnection failed and why, link up again. Set before configure().
  using LinkObserver = std::function<void(const std::string&)>;
  void set_link_observer(LinkObserver observer);

 private:
  enum class Link : std::uint8_t { kDown, kUp, kLost };
  struct Port;  // the Boost.Asio serial port (link thread) and its fd

  void connect_or_throw(bool start_stream);  // link thread / setup: open + handshake
  void link_thread_main();
  // RT: give the fd back to the link thread; `why` (a string literal) and errno say why.
  void release_link(const char* why, int err = 0) noexcept;
  BackendStatus fail(BackendStatus s) noexcept;
  void note_cause(const char* why, int err = 0) noexcept;  // RT: for health().last_cause
  bool flush_tx() noexcept;
  bool send_frame(std::span<const std::uint8_t> frame) noexcept;
  dsk::Config make_config(std::uint8_t command) const noexcept;
  bool send_config(std::uint8_t command) noexcept;  // RT side: CONFIG start or stop
  BackendStatus wait_for_adc(std::span<AdcFrame> frames) noexcept;
  void sleep_block() noexcept;
  void note(const std::string& what);

  DskOptions options_;
  int block_size_ = 0;
  dsk::Hello hello_{};
  std::unique_ptr<Port> port_;
  int fd_ = -1;  // owned per link_

  // RT-side stream state (owned per link_).
  dsk::Parser parser_;
  std::array<std::uint8_t, 4 * dsk::kMaxFrameBytes> tx_{};
  std::size_t tx_begin_ = 0;
  std::size_t tx_end_ = 0;
  std::array<std::uint8_t, dsk::kMaxFrameBytes> frame_buf_{};
  std::uint16_t tx_seq_ = 0;
  bool have_adc_ = false;     // a first ADC block seen since (re)connect
  bool have_rx_seq_ = false;  // a first frame seen since (re)connect
  std::uint16_t last_seq_ = 0;
  std::uint64_t last_index_ = 0;
  std::uint64_t next_apply_ = 0;
  bool answer_pending_ = false;  // a block was read and its DAC block not yet sent
  bool running_ = false;
  bool pending_error_ = false;
  std::int64_t timeout_since_ns_ = -1;
  std::int64_t sleep_deadline_ns_ = 0;
  std::int64_t block_period_ns_ = 0;

  // Link thread.
  std::atomic<Link> link_{Link::kDown};
  std::atomic<const char*> cause_{nullptr};  // the last failure's cause (a string literal)
  std::atomic<int> cause_errno_{0};
  std::atomic<bool> want_stream_{false};
  std::atomic<bool> quit_{false};
  std::mutex mutex_;  // link thread's sleep only; never taken by the RT thread
  std::condition_variable wake_;
  std::thread thread_;
  LinkObserver observer_;

  // Counters: written by one thread each (RT or link), read by any.
  struct Counters {
    std::atomic<std::uint64_t> blocks_read{0}, blocks_written{0}, errors{0};
    std::atomic<BackendStatus> last_error{BackendStatus::kOk};
    std::atomic<std::uint64_t> crc_errors{0}, bad_headers{0}, version_mismatches{0},
        bytes_discarded{0}, sequence_gaps{0}, index_gaps{0}, timeouts{0}, link_losses{0},
        reconnects{0}, failed_connects{0}, bridge_errors{0}, late_dac{0}, dac_timeouts{0},
        tx_overflows{0}, bridge_crc_errors{0}, bridge_held_samples{0};
  };
  Counters c_;
};

}  // namespace gl::rt
