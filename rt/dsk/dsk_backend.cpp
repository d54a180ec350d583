#include "rt/dsk/dsk_backend.hpp"

#include <fcntl.h>
#include <poll.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include <fmt/format.h>
#include <boost/asio/io_context.hpp>
#include <boost/asio/serial_port.hpp>

#include "rt/clock.hpp"

namespace gl::rt {
namespace dsk {
int set_custom_baud(int fd, int baud) noexcept;  // custom_baud.cpp
}  // namespace dsk

namespace {

using P = Param<DskOptions>;
using O = DskOptions;

const std::array kParams = {
    P{"baud", "bit/s", "serial link rate (8N1); ptys and CDC-ACM devices ignore it", &O::baud, 9600,
      50e6},
    P{"dac_lead_samples", "samples",
      "DAC blocks apply this long after the ADC block they answer, beyond the block itself",
      &O::dac_lead_samples, 0, 4096},
    P{"dac_timeout", "s", "the bridge outputs zero after this long without a DAC value",
      &O::dac_timeout_s, 1e-4, 1.0},
    P{"read_timeout", "s", "no ADC block for this long is a timeout", &O::read_timeout_s, 1e-3,
      1.0},
    P{"lost_after", "s", "timeouts for this long make the host reopen the device", &O::lost_after_s,
      0.01, 60.0},
    P{"connect_timeout", "s", "a connection attempt waits this long for the bridge's HELLO",
      &O::connect_timeout_s, 0.05, 60.0},
    P{"reconnect_min", "s", "first reconnection backoff", &O::reconnect_min_s, 0.01, 10.0},
    P{"reconnect_max", "s", "reconnection backoff cap (it doubles after each failure)",
      &O::reconnect_max_s, 0.01, 600.0},
};

std::int64_t to_ns(double s) noexcept { return static_cast<std::int64_t>(std::llround(s * 1e9)); }

// Relaxed single-writer counters: a load and a store, no locked instruction.
void bump(std::atomic<std::uint64_t>& c, std::uint64_t by = 1) noexcept {
  c.store(c.load(std::memory_order_relaxed) + by, std::memory_order_relaxed);
}
void set(std::atomic<std::uint64_t>& c, std::uint64_t v) noexcept {
  c.store(v, std::memory_order_relaxed);
}
std::uint64_t get(const std::atomic<std::uint64_t>& c) noexcept {
  return c.load(std::memory_order_relaxed);
}

}  // namespace

namespace {
const std::array kStrings = {
    StringParam<DskOptions>{"device", "the bridge's serial device (or a stable symlink to it)",
                            "a device path",
                            [](DskOptions& o, std::string_view v) {
                              if (v.empty()) return false;
                              o.device = std::string(v);
                              return true;
                            },
                            [](const DskOptions& o) { return o.device; }},
};
}  // namespace

struct DskBackend::Port {
  boost::asio::io_context io;
  boost::asio::serial_port port{io};
};

std::span<const Param<DskOptions>> dsk_params() { return kParams; }
std::span<const StringParam<DskOptions>> dsk_string_params() { return kStrings; }

ConfigErrors validate(const DskOptions& o) {
  ConfigErrors errors;
  check_ranges(o, dsk_params(), errors);
  if (o.device.empty()) {
    errors.push_back({"device", "is empty; give the bridge's serial device, e.g. /dev/ttyUSB0"});
  }
  if (o.reconnect_min_s > o.reconnect_max_s) {
    errors.push_back({"reconnect_min", fmt::format("{:g} s is above reconnect_max ({:g} s)",
                                                   o.reconnect_min_s, o.reconnect_max_s)});
  }
  if (o.lost_after_s < o.read_timeout_s) {
    errors.push_back({"lost_after", fmt::format("{:g} s is below read_timeout ({:g} s)",
                                                o.lost_after_s, o.read_timeout_s)});
  }
  return errors;
}

DskBackend::DskBackend(const DskOptions& options)
    : options_(options), port_(std::make_unique<Port>()) {
  ConfigErrors errors = validate(options_);
  if (!errors.empty()) {
    for (auto& e : errors) e.key = "dsk." + e.key;
    throw std::invalid_argument(join_errors(errors));
  }
}

DskBackend::~DskBackend() {
  quit_.store(true, std::memory_order_release);
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
  boost::system::error_code ec;
  if (port_->port.is_open()) {
    if (link_.load(std::memory_order_acquire) == Link::kUp && running_) stop();
    port_->port.close(ec);
  }
}

void DskBackend::set_link_observer(LinkObserver observer) { observer_ = std::move(observer); }

void DskBackend::note(const std::string& what) {
  if (observer_) observer_(what);
}

void DskBackend::configure(int block_size) {
  if (block_size < 1 || block_size > dsk::kMaxBlockSize) {
    throw std::invalid_argument(
        fmt::format("loop.block_size: {} is out of range for the dsk backend; valid range [1, {}] "
                    "(the protocol's largest ADC frame)",
                    block_size, dsk::kMaxBlockSize));
  }
  if (thread_.joinable()) {
    // Already connected (the daemon configures before deriving, the loop again): same size only.
    if (block_size == block_size_) return;
    throw std::invalid_argument(fmt::format(
        "loop.block_size: the dsk backend is configured for {} samples per block; it cannot "
        "change to {} while running",
        block_size_, block_size));
  }
  block_size_ = block_size;
  connect_or_throw(false);
  const double fs = hello_.sample_rate_hz;
  block_period_ns_ = static_cast<std::int64_t>(std::llround(block_size * 1e9 / fs));
  link_.store(Link::kUp, std::memory_order_release);
  thread_ = std::thread([this] { link_thread_main(); });
}

void DskBackend::connect_or_throw(bool start_stream) {
  namespace asio = boost::asio;
  const std::string& dev = options_.device;
  Port& p = *port_;
  boost::system::error_code ec;
  if (p.port.is_open()) p.port.close(ec);
  fd_ = -1;
  p.port.open(dev, ec);  // Asio opens O_RDWR | O_NOCTTY and makes the line raw
  if (ec)
    throw std::runtime_error(fmt::format("dsk.device: cannot open {}: {}", dev, ec.message()));
  const auto option = [&](const auto& o, std::string_view what) {
    p.port.set_option(o, ec);
    if (ec) {
      throw std::runtime_error(
          fmt::format("dsk.device: cannot set {} on {}: {}", what, dev, ec.message()));
    }
  };
  option(asio::serial_port_base::character_size(8), "8 data bits");
  option(asio::serial_port_base::parity(asio::serial_port_base::parity::none), "no parity");
  option(asio::serial_port_base::stop_bits(asio::serial_port_base::stop_bits::one), "1 stop bit");
  option(asio::serial_port_base::flow_control(asio::serial_port_base::flow_control::none),
         "no flow control");
  const int fd = p.port.native_handle();
  p.port.set_option(asio::serial_port_base::baud_rate(static_cast<unsigned>(options_.baud)), ec);
  if (ec) {
    // Not a standard Bnnn rate: ask the kernel for it directly.
    if (const int err = dsk::set_custom_baud(fd, options_.baud); err != 0) {
      throw std::runtime_error(fmt::format("dsk.baud: {} does not accept {} bit/s: {}", dev,
                                           options_.baud, std::strerror(err)));
    }
  }
  const int flags = ::fcntl(fd, F_GETFL);
  if (flags < 0 || ::fcntl(fd, F_SETFL, flags | O_NONBLOCK) < 0) {
    throw std::runtime_error(
        fmt::format("dsk.device: cannot make {} non-blocking: {}", dev, std::strerror(errno)));
  }
  ::tcflush(fd, TCIOFLUSH);  // stale bytes of an earlier session
  fd_ = fd;
  parser_.reset();
  tx_begin_ = tx_end_ = 0;
  have_adc_ = false;
  have_rx_seq_ = false;
  answer_pending_ = false;
  timeout_since_ns_ = -1;

  // The handshake: CONFIG (start or stop), answered by HELLO; resent every 200 ms.
  const dsk::Config cfg = make_config(start_stream ? dsk::kConfigStart : dsk::kConfigStop);
  std::array<std::uint8_t, dsk::kMaxFrameBytes> buf{};
  const std::int64_t deadline = now_ns() + to_ns(options_.connect_timeout_s);
  std::int64_t resend = 0;
  int foreign_version = 0;  // a frame of another version seen: the likely reason for no HELLO
  for (;;) {
    const std::int64_t now = now_ns();
    if (now >= deadline) {
      if (foreign_version != 0) {
        throw std::runtime_error(fmt::format(
            "dsk.device: the bridge on {} speaks protocol version {}; this host speaks version {}",
            dev, foreign_version, dsk::kProtocolVersion));
      }
      throw std::runtime_error(fmt::format(
          "dsk.device: no HELLO from the bridge on {} within {:g} s (connected, powered, running "
          "the guidelock bridge firmware?)",
          dev, options_.connect_timeout_s));
    }
    if (now >= resend) {
      const std::size_t n = dsk::encode_config(buf, tx_seq_++, 0, cfg);
      if (::write(fd, buf.data(), n) < 0 && errno != EAGAIN) {
        throw std::runtime_error(
            fmt::format("dsk.device: cannot write to {}: {}", dev, std::strerror(errno)));
      }
      resend = now + 200'000'000;
    }
    pollfd pfd{fd, POLLIN, 0};
    const int r = ::poll(&pfd, 1, 20);
    if (r < 0 && errno != EINTR) {
      throw std::runtime_error(
          fmt::format("dsk.device: poll on {}: {}", dev, std::strerror(errno)));
    }
    if (r > 0) {
      const std::span<std::uint8_t> area = parser_.write_area();
      const ssize_t got = ::read(fd, area.data(), area.size());
      if (got > 0) {
        parser_.commit(static_cast<std::size_t>(got));
      } else if (got == 0 || (errno != EAGAIN && errno != EINTR)) {
        throw std::runtime_error(fmt::format("dsk.device: {} closed during the handshake: {}", dev,
                                             got == 0 ? "end of file" : std::strerror(errno)));
      }
    }
    dsk::Frame f;
    for (dsk::ParseEvent ev = parser_.next(f); ev != dsk::ParseEvent::kNeedMore;
         ev = parser_.next(f)) {
      if (ev == dsk::ParseEvent::kVersionMismatch) {
        // Not at once: frames the bridge had queued before it changed may still be arriving.
        foreign_version = f.header.version;
        continue;
      }
      if (ev != dsk::ParseEvent::kFrame) continue;
      if (f.header.type == dsk::FrameType::kError) {
        dsk::ErrorReport e;
        if (dsk::decode_error(f.payload, e) && e.code == dsk::ErrorCode::kUnsupportedConfig) {
          static constexpr std::string_view kWhat[] = {"?", "block size", "DAC lead", "DAC timeout",
                                                       "command"};
          throw std::runtime_error(fmt::format(
              "dsk: the bridge on {} refuses the {} (block size {}, DAC lead {} samples, DAC "
              "timeout {} samples)",
              dev, kWhat[e.detail < 5 ? e.detail : 0], cfg.block_size, cfg.dac_lead_samples,
              cfg.dac_timeout_samples));
        }
        continue;
      }
      if (f.header.type != dsk::FrameType::kHello) continue;  // ADC of a running stream, ...
      dsk::Hello h;
      if (!dsk::decode_hello(f.payload, h)) continue;
      const bool streaming = (h.flags & dsk::kHelloStreaming) != 0;
      if (streaming != start_stream) continue;  // a HELLO sent before our CONFIG arrived
      if (h.adc_channels != 2 || h.dac_channels != 1) {
        throw std::runtime_error(fmt::format(
            "dsk: the bridge on {} has {} ADC and {} DAC channels; guidelock needs 2 ADC (PDH, "
            "transmission) and 1 DAC",
            dev, h.adc_channels, h.dac_channels));
      }
      if (h.sample_rate_hz == 0 || !(h.adc_volts_per_code > 0.0F) ||
          !(h.dac_volts_per_code > 0.0F)) {
        throw std::runtime_error(fmt::format(
            "dsk: the bridge on {} reports sample rate {} Hz and converter scales {:g}/{:g} "
            "V/code; all must be positive",
            dev, h.sample_rate_hz, h.adc_volts_per_code, h.dac_volts_per_code));
      }
      if (h.max_block_size < block_size_) {
        throw std::runtime_error(
            fmt::format("loop.block_size: {} is more than the bridge on {} can do ({} samples)",
                        block_size_, dev, h.max_block_size));
      }
      if (hello_.sample_rate_hz != 0) {
        // A reconnection: the bridge must still be the one the loop was configured for.
        if (h.sample_rate_hz != hello_.sample_rate_hz ||
            h.adc_volts_per_code != hello_.adc_volts_per_code ||
            h.dac_volts_per_code != hello_.dac_volts_per_code ||
            h.dac_latency_samples != hello_.dac_latency_samples ||
            (h.flags & dsk::kHelloHolds) != (hello_.flags & dsk::kHelloHolds)) {
          throw std::runtime_error(fmt::format(
              "dsk: the bridge on {} changed since start (sample rate {} -> {} Hz, DAC latency {} "
              "-> {} samples, converter scales, or whether it holds a servo's output over a "
              "gap); restart guidelockd",
              dev, hello_.sample_rate_hz, h.sample_rate_hz, hello_.dac_latency_samples,
              h.dac_latency_samples));
        }
      }
      if (start_stream &&
          (h.block_size != cfg.block_size || h.dac_lead_samples != cfg.dac_lead_samples ||
           h.dac_timeout_samples != cfg.dac_timeout_samples)) {
        throw std::runtime_error(fmt::format(
            "dsk: the bridge on {} runs block size {}, DAC lead {}, DAC timeout {} samples; asked "
            "for {}, {}, {}",
            dev, h.block_size, h.dac_lead_samples, h.dac_timeout_samples, cfg.block_size,
            cfg.dac_lead_samples, cfg.dac_timeout_samples));
      }
      if (hello_.sample_rate_hz == 0) hello_ = h;  // the reference for reconnections
      return;  // what follows (ADC frames of the stream) stays in parser_ for the RT thread
    }
  }
}

void DskBackend::link_thread_main() {
  double backoff = options_.reconnect_min_s;
  while (!quit_.load(std::memory_order_acquire)) {
    {
      std::unique_lock<std::mutex> lk(mutex_);
      // The RT thread cannot notify (no locks there): look every 10 ms.
      wake_.wait_for(lk, std::chrono::milliseconds(10), [&] {
        return quit_.load(std::memory_order_acquire) ||
               link_.load(std::memory_order_acquire) == Link::kLost;
      });
    }
    if (quit_.load(std::memory_order_acquire)) break;
    if (link_.load(std::memory_order_acquire) != Link::kLost) continue;
    // The RT thread has let go of the device: this thread owns it until kUp again.
    boost::system::error_code ec;
    port_->port.close(ec);
    fd_ = -1;
    link_.store(Link::kDown, std::memory_order_release);
    note(fmt::format("link to {} lost; reconnecting", options_.device));
    while (!quit_.load(std::memory_order_acquire)) {
      {
        std::unique_lock<std::mutex> lk(mutex_);
        wake_.wait_for(lk, std::chrono::duration<double>(backoff),
                       [&] { return quit_.load(std::memory_order_acquire); });
      }
      if (quit_.load(std::memory_order_acquire)) break;
      try {
        connect_or_throw(want_stream_.load(std::memory_order_acquire));
        bump(c_.reconnects);
        note(fmt::format("link to {} up again", options_.device));
        backoff = options_.reconnect_min_s;
        link_.store(Link::kUp, std::memory_order_release);
        break;
      } catch (const std::exception& e) {
        bump(c_.failed_connects);
        boost::system::error_code ignored;
        port_->port.close(ignored);
        fd_ = -1;
        note(fmt::format("reconnection failed: {}; next attempt in {:g} s", e.what(), backoff));
        backoff = std::min(2.0 * backoff, options_.reconnect_max_s);
      }
    }
  }
}

dsk::Config DskBackend::make_config(std::uint8_t command) const noexcept {
  dsk::Config c;
  c.block_size = static_cast<std::uint16_t>(block_size_);
  c.dac_lead_samples = static_cast<std::uint16_t>(options_.dac_lead_samples);
  // The timeout in samples needs the bridge's rate; the first CONFIG (a stop, before any HELLO)
  // does not use it.
  c.dac_timeout_samples =
      hello_.sample_rate_hz > 0
          ? static_cast<std::uint32_t>(std::llround(options_.dac_timeout_s * hello_.sample_rate_hz))
          : 0;
  c.command = command;
  return c;
}

bool DskBackend::send_config(std::uint8_t command) noexcept {
  // Encoded here with the running sequence number: the bridge checks the host's sequence.
  const std::size_t n = dsk::encode_config(frame_buf_, tx_seq_++, 0, make_config(command));
  return send_frame({frame_buf_.data(), n});
}

BackendInfo DskBackend::info() const noexcept {
  BackendInfo i;
  i.name = kName;
  i.sample_rate_hz = hello_.sample_rate_hz;
  i.adc_volts_per_code = hello_.adc_volts_per_code;
  i.dac_codes_per_volt = hello_.dac_volts_per_code > 0.0F ? 1.0 / hello_.dac_volts_per_code : 0.0;
  i.converter_latency_samples = options_.dac_lead_samples + hello_.dac_latency_samples;
  i.paces_loop = true;
  return i;
}

BackendStatus DskBackend::fail(BackendStatus s) noexcept {
  bump(c_.errors);
  c_.last_error.store(s, std::memory_order_relaxed);
  return s;
}

void DskBackend::note_cause(const char* why, int err) noexcept {
  cause_errno_.store(err, std::memory_order_relaxed);
  cause_.store(why, std::memory_order_release);
}

void DskBackend::release_link(const char* why, int err) noexcept {
  note_cause(why, err);
  bump(c_.link_losses);
  have_adc_ = false;
  have_rx_seq_ = false;
  answer_pending_ = false;
  link_.store(Link::kLost, std::memory_order_release);
}

void DskBackend::sleep_block() noexcept {
  const std::int64_t now = now_ns();
  sleep_deadline_ns_ = std::max(sleep_deadline_ns_ + block_period_ns_, now);
  sleep_until_ns(sleep_deadline_ns_);
}

bool DskBackend::flush_tx() noexcept {
  while (tx_begin_ < tx_end_) {
    const ssize_t n = ::write(fd_, tx_.data() + tx_begin_, tx_end_ - tx_begin_);
    if (n > 0) {
      tx_begin_ += static_cast<std::size_t>(n);
      continue;
    }
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && errno == EAGAIN) return true;  // the rest goes with the next frame
    return false;
  }
  tx_begin_ = tx_end_ = 0;
  return true;
}

