#include "tools/guidelock-bridge-emu/bridge.hpp"

#include <algorithm>
#include <cmath>

namespace gl::tools::bridge {

namespace dsk = rt::dsk;

Bridge::Bridge(const sim::CavityOptions& cavity, std::uint64_t seed, const BridgeOptions& options)
    : options_(options),
      cavity_(cavity, seed),
      block_(static_cast<std::size_t>(options.max_block_size)),
      dac_value_(kSchedule, 0),
      dac_tag_(kSchedule, 0),
      dac_hold_(kSchedule, 0) {
  out_.reserve(1 << 16);
}

Bridge::Bridge(const sim::Plant& plant, std::uint64_t seed, const BridgeOptions& options)
    : Bridge(plant.options, seed, options) {
  drift_ = plant.drift;
}

dsk::Hello Bridge::hello() const noexcept {
  dsk::Hello h;
  h.firmware_version = options_.firmware_version;
  h.max_block_size = static_cast<std::uint16_t>(options_.max_block_size);
  h.sample_rate_hz = static_cast<std::uint32_t>(std::lround(cavity_.options().sample_rate_hz));
  h.block_size = static_cast<std::uint16_t>(streaming_ ? block_size_ : 0);
  h.adc_channels = 2;
  h.dac_channels = 1;
  h.dac_latency_samples = 1;  // the cavity's DAC sample (sim::Cavity::step)
  h.dac_lead_samples = static_cast<std::uint16_t>(streaming_ ? lead_ : 0);
  h.dac_timeout_samples = streaming_ ? timeout_samples_ : 0;
  h.adc_volts_per_code = static_cast<float>(cavity_.adc_volts_per_code());
  h.dac_volts_per_code = static_cast<float>(1.0 / cavity_.dac_codes_per_volt());
  h.flags = (streaming_ ? dsk::kHelloStreaming : 0) | (options_.holds ? dsk::kHelloHolds : 0);
  return h;
}

template <class Encode>
void Bridge::emit(Encode&& encode) {
  const std::size_t n = encode(std::span<std::uint8_t>(frame_));
  if (n == 0) return;
  // Another version (--wrong-version): the same frame, only its version "wrong".
  if (options_.version != dsk::kProtocolVersion)
    dsk::set_frame_version({frame_.data(), n}, options_.version);
  out_.insert(out_.end(), frame_.begin(), frame_.begin() + static_cast<std::ptrdiff_t>(n));
}

void Bridge::send_hello() {
  const dsk::Hello h = hello();
  emit([&](std::span<std::uint8_t> o) { return dsk::encode_hello(o, tx_seq_++, next_sample_, h); });
}

void Bridge::send_error(dsk::ErrorCode code, std::uint32_t detail, std::uint64_t index) {
  const dsk::ErrorReport e{code, detail, index};
  emit([&](std::span<std::uint8_t> o) { return dsk::encode_error(o, tx_seq_++, next_sample_, e); });
}

void Bridge::consume(std::size_t n) {
  n = std::min(n, out_.size());
  out_.erase(out_.begin(), out_.begin() + static_cast<std::ptrdiff_t>(n));
}

void Bridge::reset_link() {
  streaming_ = false;
  block_size_ = 0;
  parser_.reset();
  out_.clear();
  have_rx_seq_ = false;
  std::fill(dac_tag_.begin(), dac_tag_.end(), 0);
  dac_seen_ = false;
  timed_out_ = false;
  dac_now_ = 0;
  hold_now_ = false;
  next_hello_ = next_sample_;
}

void Bridge::receive(std::span<const std::uint8_t> bytes) {
  while (!bytes.empty()) {
    const std::size_t took = parser_.feed(bytes);
    bytes = bytes.subspan(took);
    dsk::Frame f;
    for (dsk::ParseEvent ev = parser_.next(f); ev != dsk::ParseEvent::kNeedMore;
         ev = parser_.next(f)) {
      if (ev == dsk::ParseEvent::kFrame) {
        handle(f);
      } else if (ev == dsk::ParseEvent::kVersionMismatch) {
        end_hold();  // a frame it cannot read may have been the host's zeros
        send_error(dsk::ErrorCode::kVersionMismatch, f.header.version, 0);
      }
    }
    const dsk::ParserCounters& pc = parser_.counters();
    // The heartbeat counts since the stream (re)started; the parser counts for its lifetime.
    counters_.heartbeat.crc_errors =
        static_cast<std::uint32_t>(pc.crc_errors + pc.bad_headers - stream_base_crc_);
    counters_.heartbeat.bytes_discarded =
        static_cast<std::uint32_t>(pc.bytes_discarded - stream_base_discarded_);
    if (pc.crc_errors + pc.bad_headers > crc_seen_) {
      crc_seen_ = pc.crc_errors + pc.bad_headers;
      end_hold();  // the frame lost may have been the host's zeros
      if (!crc_reported_ && streaming_) {
        send_error(dsk::ErrorCode::kCrc, static_cast<std::uint32_t>(pc.bytes_discarded),
                   next_sample_);
        crc_reported_ = true;
      }
    }
    if (took == 0) break;  // cannot happen: next() always frees a full buffer
  }
}

void Bridge::handle(const dsk::Frame& f) {
  ++counters_.heartbeat.frames_received;
  if (have_rx_seq_ && f.header.seq != static_cast<std::uint16_t>(rx_seq_ + 1) &&
      (f.header.type == dsk::FrameType::kDac || f.header.type == dsk::FrameType::kDacHold)) {
    ++counters_.sequence_gaps;
    end_hold();  // the frames missing may have been the host's zeros
    send_error(dsk::ErrorCode::kSequenceGap, static_cast<std::uint16_t>(f.header.seq - rx_seq_ - 1),
               next_sample_);
  }
  have_rx_seq_ = true;
  rx_seq_ = f.header.seq;
  switch (f.header.type) {
    case dsk::FrameType::kConfig: {
      dsk::Config c;
      if (dsk::decode_config(f.payload, c)) on_config(c);
      break;
    }
    case dsk::FrameType::kDac:
      on_dac(f);
      break;
    case dsk::FrameType::kDacHold:
      // A bridge without kHelloHolds does not know this type (the host never sends it one).
      if (options_.holds) on_dac(f);
      break;
    default:
      break;  // bridge-to-host types: ignored
  }
}

void Bridge::on_config(const dsk::Config& c) {
  std::uint32_t bad = 0;
  if (c.command != dsk::kConfigStart && c.command != dsk::kConfigStop) bad = 4;
  if (c.command == dsk::kConfigStart) {
    if (c.block_size < 1 || c.block_size > options_.max_block_size)
      bad = 1;
    else if (c.dac_lead_samples > options_.max_lead_samples)
      bad = 2;
    else if (c.dac_timeout_samples < 1)
      bad = 3;
  }
  if (bad != 0) {
    send_error(dsk::ErrorCode::kUnsupportedConfig, bad, next_sample_);
    return;
  }
  if (c.command == dsk::kConfigStop) {
    streaming_ = false;
    dac_now_ = 0;
    hold_now_ = false;
    std::fill(dac_tag_.begin(), dac_tag_.end(), 0);
    dac_seen_ = false;
    send_hello();
    next_hello_ = next_sample_ + static_cast<std::uint64_t>(
                                     std::llround(options_.hello_period_s * sample_rate_hz()));
    return;
  }
  const bool same = streaming_ && block_size_ == c.block_size && lead_ == c.dac_lead_samples &&
                    timeout_samples_ == c.dac_timeout_samples;
  if (!same) {
    // (Re)start the stream: a clean DAC schedule, output zero until the first block applies.
    std::fill(dac_tag_.begin(), dac_tag_.end(), 0);
    dac_seen_ = false;
    timed_out_ = false;
    dac_now_ = 0;
    hold_now_ = false;
    counters_.heartbeat = {};
    stream_base_crc_ = parser_.counters().crc_errors + parser_.counters().bad_headers;
    stream_base_discarded_ = parser_.counters().bytes_discarded;
  }
  streaming_ = true;
  block_size_ = c.block_size;
  lead_ = c.dac_lead_samples;
  timeout_samples_ = c.dac_timeout_samples;
  next_heartbeat_ = next_sample_;
  send_hello();
}

void Bridge::end_hold() noexcept {
  // Ends the hold now and for every DAC_HOLD value already scheduled: those are still applied
  // at their index, but a gap after them is zero.
  hold_now_ = false;
  if (++hold_epoch_ == 0) hold_epoch_ = 1;
}

void Bridge::on_dac(const dsk::Frame& f) {
  if (!streaming_) return;
  // A DAC block ends any hold when it arrives, late or not: the host has stopped asking for it
  // (a fault's zeros, the stop ramp, a pulse), and its values are dropped if late.
  if (f.header.type == dsk::FrameType::kDac) end_hold();
  const std::size_t n = f.payload.size() / 2;
  const std::uint64_t at = f.header.sample_index;
  if (at < next_sample_) {
    ++counters_.heartbeat.late_dac_blocks;
    counters_.max_late_samples = std::max(counters_.max_late_samples, next_sample_ - at);
    static constexpr std::uint64_t kEdges[] = {20, 40, 100, 200, 1000};
    std::size_t bin = 0;
    while (bin < 5 && next_sample_ - at > kEdges[bin]) ++bin;
    ++counters_.late_histogram[bin];
    send_error(dsk::ErrorCode::kLateDac, static_cast<std::uint32_t>(next_sample_ - at), at);
    return;
  }
  if (at + n > next_sample_ + kSchedule) {
    ++counters_.early_dac_blocks;
    send_error(dsk::ErrorCode::kEarlyDac, static_cast<std::uint32_t>(at - next_sample_), at);
    return;
  }
  std::array<std::int16_t, rt::dsk::kMaxBlockSize> codes{};
  if (!dsk::decode_dac(f.payload, {codes.data(), n})) return;
  const bool hold = f.header.type == dsk::FrameType::kDacHold;
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint64_t s = at + i;
    dac_value_[s % kSchedule] = codes[i];
    dac_hold_[s % kSchedule] = hold ? hold_epoch_ : 0;
    dac_tag_[s % kSchedule] = s + 1;
  }
  ++counters_.dac_blocks;
}

