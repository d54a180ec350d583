// A minimal DSK bridge on the master side of a pty, for tests and benchmarks of the dsk
// backend at full speed: answers CONFIG with HELLO, then writes ADC frames (contiguous sequence
// numbers and sample indices) as fast as the host answers them, at most kAhead blocks ahead of
// the DAC blocks it has read back (so a host running while this thread is descheduled waits
// for ADC data instead of filling the pty with DAC frames), and discards the DAC blocks (counting
// DAC and DAC_HOLD frames). It announces DAC_HOLD (kHelloHolds) unless told not to. Its thread
// allocates; the backend's RT calls are what is measured.
#pragma once

#include <fcntl.h>
#include <poll.h>
#include <stdlib.h>
#include <termios.h>
#include <unistd.h>

#include <atomic>
#include <string>
#include <thread>
#include <vector>

#include "rt/dsk/protocol.hpp"

namespace gl::test {

class FastBridge {
 public:
  static constexpr int kBlock = 20;
  static constexpr std::uint64_t kAhead = 32;  // ADC blocks sent ahead of DAC blocks read

  explicit FastBridge(bool holds = true) : holds_(holds) {
    master_ = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
    grantpt(master_);
    unlockpt(master_);
    slave_path_ = ptsname(master_);
    const int slave = ::open(slave_path_.c_str(), O_RDWR | O_NOCTTY);
    termios t{};
    tcgetattr(slave, &t);
    cfmakeraw(&t);
    tcsetattr(slave, TCSANOW, &t);
    ::close(slave);
    thread_ = std::thread([this] { run(); });
  }
  ~FastBridge() {
    quit_ = true;
    thread_.join();
    ::close(master_);
  }
  FastBridge(const FastBridge&) = delete;
  FastBridge& operator=(const FastBridge&) = delete;

  const std::string& slave_path() const { return slave_path_; }
  // DAC frames received since the bridge started, by type.
  std::uint64_t dac_frames() const { return dac_frames_.load(); }
  std::uint64_t dac_hold_frames() const { return dac_hold_frames_.load(); }

  // `frames` ADC frames of kBlock samples, sequence numbers and sample indices contiguous from
  // seq0 and index0, appended to `out`.
  static void append_adc(std::vector<std::uint8_t>& out, int frames, std::uint16_t seq0,
                         std::uint64_t index0) {
    namespace dsk = rt::dsk;
    std::vector<rt::AdcFrame> s(kBlock);
    std::uint8_t buf[dsk::kMaxFrameBytes];
    for (int f = 0; f < frames; ++f) {
      for (int i = 0; i < kBlock; ++i) {
        s[static_cast<std::size_t>(i)] = {static_cast<std::int16_t>(f * 31 + i),
                                          static_cast<std::int16_t>(i)};
      }
      const std::size_t n = dsk::encode_adc(buf, static_cast<std::uint16_t>(seq0 + f),
                                            index0 + static_cast<std::uint64_t>(f) * kBlock, s);
      out.insert(out.end(), buf, buf + n);
    }
  }

 private:
  void run() {
    namespace dsk = rt::dsk;
    dsk::Parser p;
    std::uint16_t seq = 0;
    std::uint64_t index = 0;
    std::uint64_t adc_blocks = 0, dac_blocks = 0;  // of the current stream
    bool streaming = false;
    std::vector<std::uint8_t> pending;
    std::size_t off = 0;
    std::uint8_t buf[dsk::kMaxFrameBytes];
    std::vector<std::uint8_t> rx(8192);
    while (!quit_) {
      pollfd pfd{master_, static_cast<short>(POLLIN | (pending.size() > off ? POLLOUT : 0)), 0};
      ::poll(&pfd, 1, 5);
      const ssize_t n = ::read(master_, rx.data(), rx.size());
      if (n > 0) {
        p.feed({rx.data(), static_cast<std::size_t>(n)});
        dsk::Frame f;
        while (p.next(f) == dsk::ParseEvent::kFrame) {
          if (f.header.type == dsk::FrameType::kDac) ++dac_frames_;
          if (f.header.type == dsk::FrameType::kDacHold) ++dac_hold_frames_;
          if (f.header.type == dsk::FrameType::kDac || f.header.type == dsk::FrameType::kDacHold)
            ++dac_blocks;
          if (f.header.type != dsk::FrameType::kConfig) continue;
          dsk::Config c;
          dsk::decode_config(f.payload, c);
          streaming = c.command == dsk::kConfigStart;
          adc_blocks = dac_blocks = 0;
          dsk::Hello h;
          h.max_block_size = 256;
          h.sample_rate_hz = 200000;
          h.block_size = streaming ? c.block_size : 0;
          h.dac_latency_samples = 1;
          h.dac_lead_samples = c.dac_lead_samples;
          h.dac_timeout_samples = c.dac_timeout_samples;
          h.adc_volts_per_code = 10.0F / 32768;
          h.dac_volts_per_code = 10.0F / 32768;
          h.flags = (streaming ? dsk::kHelloStreaming : 0) | (holds_ ? dsk::kHelloHolds : 0);
          const std::size_t m = dsk::encode_hello(buf, seq++, index, h);
          pending.insert(pending.end(), buf, buf + m);
        }
      }
      if (streaming && adc_blocks < dac_blocks + kAhead) {
        const auto frames = static_cast<int>(dac_blocks + kAhead - adc_blocks);
        append_adc(pending, frames, seq, index);
        seq = static_cast<std::uint16_t>(seq + frames);
        index += static_cast<std::uint64_t>(frames) * kBlock;
        adc_blocks += static_cast<std::uint64_t>(frames);
      }
      if (pending.size() > off) {
        const ssize_t w = ::write(master_, pending.data() + off, pending.size() - off);
        if (w > 0) off += static_cast<std::size_t>(w);
        if (off > 65536) {
          pending.erase(pending.begin(), pending.begin() + static_cast<std::ptrdiff_t>(off));
          off = 0;
        }
      }
    }
  }

  bool holds_ = true;
  std::atomic<std::uint64_t> dac_frames_{0}, dac_hold_frames_{0};
  int master_ = -1;
  std::string slave_path_;
  std::atomic<bool> quit_{false};
  std::thread thread_;
};

}  // namespace gl::test