bool DskBackend::send_frame(std::span<const std::uint8_t> frame) noexcept {
  if (!flush_tx()) {
    release_link("writing to the device failed", errno);
    return false;
  }
  if (tx_begin_ > 0) {
    std::memmove(tx_.data(), tx_.data() + tx_begin_, tx_end_ - tx_begin_);
    tx_end_ -= tx_begin_;
    tx_begin_ = 0;
  }
  if (tx_.size() - tx_end_ < frame.size()) {
    bump(c_.tx_overflows);  // the link does not drain what the stream needs
    note_cause("the device does not take the output as fast as it is sent: transmit buffer full");
    return false;
  }
  std::memcpy(tx_.data() + tx_end_, frame.data(), frame.size());
  tx_end_ += frame.size();
  if (!flush_tx()) {
    release_link("writing to the device failed", errno);
    return false;
  }
  return true;
}

BackendStatus DskBackend::start() noexcept {
  if (block_size_ == 0) return fail(BackendStatus::kNotConfigured);
  running_ = true;
  want_stream_.store(true, std::memory_order_release);
  sleep_deadline_ns_ = now_ns();
  timeout_since_ns_ = -1;
  if (link_.load(std::memory_order_acquire) == Link::kUp) {
    have_adc_ = false;
    if (!send_config(dsk::kConfigStart)) {
      note_cause("sending the start configuration to the bridge failed");
      return fail(BackendStatus::kDeviceError);
    }
  }
  return BackendStatus::kOk;
}

