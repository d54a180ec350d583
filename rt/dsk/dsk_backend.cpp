// DskBackend's real-time stream: ADC blocks in, DAC blocks out, over the non-blocking fd the link
// thread opened (dsk_link.cpp), with the protocol's sequence, index and timeout checks. Every
// function here is noexcept and allocation-free; when the stream fails it gives the fd back to
// the link thread (release_link) and never waits for it.
#include "rt/dsk/dsk_backend.hpp"

#include <poll.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstring>

#include "rt/clock.hpp"
#include "rt/dsk/counters.hpp"

namespace gl::rt {

using dsk::bump;
using dsk::get;
using dsk::set;
using dsk::to_ns;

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
        release_link("no frame from the bridge for dsk.lost_after_s; reopening the device");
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
  h.device_errors = static_cast<std::int64_t>(get(c_.bridge_errors));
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
