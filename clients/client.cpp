#include "clients/client.hpp"

#include "idl/presence.hpp"

#include <unistd.h>

#include <fmt/format.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>
#include <random>
#include <set>
#include <stdexcept>
#include <thread>

namespace gl::client {
namespace {

// CommandAck.client is string<64>: an id longer than that could not be answered.
constexpr std::size_t kMaxClientId = dds::kMaxClientId;

std::string default_client_id() {
  char host[256] = {0};
  gethostname(host, sizeof host - 1);
  return client_id_for(host);
}

std::string checked_client_id(std::string id) {
  if (id.size() > kMaxClientId) {
    throw std::invalid_argument(
        fmt::format("client id \"{}\" is longer than {} characters", id, kMaxClientId));
  }
  return id;
}

Ack to_ack(const gl_msg_CommandAck& a) {
  return Ack{a.result, a.reason, a.state, a.param_revision};
}

}  // namespace

std::string client_id_for(std::string_view host) {
  std::random_device rd;
  const std::string suffix = fmt::format("-{}-{:04x}", getpid(), rd() & 0xffff);
  std::string h(host);
  if (h.size() + suffix.size() > kMaxClientId) h.resize(kMaxClientId - suffix.size());
  return h + suffix;
}

Client::Client(std::string cavity, std::string client_id, const dds::SecurityOptions& security)
    : cavity_(std::move(cavity)),
      id_(client_id.empty() ? default_client_id() : checked_client_id(std::move(client_id))),
      secure_(security.enabled),
      participant_(0, security),
      commands_(participant_, cavity_, dds::Profile::kCommand),
      acks_(participant_, cavity_, dds::Profile::kCommandAck),
      waitset_(participant_) {
  waitset_.attach_reader(acks_.get());
  std::random_device rd;
  next_correlation_ = (static_cast<std::uint64_t>(rd()) << 32) ^ rd();
}

bool Client::wait_for_daemon(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (commands_.matched_readers() < 1 || acks_.matched_writers() < 1) {
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return true;
}

std::optional<Ack> Client::wait_ack(std::uint64_t correlation,
                                    std::chrono::steady_clock::time_point deadline) {
  for (auto it = early_.begin(); it != early_.end(); ++it) {
    if (it->first == correlation) {
      Ack a = it->second;
      early_.erase(it);
      return a;
    }
  }
  while (std::chrono::steady_clock::now() < deadline) {
    acks_.take_each([&](const gl_msg_CommandAck& a, const dds_sample_info_t&) {
      if (id_ == a.client) early_.emplace_back(a.correlation, to_ack(a));
    });
    for (auto it = early_.begin(); it != early_.end(); ++it) {
      if (it->first == correlation) {
        Ack a = it->second;
        early_.erase(it);
        return a;
      }
    }
    // Answers to earlier correlations (e.g. replayed history) are of no further use.
    early_.clear();
    const auto left = deadline - std::chrono::steady_clock::now();
    if (left <= std::chrono::nanoseconds::zero()) break;
    waitset_.wait(std::min<std::chrono::nanoseconds>(left, std::chrono::milliseconds(50)));
  }
  return std::nullopt;
}

CommandOutcome Client::send(const CommandSpec& spec, std::chrono::milliseconds timeout,
                            std::optional<std::uint64_t> correlation) {
  CommandOutcome out;
  if (std::string error = command_fit_error(spec); !error.empty()) {
    out.exit = kUsage;
    out.message = error + " (nothing was sent)";
    return out;
  }
  const auto t0 = std::chrono::steady_clock::now();
  const auto deadline = t0 + timeout;
  if (!wait_for_daemon(timeout)) {
    NotFound nf = not_found(cavity_, std::chrono::duration<double>(timeout).count(), secure_);
    out.exit = nf.exit;
    out.message = std::move(nf.message);
    return out;
  }
  // The topic's strings are unbounded (char*): they point into these for the write.
  gl_msg_Command c{};
  c.cavity = const_cast<char*>(cavity_.c_str());
  c.client = const_cast<char*>(id_.c_str());
  c.correlation = correlation ? *correlation : next_correlation_++;
  c.kind = spec.kind;
  c.strategy = const_cast<char*>(spec.strategy.c_str());
  c.mode = const_cast<char*>(spec.mode.c_str());
  c.ratio_given = !std::isnan(spec.ratio);  // NaN: the daemon's default
  c.ratio = spec.ratio;
  std::vector<gl_msg_Setting> settings(spec.settings.size());
  for (std::size_t i = 0; i < spec.settings.size(); ++i) {
    settings[i].name = const_cast<char*>(spec.settings[i].first.c_str());
    settings[i].value = spec.settings[i].second;
  }
  const auto n = static_cast<std::uint32_t>(settings.size());
  c.settings = {n, n, settings.data(), false};
  c.snapshot = const_cast<char*>(spec.snapshot.c_str());
  // What remains of the wait after discovery is what the command gets.
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
      deadline - std::chrono::steady_clock::now());
  const auto valid_until =
      spec.valid_until.value_or(command_deadline(std::chrono::system_clock::now(), left));
  c.valid_until_ns = static_cast<std::uint64_t>(std::max<std::int64_t>(
      1, std::chrono::duration_cast<std::chrono::nanoseconds>(valid_until.time_since_epoch())
             .count()));

  const auto sent = std::chrono::steady_clock::now();
  const dds_return_t rc = commands_.write(c);
  if (rc < 0) {
    out.exit = rc == DDS_RETCODE_TIMEOUT ? kTimeout : kDdsError;
    out.message = fmt::format("sending the command failed: {}", dds_strretcode(rc));
    return out;
  }
  // ACCEPTED comes first when the daemon queued the command; a rejection at validation comes
  // alone. Either way the final answer ends the wait. With no answer at all after a second,
  // the same (client, correlation) is written again, each second until the deadline: the
  // daemon may have answered before it matched this client's ack reader, with more answers
  // to others since than it replays to a new reader (a flood); a repeated command is answered
  // again and never executed twice (the daemon's duplicate window).
  auto resend_at = sent + std::chrono::seconds(1);
  while (!out.final) {
    const auto until = out.accepted ? deadline : std::min(deadline, resend_at);
    std::optional<Ack> a = wait_ack(c.correlation, until);
    if (!a) {
      if (out.accepted || std::chrono::steady_clock::now() >= deadline) break;
      if (commands_.write(c) < 0) break;
      ++out.resends;
      resend_at = std::chrono::steady_clock::now() + std::chrono::seconds(1);
      continue;
    }
    const auto elapsed = std::chrono::steady_clock::now() - sent;
    if (a->status == gl_msg_ACCEPTED) {
      if (!out.accepted) {
        out.accepted = a;
        out.to_accepted = elapsed;
      }
    } else {
      out.final = a;
      out.to_final = elapsed;
    }
  }
  if (!out.final) {
    out.exit = kTimeout;
    out.message = out.accepted
                      ? fmt::format(
                            "no answer from cavity '{}' within {:.1f} s: the command was accepted "
                            "but its completion was not seen; check `guidelockctl status`",
                            cavity_, std::chrono::duration<double>(timeout).count())
                      : fmt::format(
                            "no answer from cavity '{}' within {:.1f} s; the daemon will not "
                            "execute this command after its deadline, which has passed",
                            cavity_, std::chrono::duration<double>(timeout).count());
  } else if (out.final->status == gl_msg_REJECTED) {
    out.exit = kRejected;
    out.message = "rejected: " + out.final->reason;
  }
  return out;
}

std::chrono::system_clock::time_point command_deadline(std::chrono::system_clock::time_point sent,
                                                       std::chrono::milliseconds timeout) {
  const auto margin = std::min<std::chrono::milliseconds>(timeout / 5, std::chrono::seconds(1));
  return sent + timeout - margin;
}

std::string command_fit_error(const CommandSpec& spec) {
  // The daemon's limits (see the IDL), checked here so that nothing is sent that it refuses
  // for its size; strategy and mode names are the daemon's to judge.
  constexpr std::size_t kKey = dds::kMaxSettingName;
  if (spec.settings.size() > gl_msg_MAX_SETTINGS) {
    return fmt::format("{} settings in one set; one command holds at most {}", spec.settings.size(),
                       gl_msg_MAX_SETTINGS);
  }
  for (const auto& [key, value] : spec.settings) {
    if (key.size() > kKey) {
      return fmt::format("'{}' is not a parameter: keys are at most {} characters", key, kKey);
    }
  }
  return {};
}

std::optional<std::pair<std::string, double>> parse_setting(const std::string& text,
                                                            std::string& error) {
  const auto eq = text.find('=');
  if (eq == std::string::npos || eq == 0 || eq + 1 == text.size()) {
    error = "'" + text + "' is not KEY=VALUE";
    return std::nullopt;
  }
  const std::string key = text.substr(0, eq);
  const std::string value = text.substr(eq + 1);
  // Booleans as the configuration file writes them (the topic carries numbers).
  if (value == "true" || value == "false") return std::make_pair(key, value == "true" ? 1.0 : 0.0);
  double v = 0.0;
  const auto [ptr, ec] = std::from_chars(value.data(), value.data() + value.size(), v);
  if (ec != std::errc() || ptr != value.data() + value.size() || !std::isfinite(v)) {
    error = "'" + value + "' (for " + key + ") is not a finite number, true or false";
    return std::nullopt;
  }
  return std::make_pair(key, v);
}

std::string no_daemon_hint(bool secured) {
  return secured ? std::string()
                 : "; if it runs with DDS Security, this client needs --secure DIR "
                   "(docs/security.md)";
}

NotFound not_found(const std::string& cavity, double timeout_s, bool secured) {
  if (const auto local = presence::find_local(cavity)) {
    return {kTimeout, fmt::format("no answer from cavity '{}' over DDS within {:.1f} s: {}{}",
                                  cavity, timeout_s, presence::describe(cavity, *local),
                                  local->stopped ? std::string() : no_daemon_hint(secured))};
  }
  return {kNoDaemon,
          fmt::format("no guidelockd for cavity '{}' answered within {:.1f} s ({}){}", cavity,
                      timeout_s, dds::effective_config_source(), no_daemon_hint(secured))};
}

std::string duplicate_setting_error(const std::vector<std::pair<std::string, double>>& settings) {
  const auto bare = [](std::string_view k) {
    for (const std::string_view p : {"lock.", "servo."}) {
      if (k.starts_with(p)) return k.substr(p.size());
    }
    return k;
  };
  for (std::size_t i = 0; i < settings.size(); ++i) {
    for (std::size_t j = 0; j < i; ++j) {
      if (bare(settings[i].first) == bare(settings[j].first)) {
        return fmt::format("'{}' is given twice ('{}' and '{}'); give each parameter once",
                           bare(settings[i].first), settings[j].first, settings[i].first);
      }
    }
  }
  return {};
}

FetchOutcome fetch_snapshot(Client& client, const std::string& id,
                            std::chrono::milliseconds timeout) {
  using Clock = std::chrono::steady_clock;
  FetchOutcome out;
  const auto t0 = Clock::now();
  const auto deadline = t0 + timeout;
  // In this client's own partition, before it asks: the daemon makes a writer there for the
  // fetch and waits for this reader to match it (volatile: nothing is written before).
  dds::Reader<gl_msg_SnapshotData> data(client.participant(),
                                        dds::fetch_partition(client.cavity(), client.id()),
                                        dds::Profile::kSnapshotData);
  std::random_device rd;
  const std::uint64_t correlation = (std::uint64_t{rd()} << 32 | rd()) | 1;
  CommandSpec spec;
  spec.kind = gl_msg_FETCH_SNAPSHOT;
  spec.snapshot = id;
  std::uint64_t total = 0;
  bool sized = false;
  std::uint64_t covered = 0;
  std::set<std::uint64_t> offsets;
  const auto take = [&] {
    data.take_each(
        [&](const gl_msg_SnapshotData& d, const dds_sample_info_t&) {
          if (d.correlation != correlation || client.id() != d.client || id != d.id) return;
          if (!sized) {
            total = d.total;
            sized = true;
            out.bytes.assign(static_cast<std::size_t>(total), 0);
          }
          if (d.total != total || d.offset + d.data._length > total) return;
          // A piece that comes twice (a resend) counts once.
          if (!offsets.insert(d.offset).second) return;
          std::memcpy(out.bytes.data() + d.offset, d.data._buffer, d.data._length);
          covered += d.data._length;
          ++out.pieces;
        },
        256);
  };
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
  const CommandOutcome sent = client.send(spec, left, correlation);
  if (sent.exit != kOk) {
    out.exit = sent.exit;
    out.message = sent.message;
    return out;
  }
  // COMPLETED comes after the last piece was written; the pieces travel on a topic of their
  // own, so the last ones may still be on their way.
  while (!(sized && covered >= total) && Clock::now() < deadline + std::chrono::seconds(2)) {
    take();
    if (!(sized && covered >= total)) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  out.elapsed = Clock::now() - t0;
  if (!sized || covered < total) {
    out.exit = kTimeout;
    out.message = fmt::format("the daemon said it sent {} ({}), but {} of {} bytes arrived", id,
                              sent.final ? sent.final->reason : "", covered, total);
    out.bytes.clear();
  }
  return out;
}

}  // namespace gl::client