BackendStatus DskBackend::stop() noexcept {
  want_stream_.store(false, std::memory_order_release);
  if (running_ && link_.load(std::memory_order_acquire) == Link::kUp) {
    send_config(dsk::kConfigStop);
    // Give the stop frame its chance to leave: a bounded wait, at setup/teardown only.
    for (int i = 0; i < 50 && tx_begin_ < tx_end_; ++i) {
      sleep_until_ns(now_ns() + 1'000'000);
      if (!flush_tx()) break;
    }
  }
  running_ = false;
  return BackendStatus::kOk;
}

BackendStatus DskBackend::read_block(std::span<AdcFrame> frames) noexcept {
  if (!running_) return fail(BackendStatus::kNotConfigured);
  if (frames.size() != static_cast<std::size_t>(block_size_)) {
    return fail(BackendStatus::kWrongSize);
  }
  if (link_.load(std::memory_order_acquire) != Link::kUp) {
    sleep_block();  // keep the loop's pace without the device
    return fail(BackendStatus::kDeviceError);
  }
  pending_error_ = false;
  BackendStatus s = wait_for_adc(frames);
  const dsk::ParserCounters& pc = parser_.counters();
  set(c_.crc_errors, pc.crc_errors);
  set(c_.bad_headers, pc.bad_headers);
  set(c_.version_mismatches, pc.version_mismatches);
  set(c_.bytes_discarded, pc.bytes_discarded);
  if (s == BackendStatus::kOk && pending_error_) s = BackendStatus::kDeviceError;
  if (s != BackendStatus::kOk) return fail(s);
  bump(c_.blocks_read);
  return s;
}