std::int16_t Bridge::dac_for(std::uint64_t n) {
  const std::size_t slot = n % kSchedule;
  if (dac_tag_[slot] == n + 1) {
    dac_tag_[slot] = 0;
    dac_seen_ = true;
    timed_out_ = false;
    last_valid_ = n;
    dac_now_ = dac_value_[slot];
    hold_now_ = dac_hold_[slot] == hold_epoch_;
    return dac_now_;
  }
  // No value for this sample. After a DAC block: zero, never the last value (holding would
  // stretch a guided-lock pulse into a kick; a zero only shortens it). After a DAC_HOLD block (a
  // linear servo's drive): its last value, which is the force already holding the cavity;
  // zero would take that force away and can cost the lock. The hold lasts at most
  // kMaxHoldSamples and ends at once on any sign that the host wants something else.
  if (!dac_seen_) return 0;  // nothing applied yet since the stream started
  ++counters_.heartbeat.held_samples;
  if (n - last_valid_ > dsk::kMaxHoldSamples) hold_now_ = false;
  if (n - last_valid_ > timeout_samples_) {
    hold_now_ = false;
    if (!timed_out_) {
      timed_out_ = true;
      ++counters_.heartbeat.dac_timeouts;
      send_error(dsk::ErrorCode::kDacTimeout, timeout_samples_, n);
    }
  }
  if (!hold_now_) dac_now_ = 0;
  return dac_now_;
}

