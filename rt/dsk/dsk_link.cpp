// DskBackend's link (docs/dsk-bridge-protocol.md): opening the serial device, its termios
// settings, the handshake and its checks (hello_check.hpp), the link thread's reconnection with
// backoff, and the [dsk] table. None of it runs on the RT thread: it allocates, throws, sleeps and
// takes the link thread's mutex. The RT stream is dsk_backend.cpp.
#include "rt/dsk/dsk_backend.hpp"

#include <fcntl.h>
#include <poll.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstring>
#include <stdexcept>

#include <fmt/format.h>
#include <boost/asio/io_context.hpp>
#include <boost/asio/serial_port.hpp>

#include "rt/clock.hpp"
#include "rt/dsk/counters.hpp"
#include "rt/dsk/hello_check.hpp"

namespace gl::rt {
namespace dsk {
int set_custom_baud(int fd, int baud) noexcept;  // custom_baud.cpp
}  // namespace dsk

using dsk::bump;
using dsk::to_ns;

namespace {

using P = Param<DskOptions>;
using O = DskOptions;

const std::array kParams = {
    P{"baud", "bit/s", "serial link rate (8N1); ptys and CDC-ACM devices ignore it", &O::baud, 9600,
      50e6},
    P{"dac_lead_samples", "samples",
      "DAC blocks apply this long after the ADC block they answer, beyond the block itself",
      &O::dac_lead_samples, 0, 4096},
    P{"dac_timeout_s", "s", "the bridge outputs zero after this long without a DAC value",
      &O::dac_timeout_s, 1e-4, 1.0, "dac_timeout"},
    P{"read_timeout_s", "s", "no ADC block for this long is a timeout", &O::read_timeout_s, 1e-3,
      1.0, "read_timeout"},
    P{"lost_after_s", "s", "timeouts for this long make the host reopen the device",
      &O::lost_after_s, 0.01, 60.0, "lost_after"},
    P{"connect_timeout_s", "s", "a connection attempt waits this long for the bridge's HELLO",
      &O::connect_timeout_s, 0.05, 60.0, "connect_timeout"},
    P{"reconnect_min_s", "s", "first reconnection backoff", &O::reconnect_min_s, 0.01, 10.0,
      "reconnect_min"},
    P{"reconnect_max_s", "s", "reconnection backoff cap (it doubles after each failure)",
      &O::reconnect_max_s, 0.01, 600.0, "reconnect_max"},
    P{"device", "", "the bridge's serial device (or a stable symlink to it)",
      TextField<O>{"a device path, e.g. /dev/ttyUSB0",
                   [](DskOptions& o, std::string_view v) {
                     if (v.empty()) return false;
                     o.device = std::string(v);
                     return true;
                   },
                   [](const DskOptions& o) { return o.device; }}},
};

}  // namespace

struct DskBackend::Port {
  boost::asio::io_context io;
  boost::asio::serial_port port{io};
};

std::span<const Param<DskOptions>> dsk_params() { return kParams; }

ConfigErrors validate(const DskOptions& o) {
  ConfigErrors errors;
  check_ranges(o, dsk_params(), errors);
  if (o.reconnect_min_s > o.reconnect_max_s) {
    errors.push_back({"reconnect_min_s", fmt::format("{:g} s is above reconnect_max_s ({:g} s)",
                                                     o.reconnect_min_s, o.reconnect_max_s)});
  }
  if (o.lost_after_s < o.read_timeout_s) {
    errors.push_back({"lost_after_s", fmt::format("{:g} s is below read_timeout_s ({:g} s)",
                                                  o.lost_after_s, o.read_timeout_s)});
  }
  return errors;
}

DskBackend::DskBackend(const DskOptions& options)
    : options_(options), port_(std::make_unique<Port>()) {
  ConfigErrors errors = validate(options_);
  if (!errors.empty()) throw ConfigException(prefixed(std::move(errors), "dsk."));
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
    throw ConfigException("loop.block_size",
                          fmt::format("{} is out of range for the dsk backend; valid range [1, {}] "
                                      "(the protocol's largest ADC frame)",
                                      block_size, dsk::kMaxBlockSize));
  }
  if (thread_.joinable()) {
    // Already connected (the daemon configures before deriving, the loop again): same size only.
    if (block_size == block_size_) return;
    throw ConfigException("loop.block_size",
                          fmt::format("the dsk backend is configured for {} samples per block; it "
                                      "cannot change to {} while running",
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
  if (ec) throw ConfigException("dsk.device", fmt::format("cannot open {}: {}", dev, ec.message()));
  const auto option = [&](const auto& o, std::string_view what) {
    p.port.set_option(o, ec);
    if (ec) {
      throw ConfigException("dsk.device",
                            fmt::format("cannot set {} on {}: {}", what, dev, ec.message()));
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
      throw ConfigException("dsk.baud", fmt::format("{} does not accept {} bit/s: {}", dev,
                                                    options_.baud, std::strerror(err)));
    }
  }
  const int flags = ::fcntl(fd, F_GETFL);
  if (flags < 0 || ::fcntl(fd, F_SETFL, flags | O_NONBLOCK) < 0) {
    throw ConfigException(
        "dsk.device", fmt::format("cannot make {} non-blocking: {}", dev, std::strerror(errno)));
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
        throw ConfigException(
            "dsk.device",
            fmt::format("the bridge on {} speaks protocol version {}; this host speaks version {}",
                        dev, foreign_version, dsk::kProtocolVersion));
      }
      throw ConfigException(
          "dsk.device",
          fmt::format("no HELLO from the bridge on {} within {:g} s (connected, powered, running "
                      "the guidelock bridge firmware?)",
                      dev, options_.connect_timeout_s));
    }
    if (now >= resend) {
      const std::size_t n = dsk::encode_config(buf, tx_seq_++, 0, cfg);
      if (::write(fd, buf.data(), n) < 0 && errno != EAGAIN) {
        throw ConfigException("dsk.device",
                              fmt::format("cannot write to {}: {}", dev, std::strerror(errno)));
      }
      resend = now + 200'000'000;
    }
    pollfd pfd{fd, POLLIN, 0};
    const int r = ::poll(&pfd, 1, 20);
    if (r < 0 && errno != EINTR) {
      throw ConfigException("dsk.device", fmt::format("poll on {}: {}", dev, std::strerror(errno)));
    }
    if (r > 0) {
      const std::span<std::uint8_t> area = parser_.write_area();
      const ssize_t got = ::read(fd, area.data(), area.size());
      if (got > 0) {
        parser_.commit(static_cast<std::size_t>(got));
      } else if (got == 0 || (errno != EAGAIN && errno != EINTR)) {
        throw ConfigException("dsk.device",
                              fmt::format("{} closed during the handshake: {}", dev,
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
        if (dsk::decode_error(f.payload, e)) {
          if (auto refusal = dsk::config_refusal(e, dev, cfg)) throw ConfigException({*refusal});
        }
        continue;
      }
      if (f.header.type != dsk::FrameType::kHello) continue;  // ADC of a running stream, ...
      dsk::Hello h;
      if (!dsk::decode_hello(f.payload, h)) continue;
      const bool streaming = (h.flags & dsk::kHelloStreaming) != 0;
      if (streaming != start_stream) continue;  // a HELLO sent before our CONFIG arrived
      const dsk::HelloExpectation expected{dev, cfg,
                                           hello_.sample_rate_hz != 0 ? &hello_ : nullptr};
      if (auto refusal = dsk::check_hello(h, expected)) throw ConfigException({*refusal});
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

BackendInfo DskBackend::info() const noexcept {
  BackendInfo i;
  i.name = kName;
  i.sample_rate_hz = hello_.sample_rate_hz;
  i.adc_volts_per_code = hello_.adc_volts_per_code;
  i.dac_codes_per_volt = hello_.dac_volts_per_code > 0.0F ? 1.0 / hello_.dac_volts_per_code : 0.0;
  i.converter_latency_samples = converter_latency(options_, hello_.dac_latency_samples);
  i.paces_loop = true;
  return i;
}

BackendInfo DskBackend::documented_info(const DskOptions& o, double sample_rate_hz) noexcept {
  BackendInfo i;
  i.name = kName;
  i.sample_rate_hz = sample_rate_hz;
  i.converter_latency_samples = converter_latency(o, kDocumentedDacLatencySamples);
  i.paces_loop = true;
  return i;
}

}  // namespace gl::rt