BackendStatus DskBackend::wait_for_adc(std::span<AdcFrame> frames) noexcept {
  const std::int64_t deadline = now_ns() + to_ns(options_.read_timeout_s);
  for (;;) {
    dsk::Frame f;
    const dsk::ParseEvent ev = parser_.next(f);
    if (ev == dsk::ParseEvent::kVersionMismatch) {
      pending_error_ = true;  // the bridge was replaced or reflashed: nothing it says is ours
      note_cause("a frame of another protocol version: the bridge was replaced or reflashed");
      continue;
    }
    if (ev == dsk::ParseEvent::kCrcError || ev == dsk::ParseEvent::kBadHeader) {
      continue;  // counted by the parser; a lost ADC block shows as a sequence gap
    }
    if (ev == dsk::ParseEvent::kFrame) {
      // One sequence per direction over every frame type: a gap is a lost frame, whatever it
      // carried (a lost ADC block also shows as a jump of the sample index).
      if (have_rx_seq_ && f.header.seq != static_cast<std::uint16_t>(last_seq_ + 1)) {
        bump(c_.sequence_gaps);
        pending_error_ = true;
        note_cause("a frame from the bridge was lost: sequence gap");
      }
      have_rx_seq_ = true;
      last_seq_ = f.header.seq;
      switch (f.header.type) {
        case dsk::FrameType::kAdc: {
          if (!dsk::decode_adc(f.payload, frames)) {
            pending_error_ = true;  // a block of another size: not the configured stream
            note_cause("an ADC block of another size than the configured block_size");
            continue;
          }
          const std::uint64_t index = f.header.sample_index;
          if (have_adc_ && index != last_index_ + static_cast<std::uint64_t>(block_size_)) {
            bump(c_.index_gaps);
            pending_error_ = true;
            note_cause("ADC blocks were lost: the sample index jumped");
          }
          have_adc_ = true;
          last_index_ = index;
          next_apply_ = index + static_cast<std::uint64_t>(block_size_ + options_.dac_lead_samples);
          answer_pending_ = true;
          timeout_since_ns_ = -1;
          return BackendStatus::kOk;
        }
        case dsk::FrameType::kHello: {
          dsk::Hello h;
          if (have_adc_ && dsk::decode_hello(f.payload, h) &&
              (h.flags & dsk::kHelloStreaming) == 0) {
            // The bridge stopped streaming (it restarted): handshake again.
            release_link("the bridge restarted: HELLO without streaming; handshaking again");
            return BackendStatus::kDeviceError;
          }
          continue;
        }
        case dsk::FrameType::kHeartbeat: {
          dsk::Heartbeat hb;
          if (dsk::decode_heartbeat(f.payload, hb)) {
            set(c_.bridge_crc_errors, hb.crc_errors);
            set(c_.bridge_held_samples, hb.held_samples);
          }
          continue;
        }
        case dsk::FrameType::kError: {
          dsk::ErrorReport e;
          if (!dsk::decode_error(f.payload, e)) continue;
          bump(c_.bridge_errors);
          switch (e.code) {
            case dsk::ErrorCode::kLateDac:
            case dsk::ErrorCode::kSequenceGap:
            case dsk::ErrorCode::kCrc:
              // One DAC block missed its index (late, lost or corrupted): the bridge output
              // zero for that block, or held a servo's DAC_HOLD value over it. Counted, not a
              // fault: one missed block must not drop a lock. If they persist, the DAC
              // timeout below fires.
              if (e.code == dsk::ErrorCode::kLateDac) bump(c_.late_dac);
              break;
            case dsk::ErrorCode::kDacTimeout:
              bump(c_.dac_timeouts);  // the bridge zeroed the output: the loop must know
              pending_error_ = true;
              note_cause("the bridge's DAC timed out: no output came in time, and it zeroed it");
              break;
            default:  // overflow (ADC data lost), version, early DAC, refused configuration
              pending_error_ = true;
              note_cause(
                  "the bridge reported an error: ADC overflow, version, early DAC or refused "
                  "configuration; see the bridge_errors counter");
              break;
          }
          continue;
        }
        case dsk::FrameType::kConfig:
        case dsk::FrameType::kDac:
        case dsk::FrameType::kDacHold:
          continue;  // host-to-bridge types never come from the bridge; ignore
      }
      continue;
    }
    // kNeedMore: wait for the device.
    const std::int64_t now = now_ns();
    if (now >= deadline) {
      bump(c_.timeouts);
      answer_pending_ = false;
      if (timeout_since_ns_ < 0) {
        timeout_since_ns_ = now;
      } else if (now - timeout_since_ns_ >= to_ns(options_.lost_after_s)) {
        // Silent for too long: reopen, the bridge may have been power-cycled.
        release_link("no frame from the bridge for lost_after; reopening the device");
      }
      return BackendStatus::kTimeout;
    }
    pollfd pfd{fd_, POLLIN, 0};
    const timespec wait = to_timespec(deadline - now);
    const int r = ::ppoll(&pfd, 1, &wait, nullptr);
    if (r < 0) {
      if (errno == EINTR) continue;
      release_link("ppoll on the device failed", errno);
      return BackendStatus::kDeviceError;
    }
    if (r == 0) continue;
    if ((pfd.revents & POLLIN) == 0) {  // POLLHUP, POLLERR, POLLNVAL: the device went away
      release_link((pfd.revents & POLLHUP) != 0 ? "the device hung up: unplugged or closed"
                                                : "the device reported an error: POLLERR");
      return BackendStatus::kDeviceError;
    }
    const std::span<std::uint8_t> area = parser_.write_area();
    const ssize_t n = ::read(fd_, area.data(), area.size());
    if (n > 0) {
      parser_.commit(static_cast<std::size_t>(n));
    } else if (n == 0) {
      release_link("end of file on the device: it was closed");
      return BackendStatus::kDeviceError;
    } else if (errno != EAGAIN && errno != EINTR) {
      release_link("reading from the device failed", errno);
      return BackendStatus::kDeviceError;
    }
  }
}