int Bridge::advance() {
  crc_reported_ = false;
  if (!drift_.empty()) {
    cavity_.set_light_level(drift_.at(static_cast<double>(simulated_) / sample_rate_hz()));
  }
  simulated_ += static_cast<std::uint64_t>(streaming_ ? block_size_ : options_.idle_tick_samples);
  if (!streaming_) {
    const int n = options_.idle_tick_samples;
    for (int i = 0; i < n; ++i) (void)cavity_.step(0);
    next_sample_ += static_cast<std::uint64_t>(n);
    dac_now_ = 0;
    hold_now_ = false;
    if (next_sample_ >= next_hello_) {
      send_hello();
      next_hello_ = next_sample_ + static_cast<std::uint64_t>(
                                       std::llround(options_.hello_period_s * sample_rate_hz()));
    }
    return n;
  }
  const std::uint64_t first = next_sample_;
  for (int i = 0; i < block_size_; ++i) {
    const std::int16_t code = dac_for(next_sample_);
    const sim::AdcFrame a = cavity_.step(code);
    block_[static_cast<std::size_t>(i)] = rt::AdcFrame{a.pdh, a.trans};
    ++next_sample_;
  }
  const std::span<const rt::AdcFrame> samples(block_.data(), static_cast<std::size_t>(block_size_));
  emit([&](std::span<std::uint8_t> o) { return dsk::encode_adc(o, tx_seq_++, first, samples); });
  ++counters_.adc_blocks;
  if (next_sample_ >= next_heartbeat_) {
    const dsk::Heartbeat hb = counters_.heartbeat;
    emit([&](std::span<std::uint8_t> o) {
      return dsk::encode_heartbeat(o, tx_seq_++, next_sample_, hb);
    });
    next_heartbeat_ =
        next_sample_ +
        static_cast<std::uint64_t>(std::llround(options_.heartbeat_period_s * sample_rate_hz()));
  }
  return block_size_;
}

}  // namespace gl::tools::bridge