BackendStatus DskBackend::write_block(std::span<const std::int16_t> dac, GapPolicy gap) noexcept {
  if (!running_) return fail(BackendStatus::kNotConfigured);
  if (dac.size() != static_cast<std::size_t>(block_size_)) return fail(BackendStatus::kWrongSize);
  if (link_.load(std::memory_order_acquire) != Link::kUp) return fail(BackendStatus::kDeviceError);
  // Only a block that answers a block read: after a failed read there is no index to apply at.
  if (!answer_pending_) return BackendStatus::kOk;
  answer_pending_ = false;
  const bool hold = gap == GapPolicy::kHold && (hello_.flags & dsk::kHelloHolds) != 0;
  const std::size_t n = dsk::encode_dac(frame_buf_, tx_seq_++, next_apply_, dac,
                                        hold ? dsk::FrameType::kDacHold : dsk::FrameType::kDac);
  if (n == 0 || !send_frame({frame_buf_.data(), n})) return fail(BackendStatus::kDeviceError);
  bump(c_.blocks_written);
  return BackendStatus::kOk;
}

BackendHealth DskBackend::health() const noexcept {
  BackendHealth h;
  h.blocks_read = get(c_.blocks_read);
  h.blocks_written = get(c_.blocks_written);
  h.errors = get(c_.errors);
  h.last_error = c_.last_error.load(std::memory_order_relaxed);
  h.link_up = link_.load(std::memory_order_acquire) == Link::kUp;
  h.last_cause = cause_.load(std::memory_order_acquire);
  h.last_cause_errno = cause_errno_.load(std::memory_order_relaxed);
  h.add("crc_errors", get(c_.crc_errors));
  h.add("bad_headers", get(c_.bad_headers));
  h.add("version_mismatches", get(c_.version_mismatches));
  h.add("bytes_discarded", get(c_.bytes_discarded));
  h.add("sequence_gaps", get(c_.sequence_gaps));
  h.add("index_gaps", get(c_.index_gaps));
  h.add("timeouts", get(c_.timeouts));
  h.add("link_losses", get(c_.link_losses));
  h.add("reconnects", get(c_.reconnects));
  h.add("failed_connects", get(c_.failed_connects));
  h.add("tx_overflows", get(c_.tx_overflows));
  h.add("bridge_errors", get(c_.bridge_errors));
  h.add("bridge_late_dac", get(c_.late_dac));
  h.add("bridge_dac_timeouts", get(c_.dac_timeouts));
  h.add("bridge_crc_errors", get(c_.bridge_crc_errors));
  h.add("bridge_held_samples", get(c_.bridge_held_samples));
  return h;
}

}  // namespace gl::rt
