#include "daemon/dds_bridge.hpp"
#include "config/version.hpp"
#include "daemon/snapshots.hpp"
#include "idl/wire.hpp"
#include "params/suggest.hpp"

#include <unistd.h>

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <random>
#include <thread>

namespace gl::daemon {
namespace {

using Clock = std::chrono::steady_clock;

std::string_view strip_prefix(std::string_view name, std::string_view prefix) {
  if (name.substr(0, prefix.size()) == prefix) name.remove_prefix(prefix.size());
  return name;
}

// What an unknown key is told: the nearest names (a third of the key's length in edits at
// most), and where the whole list is. All names would not fit an acknowledgement's reason.
std::string unknown_parameter(std::string_view key) {
  std::vector<std::string_view> names;
  for (const auto& p : lock::controller_params()) names.push_back(p.key);
  for (const auto& p : lock::servo_params()) names.push_back(p.key);
  return fmt::format("unknown parameter{} (guidelockctl params lists all {} names)",
                     params::did_you_mean(key, names), names.size());
}

// Whether setup::derive_from_backend() fitted `key` (not given in [lock]) on the simulated cavity
// at start: the estimator's gamma and scale (neither given), its crossing lag (neither of those
// given either), a velocity curve (none of its keys given), and velocity_error with them.
bool calibrated_key(std::string_view key, const setup::Config& c) {
  if (key == "gamma" || key == "velocity_scale") return c.velocity_calibrated;
  if (key == "crossing_lag" || key == "crossing_lag_slope") {
    return c.velocity_calibrated && !c.lock_key_given("crossing_lag") &&
           !c.lock_key_given("crossing_lag_slope");
  }
  for (const std::string_view prefix : {"curve1_", "curve2_"}) {
    if (!key.starts_with(prefix)) continue;
    for (const auto& p : lock::controller_params()) {
      if (p.key.starts_with(prefix) && c.lock_key_given(p.key)) return false;
    }
    return true;
  }
  return key == "velocity_error";
}

// The keys setup::derive_from_backend() takes from the backend when [lock] does not give them: the
// rate and latency from any backend, the optics and mechanics from the simulated cavity.
bool derived_key(std::string_view key, bool sim) {
  if (key == "sample_rate_hz" || key == "output_latency_samples") return true;
  return sim && (key == "pdh_gain" || key == "trans_max" || key == "actuator_gain" ||
                 key == "cavity_pole" || key == "actuator_pole" || key == "pendulum" ||
                 key == "pendulum_q");
}

// Where each value of the running configuration comes from (Parameter.source).
std::map<std::string, std::string, std::less<>> parameter_sources(const setup::Config& config,
                                                                  const lock::ControllerConfig& c) {
  std::map<std::string, std::string, std::less<>> out;
  const bool sim = config.daemon.backend == "sim";
  for (const auto& p : lock::controller_params()) {
    std::string source = "default";
    if (config.lock_key_given(p.key)) {
      source = "file";
    } else if (derived_key(p.key, sim)) {
      source = "derived";
    } else if (sim && calibrated_key(p.key, config)) {
      source = "calibrated";
    }
    out.emplace(std::string(p.key), source);
  }
  // The servo's keys are never derived: a value other than the built-in one is the file's.
  static const lock::ServoOptions servo_defaults{};
  for (const auto& p : lock::servo_params()) {
    const double v = get_param(c.servo.options, p), d = get_param(servo_defaults, p);
    out.emplace(std::string(p.key), std::memcmp(&v, &d, sizeof v) != 0 ? "file" : "default");
  }
  return out;
}

// Whether two option sets agree on every row of `table` (bit for bit: a set to the value in
// force changes nothing).
template <class O, class Table>
bool same_values(const O& a, const O& b, const Table& table) {
  for (const auto& p : table) {
    const double x = get_param(a, p), y = get_param(b, p);
    if (std::memcmp(&x, &y, sizeof x) != 0) return false;
  }
  return true;
}

const char* kind_name(gl_msg_CommandKind k) {
  switch (k) {
    case gl_msg_ARM:
      return "arm";
    case gl_msg_DISARM:
      return "disarm";
    case gl_msg_ABORT:
      return "abort";
    case gl_msg_SET_PARAMETERS:
      return "set";
    case gl_msg_RESET_FAULT:
      return "reset";
    case gl_msg_RELEASE:
      return "release";
    case gl_msg_SNAPSHOT:
      return "snapshot";
    case gl_msg_FETCH_SNAPSHOT:
      return "fetch_snapshot";
  }
  return "unknown";
}

// Why the RT loop refused a command, in words for the operator.
std::string refusal(gl_msg_CommandKind kind, const rt::CommandResult& r, lock::FaultCode fault) {
  const std::string state(lock::to_string(r.state));
  switch (r.status) {
    case lock::CommandStatus::kOk:
      return "";
    case lock::CommandStatus::kRejectedInFault:
      return fmt::format("{}: the daemon is in fault ({}); send reset first", kind_name(kind),
                         lock::to_string(fault));
    case lock::CommandStatus::kInvalidArgument:
      return fmt::format("{}: refused by the control loop as invalid", kind_name(kind));
    case lock::CommandStatus::kNotApplicable:
      switch (kind) {
        case gl_msg_ARM:
          return fmt::format(
              "arm: not applicable in state {} (valid when idle, armed, lost or "
              "resting; disarm or release first)",
              state);
        case gl_msg_ABORT:
          return fmt::format("abort: no attempt in progress (state {})", state);
        case gl_msg_RELEASE:
          return fmt::format("release: not locked (state {}); valid only when locked", state);
        case gl_msg_RESET_FAULT:
          return fmt::format("reset: not in fault (state {})", state);
        case gl_msg_SET_PARAMETERS:
          return fmt::format(
              "set: nothing was changed: these values change the servo, which would restart "
              "from zero and drop the lock (state {}); release first, or change only "
              "parameters the servo does not use",
              state);
        default:
          return fmt::format("{}: not applicable in state {}", kind_name(kind), state);
      }
  }
  return "refused";
}

// The acks' QoS: the profile's, with the daemon's bounds (one instance per cavity, see the IDL).
// history keeps the ack_history most recent for reliable readers that lag; durability_service
// replays the ack_replay most recent to a reader that joins (every guidelockctl call is one).
void ack_qos(dds::Qos& q, const DdsBridgeOptions& o) {
  dds::apply_profile(q.get(), dds::Profile::kCommandAck, true);
  dds_qset_history(q.get(), DDS_HISTORY_KEEP_LAST, o.ack_history);
  dds_qset_durability_service(q.get(), 0, DDS_HISTORY_KEEP_LAST, o.ack_replay, DDS_LENGTH_UNLIMITED,
                              DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED);
}

// The commands' reader: keep-all up to command_queue samples; beyond, reliable writers wait
// (their max_blocking_time, then TIMEOUT) instead of the daemon's memory growing.
void command_qos(dds::Qos& q, const DdsBridgeOptions& o) {
  dds::apply_profile(q.get(), dds::Profile::kCommand, false);
  dds_qset_resource_limits(q.get(), o.command_queue, DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED);
}

dds::Qos make_qos(void (*fill)(dds::Qos&, const DdsBridgeOptions&), const DdsBridgeOptions& o) {
  dds::Qos q;
  fill(q, o);
  return q;
}

}  // namespace

ConfigErrors check_dds_security(const dds::SecurityOptions& security) {
  ConfigErrors errors;
  if (!security.enabled) return errors;
  for (const auto& e : dds::security_file_problems(security.files)) {
    errors.push_back({"dds." + e.key(), e.path() + " " + e.reason()});
  }
  return errors;
}

ConfigErrors apply_settings(const std::vector<std::pair<std::string, double>>& settings,
                            lock::ControllerOptions& lock_options,
                            lock::ServoOptions& servo_options) {
  ConfigErrors errors;
  lock::ControllerOptions l = lock_options;
  lock::ServoOptions s = servo_options;
  std::vector<std::pair<const void*, std::string>> seen;  // the rows set so far, as named
  for (const auto& [name, value] : settings) {
    const std::string_view bare = strip_prefix(strip_prefix(name, "lock."), "servo.");
    const bool want_servo = name.rfind("servo.", 0) == 0;
    const bool want_lock = name.rfind("lock.", 0) == 0;
    const auto* lp = want_servo ? nullptr : find_param(lock::controller_params(), bare);
    const auto* sp = want_lock ? nullptr : find_param(lock::servo_params(), bare);
    const void* row = lp != nullptr ? static_cast<const void*>(lp) : static_cast<const void*>(sp);
    if (row != nullptr) {
      const auto twice =
          std::find_if(seen.begin(), seen.end(), [row](const auto& r) { return r.first == row; });
      if (twice != seen.end()) {
        errors.push_back({name, fmt::format("given twice in one set (also as '{}'); give each "
                                            "parameter once",
                                            twice->second)});
        continue;
      }
      seen.emplace_back(row, name);
    }
    if (lp != nullptr) {
      if (auto e = set_param(l, *lp, value)) errors.push_back(*e);
    } else if (sp != nullptr) {
      if (auto e = set_param(s, *sp, value)) errors.push_back(*e);
    } else {
      errors.push_back({name, unknown_parameter(name)});
    }
  }
  if (!errors.empty()) return errors;
  for (auto& e : validate(l)) errors.push_back(e);
  for (auto& e : validate(s)) errors.push_back(e);
  if (!errors.empty()) return errors;
  lock_options = l;
  servo_options = s;
  return errors;
}

DdsBridge::DdsBridge(rt::Loop& loop, const setup::Config& config,
                     const lock::ControllerConfig& running, DdsBridgeOptions options)
    : loop_(loop),
      options_(std::move(options)),
      loop_options_(config.loop),
      backend_name_(config.daemon.backend),
      participant_(0, options_.security),
      telemetry_(participant_, options_.cavity, dds::Profile::kTelemetry),
      events_(participant_, options_.cavity, dds::Profile::kLockEvent),
      status_(participant_, options_.cavity, dds::Profile::kStatus),
      parameters_(participant_, options_.cavity, dds::Profile::kParameters),
      acks_(participant_, options_.cavity, make_qos(ack_qos, options_)),
      snapshot_list_(participant_, options_.cavity, dds::Profile::kSnapshotList),
      snapshot_data_(participant_, options_.cavity, dds::Profile::kSnapshotData),
      commands_reader_(participant_, options_.cavity, make_qos(command_qos, options_)),
      waitset_(participant_),
      lock_options_(running.options),
      servo_options_(running.servo.options),
      revision_(running.revision),
      clients_(static_cast<std::size_t>(options_.max_clients),
               static_cast<std::size_t>(options_.duplicate_window)) {
  sources_ = parameter_sources(config, running);
  waitset_.attach_reader(commands_reader_.get());
  const auto batch = static_cast<std::size_t>(options_.telemetry_batch);
  pdh_.reserve(batch);
  trans_.reserve(batch);
  out_.reserve(batch);
  state_.reserve(batch);
  for (auto* v : {&pdh_min_, &pdh_max_, &trans_min_, &trans_max_, &out_min_, &out_max_})
    v->reserve(batch);
  const int decimation = std::max(1, config.loop.telemetry_decimation);
  frame_dt_s_ = decimation / running.options.sample_rate_hz;
  started_ = Clock::now();
  try {
    peers_.emplace(participant_, options_.cavity, dds::Profile::kStatus);
  } catch (const dds::Error& e) {
    if (e.code() != DDS_RETCODE_NOT_ALLOWED_BY_SECURITY) throw;
    spdlog::warn(
        "[{}] the daemon's DDS permissions do not grant subscribing to guidelock_v3_Status: a "
        "second "
        "daemon on this cavity will not be reported (re-sign them with guidelock-pki)",
        options_.cavity);
  }
  char host[256] = {};
  if (::gethostname(host, sizeof host - 1) == 0) host_ = host;
  {
    std::random_device rd;
    boot_ = fmt::format("{:08x}{:08x}", rd(), rd());
  }
  spdlog::info("dds: cavity {} on domain 0, partition {}, {}{}", options_.cavity, options_.cavity,
               dds::effective_config_source(),
               options_.security.enabled
                   ? ", DDS Security on (identity " + options_.security.files.certificate + ")"
                   : ", DDS Security off");
}

DdsBridge::~DdsBridge() { stop(); }

void DdsBridge::start() {
  publish_parameters();
  publish_status(loop_.status());
  publish_snapshot_list();
  thread_ = std::thread([this] { command_thread(); });
  fetch_thread_ = std::thread([this] { fetch_thread(); });
}

void DdsBridge::stop() {
  stop_.store(true);
  waitset_.wake();
  fetch_wake_.notify_all();
  if (thread_.joinable()) thread_.join();
  if (fetch_thread_.joinable()) fetch_thread_.join();
}

void DdsBridge::count(dds_return_t rc) {
  if (rc < 0) {
    if (write_errors_.fetch_add(1) == 0) {
      spdlog::warn("dds: write failed: {} (further failures are only counted)", dds_strretcode(rc));
    }
  }
}

// --- commands (command thread) --------------------------------------------------------------

void DdsBridge::command_thread() {
  while (!stop_.load()) {
    try {
      // While a command waits for the RT loop's result, look for it every 50 us (the loop
      // applies commands between 100 us blocks); otherwise wake for new commands only.
      waitset_.wait(pending_.empty() ? std::chrono::microseconds(1000)
                                     : std::chrono::microseconds(50));
      commands_reader_.take_each_with_bytes([this](const gl_msg_Command& c,
                                                   std::span<const unsigned char> wire,
                                                   const dds_sample_info_t&) {
        // One command's failure is that command's: the rest of the batch is still handled.
        try {
          handle(c, wire);
        } catch (const std::exception& e) {
          spdlog::error("dds: command handling: {}", e.what());
        }
      });
    } catch (const std::exception& e) {
      spdlog::error("dds: command handling: {}", e.what());
    }
    rt::CommandResult r;
    while (loop_.rings().results.pop_outside_rt(r)) handle_result(r);
    answer_async();
    const auto now = Clock::now();
    log_rejected_.flush(now);
    log_done_.flush(now);
    log_noop_.flush(now);
    log_refused_.flush(now);
    log_unanswerable_.flush(now);
  }
  for (LogLimiter* l :
       {&log_rejected_, &log_done_, &log_noop_, &log_refused_, &log_unanswerable_}) {
    l->flush(Clock::now(), true);
  }
}

bool DdsBridge::duplicate(const std::string& client, std::uint64_t correlation) {
  const auto* a = clients_.find(client, correlation);
  if (a == nullptr) return false;
  const rt::LoopStatus s = loop_.status();
  // ack() records the answer again: copy it out of the table first.
  const gl_msg_AckStatus status = a->status;
  const std::string reason = a->reason;
  ack(client, correlation, status, reason, s.state, s.config_revision);
  return true;
}

void DdsBridge::ack(const std::string& client, std::uint64_t correlation, gl_msg_AckStatus status,
                    const std::string& reason, lock::State state, std::uint32_t revision) {
  gl_msg_CommandAck a{};
  dds::set_string(a.cavity, options_.cavity);
  dds::set_string(a.client, client);
  a.correlation = correlation;
  a.result = status;
  // The reason is string<256>: a longer one (many errors in one set) is cut with a pointer to
  // the daemon's log, which has it whole.
  constexpr std::size_t kReason = sizeof(a.reason) - 1;
  if (reason.size() > kReason) {
    static constexpr std::string_view kCut = " ... (the rest in guidelockd's log)";
    dds::set_string(a.reason, reason.substr(0, kReason - kCut.size()) + std::string(kCut));
  } else {
    dds::set_string(a.reason, reason);
  }
  dds::set_string(a.state, lock::to_string(state));
  a.param_revision = revision;
  count(acks_.write(a));
  // Remember the final answer (or ACCEPTED until the final one replaces it), as sent: at most
  // 255 characters, so that what a client can make the daemon remember stays small. The table
  // forgets the least recently heard from client to make room for a new one.
  clients_.record(client, correlation, status, a.reason);
}

void DdsBridge::handle(const gl_msg_Command& c, std::span<const unsigned char> wire) {
  ++commands_;
  const std::string_view cavity = c.cavity != nullptr ? c.cavity : "";
  const std::string_view client_id = c.client != nullptr ? c.client : "";
  // What cannot be answered is logged: an ack is keyed by (cavity, client), and one that does
  // not name the command's sender exactly would be an answer to someone else.
  const dds::WireFinding wire_check = dds::check_command_strings(wire);
  const auto unanswerable = [&](const std::string& why) {
    ++unanswerable_;
    log_unanswerable_.log(
        spdlog::level::warn,
        fmt::format("dds: command {} (client {}, cavity {}) was not executed "
                    "and cannot be answered: {}",
                    kind_name(c.kind), printable(client_id, 64), printable(cavity, 32), why));
  };
  if (wire_check.check == dds::WireCheck::kNul &&
      (wire_check.member == "cavity" || wire_check.member == "client")) {
    return unanswerable(wire_check.member + " has a NUL byte inside it");
  }
  // Not expected once Cyclone has read the sample; if it happens (a change of the type that
  // idl/wire.cpp does not follow), strings cannot be checked, so nothing is executed.
  if (wire_check.check == dds::WireCheck::kMalformed) {
    return unanswerable("its serialized form does not walk as a Command (idl/wire.cpp)");
  }
  if (cavity != options_.cavity) {
    // Not this daemon's: the partition keeps other cavities' commands away, so this one was
    // misaddressed (or forged). Said in the log, at most once a second.
    return unanswerable(
        fmt::format("it names another cavity than {} (sent in its partition)", options_.cavity));
  }
  if (client_id.empty() || client_id.size() > dds::kMaxClientId) {
    return unanswerable(fmt::format("a client id is 1 to {} characters (it has {})",
                                    dds::kMaxClientId, client_id.size()));
  }
  const std::string client(client_id);
  if (duplicate(client, c.correlation)) return;

  const rt::LoopStatus status = loop_.status();
  const auto reject = [&](const std::string& why) {
    log_rejected_.log(spdlog::level::warn,
                      fmt::format("dds: {} from {} rejected: {}", kind_name(c.kind),
                                  printable(client), printable_line(why)));
    ack(client, c.correlation, gl_msg_REJECTED, why, status.state, status.config_revision);
  };
  if (wire_check.check == dds::WireCheck::kNul) {
    return reject(wire_check.member + " has a NUL byte inside it; nothing was done");
  }

  // The client's deadline (see the IDL): past it, the client has given up and reported a
  // timeout; executing the command now would act behind its back.
  const auto expired = [&]() -> std::optional<std::string> {
    if (c.valid_until_ns == 0) return std::nullopt;
    const auto now = std::chrono::duration_cast<std::chrono::nanoseconds>(
                         std::chrono::system_clock::now().time_since_epoch())
                         .count();
    const auto late = static_cast<double>(now) - static_cast<double>(c.valid_until_ns);
    if (!(late > 0.0)) return std::nullopt;
    return fmt::format(
        "expired: taken {:.3f} s after the deadline the client set; nothing was done (the client "
        "stopped waiting at its deadline; across hosts the deadline assumes clocks that agree)",
        late * 1e-9);
  };
  if (const auto why = expired()) return reject(*why);

  rt::Command cmd;
  cmd.id = next_id_++;
  Pending p;
  p.client = client;
  p.correlation = c.correlation;
  p.kind = c.kind;

  switch (c.kind) {
    case gl_msg_ARM: {
      cmd.kind = rt::CommandKind::kArm;
      const std::string_view strategy = c.strategy != nullptr && *c.strategy ? c.strategy : "model";
      const std::string_view mode = c.mode != nullptr && *c.mode ? c.mode : "lock";
      const auto s = lock::parse_strategy(strategy);
      const auto m = lock::parse_mode(mode);
      if (!s) {
        return reject("strategy " + printable(strategy, 40) +
                      " is not valid; valid: none, guided1, guided2, model");
      }
      if (!m) return reject("mode " + printable(mode, 40) + " is not valid; valid: lock, decel");
      std::lock_guard<std::mutex> g(mutex_);
      const double ratio = std::isnan(c.ratio) ? lock_options_.ratio : c.ratio;
      if (!(ratio >= 0.0 && ratio <= 1.0)) {
        return reject(fmt::format("ratio: {:g} is out of range; valid range [0, 1]", ratio));
      }
      if (*s == lock::Strategy::kNone && *m == lock::Mode::kDecel) {
        return reject("mode decel needs a guided strategy (guided1, guided2 or model), not none");
      }
      cmd.strategy = *s;
      cmd.mode = *m;
      cmd.ratio = ratio;
      break;
    }
    case gl_msg_DISARM:
      cmd.kind = rt::CommandKind::kDisarm;
      break;
    case gl_msg_ABORT:
      cmd.kind = rt::CommandKind::kAbort;
      break;
    case gl_msg_RESET_FAULT:
      cmd.kind = rt::CommandKind::kResetFault;
      break;
    case gl_msg_RELEASE:
      cmd.kind = rt::CommandKind::kRelease;
      break;
    case gl_msg_SET_PARAMETERS: {
      if (c.settings._length > gl_msg_MAX_SETTINGS) {
        return reject(
            fmt::format("set: {} settings in one command; at most {}; nothing was changed",
                        c.settings._length, gl_msg_MAX_SETTINGS));
      }
      std::vector<std::pair<std::string, double>> settings;
      for (std::uint32_t i = 0; i < c.settings._length; ++i) {
        const std::string_view name =
            c.settings._buffer[i].name != nullptr ? c.settings._buffer[i].name : "";
        if (name.size() > dds::kMaxSettingName) {
          return reject(fmt::format(
              "set: {} is not a parameter: names are at most {} characters; nothing was changed",
              printable(name, 48), dds::kMaxSettingName));
        }
        settings.emplace_back(name, c.settings._buffer[i].value);
      }
      if (settings.empty()) return reject("set: no parameters given");
      // A set is built on the parameters in force: an earlier set still on its way to the loop
      // (applied between two blocks) is waited for, so that two sets in flight cannot build on
      // the same revision and the second silently undo the first.
      if (!settle_pending_sets(std::chrono::milliseconds(200))) {
        return reject(
            "set: the previous parameter set was not applied within 200 ms (is the real-time "
            "loop running?); nothing was changed, try again");
      }
      lock::ControllerOptions l;
      lock::ServoOptions s;
      std::uint32_t revision;
      {
        std::lock_guard<std::mutex> g(mutex_);
        l = lock_options_;
        s = servo_options_;
        revision = revision_;
      }
      const lock::ControllerOptions l_in_force = l;
      const lock::ServoOptions s_in_force = s;
      ConfigErrors errors = apply_settings(settings, l, s);
      // Every value given is the one in force: nothing to apply, so nothing is disturbed (an
      // applied set aborts an attempt in progress, whose plan was made with the old values).
      if (errors.empty() && same_values(l, l_in_force, lock::controller_params()) &&
          same_values(s, s_in_force, lock::servo_params())) {
        log_noop_.log(spdlog::level::info,
                      fmt::format("dds: set from {} changed nothing (revision {})",
                                  printable(client), revision));
        return ack(client, c.correlation, gl_msg_COMPLETED,
                   "nothing to change: every value given is the one in force", status.state,
                   revision);
      }
      if (errors.empty()) {
        for (auto& e : rt::check_consistency(loop_options_, loop_.backend_info(), l)) {
          errors.push_back(e);
        }
      }
      if (errors.empty()) {
        try {
          cmd.config = lock::prepare(l, s, revision + 1);
        } catch (const std::exception& e) {
          errors.push_back({"servo", e.what()});
        }
      }
      if (!errors.empty()) return reject("nothing was changed: " + join_errors(errors));
      if (const auto why = expired()) return reject(*why);  // settling can take 200 ms
      cmd.kind = rt::CommandKind::kApplyConfig;
      p.has_config = true;
      p.lock_options = l;
      p.servo_options = s;
      break;
    }
    case gl_msg_SNAPSHOT:
    case gl_msg_FETCH_SNAPSHOT:
      // Not for the RT loop: the snapshot and fetch threads answer these.
      return handle_snapshot(c, client, status);
    default:
      return reject(
          fmt::format("unknown command kind {}; valid: ARM, DISARM, ABORT, "
                      "SET_PARAMETERS, RESET_FAULT, RELEASE, SNAPSHOT, FETCH_SNAPSHOT",
                      static_cast<int>(c.kind)));
  }

  if (!loop_.rings().commands.push_to_rt(cmd)) {
    return reject("the control loop's command queue is full; try again");
  }
  pending_[cmd.id] = std::move(p);
  ack(client, c.correlation, gl_msg_ACCEPTED, "", status.state, status.config_revision);
}

bool DdsBridge::settle_pending_sets(std::chrono::microseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    rt::CommandResult r;
    while (loop_.rings().results.pop_outside_rt(r)) handle_result(r);
    const bool pending_set = std::any_of(pending_.begin(), pending_.end(),
                                         [](const auto& kv) { return kv.second.has_config; });
    if (!pending_set) return true;
    if (Clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::microseconds(50));
  }
}

void DdsBridge::handle_result(const rt::CommandResult& r) {
  const auto it = pending_.find(r.id);
  if (it == pending_.end()) {  // not from DDS (e.g. --arm at start): log it as the supervisor would
    spdlog::log(r.status == lock::CommandStatus::kOk ? spdlog::level::info : spdlog::level::warn,
                "[{}] command {} (id {}): {}, state {}", options_.cavity, rt::to_string(r.kind),
                r.id, lock::to_string(r.status), lock::to_string(r.state));
    return;
  }
  const Pending p = std::move(it->second);
  pending_.erase(it);
  if (r.status == lock::CommandStatus::kOk) {
    if (p.has_config) {
      std::lock_guard<std::mutex> g(mutex_);
      // The values this set changed are the set's from now on.
      for (const auto& row : lock::controller_params()) {
        const double a = get_param(lock_options_, row), b = get_param(p.lock_options, row);
        if (std::memcmp(&a, &b, sizeof a) != 0) sources_[std::string(row.key)] = "set";
      }
      for (const auto& row : lock::servo_params()) {
        const double a = get_param(servo_options_, row), b = get_param(p.servo_options, row);
        if (std::memcmp(&a, &b, sizeof a) != 0) sources_[std::string(row.key)] = "set";
      }
      lock_options_ = p.lock_options;
      servo_options_ = p.servo_options;
      revision_ = r.config_revision;
      parameters_dirty_ = true;
    }
    log_done_.log(spdlog::level::info,
                  fmt::format("dds: {} from {} completed (state {})", kind_name(p.kind),
                              printable(p.client), lock::to_string(r.state)));
    ack(p.client, p.correlation, gl_msg_COMPLETED, "", r.state, r.config_revision);
  } else {
    const std::string why = refusal(p.kind, r, loop_.status().fault);
    log_refused_.log(spdlog::level::warn, fmt::format("dds: {} from {} refused: {}",
                                                      kind_name(p.kind), printable(p.client), why));
    ack(p.client, p.correlation, gl_msg_REJECTED, why, r.state, r.config_revision);
  }
}

// --- publishing (supervisor thread) ---------------------------------------------------------

void DdsBridge::on_record(const lock::AttemptRecord& r) {
  gl_msg_LockEvent e{};
  dds::set_string(e.cavity, options_.cavity);
  e.attempt = r.attempt;
  dds::set_string(e.strategy, lock::to_string(r.strategy));
  dds::set_string(e.mode, lock::to_string(r.mode));
  dds::set_string(e.outcome, lock::to_string(r.outcome));
  dds::set_string(e.reason, lock::to_string(r.reason));
  e.ratio = r.ratio;
  e.v1_m_s = r.v1_m_s;
  e.v2_m_s = r.v2_m_s;
  e.t_peak_ratio1 = r.t_peak_ratio1;
  e.t_peak_ratio2 = r.t_peak_ratio2;
  e.a0_m_s2 = r.a0_m_s2;
  e.tau1_s = r.tau1_s;
  e.tau2_s = r.tau2_s;
  e.tau3_s = r.tau3_s;
  e.vd_m_s = r.vd_m_s;
  e.t_start_s = r.t_start_s;
  e.t_second_s = r.t_second_s;
  e.t_engage_s = r.t_engage_s;
  e.t_end_s = r.t_end_s;
  e.gain_ratio = r.gain_ratio;
  dds::set_string(e.boot, boot_);
  count(events_.write(e));
}

void DdsBridge::on_telemetry(const rt::TelemetryFrame& f) {
  // A gap in the frames (ring overflow) ends the batch: batches hold consecutive frames only.
  const bool contiguous =
      pdh_.empty() ||
      f.sample == last_frame_sample_ + static_cast<std::int64_t>(std::lround(
                                           frame_dt_s_ * loop_.backend_info().sample_rate_hz));
  if (!contiguous || static_cast<int>(pdh_.size()) >= options_.telemetry_batch) {
    gl_msg_Telemetry t{};
    dds::set_string(t.cavity, options_.cavity);
    t.seq = telemetry_seq_++;
    t.first_sample = batch_first_;
    t.t0_s = static_cast<double>(batch_first_) / loop_.backend_info().sample_rate_hz;
    t.dt_s = frame_dt_s_;
    const auto n = static_cast<std::uint32_t>(pdh_.size());
    t.pdh_V = {n, n, pdh_.data(), false};
    t.trans_V = {n, n, trans_.data(), false};
    t.out_V = {n, n, out_.data(), false};
    t.state = {n, n, state_.data(), false};
    t.pdh_min_V = {n, n, pdh_min_.data(), false};
    t.pdh_max_V = {n, n, pdh_max_.data(), false};
    t.trans_min_V = {n, n, trans_min_.data(), false};
    t.trans_max_V = {n, n, trans_max_.data(), false};
    t.out_min_V = {n, n, out_min_.data(), false};
    t.out_max_V = {n, n, out_max_.data(), false};
    if (n > 0) count(telemetry_.write(t));
    for (auto* v : {&pdh_, &trans_, &out_, &pdh_min_, &pdh_max_, &trans_min_, &trans_max_,
                    &out_min_, &out_max_})
      v->clear();
    state_.clear();
  }
  if (pdh_.empty()) batch_first_ = f.sample;
  pdh_.push_back(static_cast<float>(f.pdh_V));
  trans_.push_back(static_cast<float>(f.trans_V));
  out_.push_back(static_cast<float>(f.out_V));
  state_.push_back(static_cast<std::uint8_t>(f.state));
  pdh_min_.push_back(static_cast<float>(f.pdh_min_V));
  pdh_max_.push_back(static_cast<float>(f.pdh_max_V));
  trans_min_.push_back(static_cast<float>(f.trans_min_V));
  trans_max_.push_back(static_cast<float>(f.trans_max_V));
  out_min_.push_back(static_cast<float>(f.out_min_V));
  out_max_.push_back(static_cast<float>(f.out_max_V));
  last_frame_sample_ = f.sample;
}

void DdsBridge::set_ready() noexcept { ready_ = true; }

void DdsBridge::poll(Clock::time_point now) {
  const rt::LoopStatus s = loop_.status();
  if (s.cycles != last_cycles_ || cycles_advanced_ == Clock::time_point{}) {
    last_cycles_ = s.cycles;
    cycles_advanced_ = now;
  }
  const bool alive =
      now - cycles_advanced_ < std::chrono::duration<double>(options_.heartbeat_timeout_s);
  const bool liveness_changed = alive != rt_alive_;
  rt_alive_ = alive;
  const bool changed = !status_sent_ || liveness_changed || s.state != last_status_.state ||
                       s.armed != last_status_.armed || s.safe_state != last_status_.safe_state ||
                       s.config_revision != last_status_.config_revision ||
                       s.backend_status != last_status_.backend_status ||
                       s.counters.attempts != last_status_.counters.attempts;
  if (changed || now >= next_status_) {
    publish_status(s);
    next_status_ =
        now + std::chrono::microseconds(static_cast<std::int64_t>(1e6 / options_.status_rate_hz));
  }
  check_peers(now);
  bool dirty;
  {
    std::lock_guard<std::mutex> g(mutex_);
    dirty = parameters_dirty_;
  }
  if (dirty) publish_parameters();
  // The list on every change, and every 10 s besides (files removed by hand show then).
  if (snapshots_ != nullptr &&
      (snapshot_list_dirty_.exchange(false) || now >= next_snapshot_list_)) {
    publish_snapshot_list();
    next_snapshot_list_ = now + std::chrono::seconds(10);
  }
}

// Another daemon publishing this cavity's Status: logged as an error, at most every 10 s, for
// as long as it lasts (the operator must stop one; clients would see two daemons).
void DdsBridge::check_peers(Clock::time_point now) {
  if (!peers_) return;
  const auto pid = static_cast<std::uint32_t>(::getpid());
  std::string other;
  peers_->take_each([&](const gl_msg_Status& s, const dds_sample_info_t&) {
    if (s.pid != pid || host_ != s.host)
      other = fmt::format("pid {} on host {}", s.pid, printable(s.host));
  });
  if (other.empty() || now < next_peer_report_) return;
  spdlog::error(
      "[{}] another guidelockd ({}) also serves cavity {}: both answer its commands; stop one",
      options_.cavity, other, options_.cavity);
  next_peer_report_ = now + std::chrono::seconds(10);
}

void DdsBridge::publish_status(const rt::LoopStatus& s) {
  gl_msg_Status st{};
  dds::set_string(st.cavity, options_.cavity);
  dds::set_string(st.host, host_);
  st.pid = static_cast<std::uint32_t>(::getpid());
  dds::set_string(st.version, fmt::format("{} (git {})", version(), git_revision()));
  dds::set_string(st.boot, boot_);
  dds::set_string(st.state, lock::to_string(s.state));
  dds::set_string(st.strategy, lock::to_string(s.strategy));
  dds::set_string(st.mode, lock::to_string(s.mode));
  st.armed = s.armed;
  st.locked = s.state == lock::State::kLocked;
  st.safe_state = s.safe_state;
  dds::set_string(st.fault, lock::to_string(s.fault));
  st.ratio = s.ratio;
  st.param_revision = s.config_revision;
  st.attempts = s.counters.attempts;
  st.locks = s.counters.locks;
  st.decel_trials = s.counters.decel_trials;
  st.lock_losses = s.counters.lock_losses;
  st.faults = s.counters.faults;
  // Every abort reason but kNone, so the IDL bound must hold them all.
  static_assert(lock::kAbortReasonCount - 1 <= gl_msg_MAX_REASONS);
  gl_msg_ReasonCount reasons[gl_msg_MAX_REASONS]{};
  std::uint32_t n = 0;
  for (std::size_t i = 1; i < lock::kAbortReasonCount; ++i) {
    dds::set_string(reasons[n].reason, lock::to_string(static_cast<lock::AbortReason>(i)));
    reasons[n].count = s.counters.aborts[i];
    ++n;
  }
  st.aborts = {n, n, reasons, false};
  const auto wake = loop_.wake_latency().percentiles();
  const auto exec = loop_.exec_time().percentiles();
  st.loop.wake_latency_p50_us = wake.p50_us;
  st.loop.wake_latency_p99_us = wake.p99_us;
  st.loop.wake_latency_p999_us = wake.p999_us;
  st.loop.wake_latency_max_us = wake.max_us;
  st.loop.exec_time_p99_us = exec.p99_us;
  st.loop.exec_time_p50_us = exec.p50_us;
  st.loop.exec_time_max_us = exec.max_us;
  st.loop.cycles = s.cycles;
  st.loop.overruns = s.overruns;
  st.loop.missed_blocks = s.missed_blocks;
  // Page faults of the RT thread since the daemon became ready (start-up faults are expected;
  // later ones mean memory was not locked or prefaulted).
  if (options_.rt_tid > 0) {
    const rt::ThreadCounters tc = rt::read_thread_counters(options_.rt_tid);
    const std::uint64_t faults = tc.valid ? tc.minor_faults + tc.major_faults : 0;
    if (!ready_seen_ && ready_) {
      faults_at_ready_ = faults;
      ready_seen_ = true;
    }
    st.loop.rt_page_faults =
        ready_seen_ && faults >= faults_at_ready_ ? faults - faults_at_ready_ : 0;
  }
  st.loop.telemetry_dropped = s.telemetry_dropped;
  st.loop.records_dropped = s.records_dropped + s.counters.records_dropped;
  st.loop.log_dropped = s.log_dropped;
  st.loop.results_dropped = s.results_dropped;
  dds::set_string(st.backend, backend_name_);
  const rt::BackendHealth h = loop_.backend().health();
  // The latest block's, not a history: one transient error (a CRC gap the bridge recovered
  // from) must not leave the backend reported bad after it works again.
  st.backend_ok = s.backend_status == rt::BackendStatus::kOk;
  dds::set_string(st.backend_health,
                  fmt::format("{} blocks read, {} errors", h.blocks_read, h.errors));
  st.backend_link_up = h.link_up;
  static_assert(rt::BackendHealth::kMaxCounters <= gl_msg_MAX_REASONS);
  gl_msg_ReasonCount backend_counters[rt::BackendHealth::kMaxCounters]{};
  const auto nb = static_cast<std::uint32_t>(h.counter_count);
  for (std::uint32_t i = 0; i < nb; ++i) {
    dds::set_string(backend_counters[i].reason, h.counters[i].name);
    backend_counters[i].count = h.counters[i].value;
  }
  st.backend_counters = {nb, nb, backend_counters, false};
  st.controller_time_s = s.time_s;
  const auto now = Clock::now();
  st.uptime_s = std::chrono::duration<double>(now - started_).count();
  st.rt_alive = rt_alive_;
  st.rt_stalled_s = rt_alive_ ? 0.0 : std::chrono::duration<double>(now - cycles_advanced_).count();
  count(status_.write(st));
  last_status_ = s;
  status_sent_ = true;
}

void DdsBridge::publish_parameters() {
  std::vector<gl_msg_Parameter> items;
  std::uint32_t revision;
  {
    std::lock_guard<std::mutex> g(mutex_);
    // One item per row of each table: the same rows that validate and apply `set`.
    const auto add = [&](const auto& options, const auto& table) {
      for (const auto& p : table) {
        gl_msg_Parameter it{};
        dds::set_string(it.name, p.key);
        it.value = get_param(options, p);
        dds::set_string(it.unit, p.unit);
        it.min = p.min;
        it.max = p.max;
        const auto src = sources_.find(p.key);
        dds::set_string(it.source, src != sources_.end() ? src->second : "default");
        dds::set_string(it.description, p.doc);
        items.push_back(it);
      }
    };
    add(lock_options_, lock::controller_params());
    add(servo_options_, lock::servo_params());
    revision = revision_;
    parameters_dirty_ = false;
  }
  gl_msg_Parameters msg{};
  dds::set_string(msg.cavity, options_.cavity);
  msg.revision = revision;
  const auto n = static_cast<std::uint32_t>(items.size());
  msg.items = {n, n, items.data(), false};
  count(parameters_.write(msg));
}

// --- snapshots -----------------------------------------------------------------------------

snapshot::Context DdsBridge::snapshot_context() {
  snapshot::Context c;
  c.cavity = options_.cavity;
  c.backend = backend_name_;
  c.version = version_line("guidelockd");
  c.boot = boot_;
  c.source = "guidelockd";
  std::lock_guard<std::mutex> g(mutex_);
  c.param_revision = revision_;
  const auto add = [&](const char* prefix, const auto& options, const auto& table) {
    for (const auto& p : table) {
      const auto src = sources_.find(p.key);
      c.parameters.push_back({fmt::format("{}.{}", prefix, p.key), get_param(options, p),
                              std::string(p.unit),
                              src != sources_.end() ? src->second : std::string("default")});
    }
  };
  add("lock", lock_options_, lock::controller_params());
  add("servo", servo_options_, lock::servo_params());
  return c;
}

void DdsBridge::handle_snapshot(const gl_msg_Command& c, const std::string& client,
                                const rt::LoopStatus& status) {
  const auto reject = [&](const std::string& why) {
    log_rejected_.log(spdlog::level::warn,
                      fmt::format("dds: {} from {} rejected: {}", kind_name(c.kind),
                                  printable(client), printable_line(why)));
    ack(client, c.correlation, gl_msg_REJECTED, why, status.state, status.config_revision);
  };
  if (snapshots_ == nullptr) {
    return reject(fmt::format("{}: snapshots are off on this daemon ([daemon] snapshots = false)",
                              kind_name(c.kind)));
  }
  Pending who;
  who.client = client;
  who.correlation = c.correlation;
  who.kind = c.kind;
  if (c.kind == gl_msg_SNAPSHOT) {
    const std::uint64_t tag = next_id_++;
    if (auto why = snapshots_->request(tag)) return reject("snapshot: " + *why);
    snapshot_requests_[tag] = std::move(who);
    return ack(client, c.correlation, gl_msg_ACCEPTED, "", status.state, status.config_revision);
  }
  const std::string_view id = c.snapshot != nullptr ? c.snapshot : "";
  if (!snapshot::Store::valid_id(id)) {
    return reject(
        fmt::format("fetch_snapshot: {} is not a snapshot id (1 to 96 characters of "
                    "A-Z a-z 0-9 . _ -; guidelockctl snapshots lists them)",
                    printable(id, 100)));
  }
  const std::string path = snapshots_->find(std::string(id));
  if (path.empty()) {
    return reject(
        fmt::format("fetch_snapshot: no snapshot {} (removed, or never taken; "
                    "guidelockctl snapshots lists them)",
                    id));
  }
  {
    std::lock_guard<std::mutex> g(async_mutex_);
    if (static_cast<int>(fetches_.size()) >= options_.snapshot_fetches) {
      return reject(
          fmt::format("fetch_snapshot: {} fetches are in progress already ([daemon] "
                      "snapshot_fetches); try again",
                      fetches_.size()));
    }
    fetches_.push_back({who, std::string(id), path});
  }
  fetch_wake_.notify_all();
  ack(client, c.correlation, gl_msg_ACCEPTED, "", status.state, status.config_revision);
}

void DdsBridge::on_snapshot_done(const snapshot::Done& d) {
  snapshot_list_dirty_.store(true);
  if (d.trigger != snapshot::Trigger::kRequest || d.tag == 0) return;
  AsyncAnswer a;
  a.tag = d.tag;
  a.ok = d.ok;
  a.reason = d.ok ? fmt::format("{} ({} bytes, {} samples, on disk {:.3f} s after the event)", d.id,
                                d.bytes, d.samples, d.delay_s)
                  : "snapshot: " + d.error;
  std::lock_guard<std::mutex> g(async_mutex_);
  answers_.push_back(std::move(a));
}

void DdsBridge::answer_async() {
  std::vector<AsyncAnswer> answers;
  {
    std::lock_guard<std::mutex> g(async_mutex_);
    if (answers_.empty()) return;
    answers.swap(answers_);
  }
  const rt::LoopStatus s = loop_.status();
  for (auto& a : answers) {
    Pending who = std::move(a.who);
    if (a.tag != 0) {
      const auto it = snapshot_requests_.find(a.tag);
      if (it == snapshot_requests_.end()) continue;
      who = std::move(it->second);
      snapshot_requests_.erase(it);
    }
    log_done_.log(a.ok ? spdlog::level::info : spdlog::level::warn,
                  fmt::format("dds: {} from {} {}: {}", kind_name(who.kind), printable(who.client),
                              a.ok ? "completed" : "failed", printable_line(a.reason)));
    ack(who.client, who.correlation, a.ok ? gl_msg_COMPLETED : gl_msg_REJECTED, a.reason, s.state,
        s.config_revision);
  }
}

// The fetch thread: one fetch at a time, the file in pieces of MAX_SNAPSHOT_CHUNK bytes. A
// reader that stops taking them makes write() wait (kSnapshotDataBlockS at most): the fetch
// fails then, and nothing else waits for it.
void DdsBridge::fetch_thread() {
  std::vector<unsigned char> bytes;
  for (;;) {
    Fetch f;
    {
      std::unique_lock<std::mutex> g(async_mutex_);
      fetch_wake_.wait(g, [&] { return stop_.load() || !fetches_.empty(); });
      if (stop_.load()) return;
      f = fetches_.front();
    }
    AsyncAnswer a;
    a.who = f.who;
    std::FILE* file = std::fopen(f.path.c_str(), "rb");
    bytes.clear();
    if (file != nullptr) {
      unsigned char buf[1 << 16];
      std::size_t n = 0;
      while ((n = std::fread(buf, 1, sizeof buf, file)) > 0)
        bytes.insert(bytes.end(), buf, buf + n);
      const bool error = std::ferror(file) != 0;
      std::fclose(file);
      if (error) file = nullptr;
    }
    if (file == nullptr) {
      a.reason =
          fmt::format("fetch_snapshot: {} could not be read: {}", f.id, std::strerror(errno));
    } else {
      gl_msg_SnapshotData d{};
      dds::set_string(d.cavity, options_.cavity);
      dds::set_string(d.client, f.who.client);
      d.correlation = f.who.correlation;
      dds::set_string(d.id, f.id);
      d.total = bytes.size();
      std::size_t pieces = 0;
      dds_return_t rc = DDS_RETCODE_OK;
      for (std::size_t off = 0; off < bytes.size() && rc == DDS_RETCODE_OK && !stop_.load();
           off += gl_msg_MAX_SNAPSHOT_CHUNK) {
        const auto n = static_cast<std::uint32_t>(
            std::min<std::size_t>(gl_msg_MAX_SNAPSHOT_CHUNK, bytes.size() - off));
        d.offset = off;
        d.data = {n, n, bytes.data() + off, false};
        rc = snapshot_data_.write(d);
        ++pieces;
      }
      if (rc == DDS_RETCODE_OK && !stop_.load()) {
        a.ok = true;
        a.reason = fmt::format("{}: {} bytes sent in {} piece(s)", f.id, bytes.size(), pieces);
      } else {
        a.reason =
            fmt::format("fetch_snapshot: sending {} failed after {} piece(s): {}", f.id, pieces,
                        stop_.load() ? "the daemon is stopping" : dds_strretcode(rc));
      }
    }
    std::lock_guard<std::mutex> g(async_mutex_);
    fetches_.pop_front();
    answers_.push_back(std::move(a));
  }
}

void DdsBridge::publish_snapshot_list() {
  gl_msg_SnapshotList msg{};
  dds::set_string(msg.cavity, options_.cavity);
  std::vector<snapshot::Entry> entries;
  if (snapshots_ != nullptr) {
    dds::set_string(msg.directory, snapshots_->directory());
    entries = snapshots_->list();
    const snapshot::TakerCounters c = snapshots_->counters();
    msg.taken = c.taken;
    msg.lost = c.lost;
    msg.failed = c.failed;
    msg.refused = c.refused;
  }
  // The newest MAX_SNAPSHOT_LIST (the directory may hold more, put there by hand).
  if (entries.size() > gl_msg_MAX_SNAPSHOT_LIST)
    entries.erase(entries.begin(), entries.end() - gl_msg_MAX_SNAPSHOT_LIST);
  std::vector<gl_msg_SnapshotInfo> items(entries.size());
  for (std::size_t i = 0; i < entries.size(); ++i) {
    dds::set_string(items[i].id, entries[i].id);
    std::string trigger = "unknown";
    for (const auto t : {snapshot::Trigger::kAttempt, snapshot::Trigger::kLockLoss,
                         snapshot::Trigger::kFault, snapshot::Trigger::kRequest}) {
      if (entries[i].id.find(fmt::format("Z-{}", snapshot::to_string(t))) != std::string::npos)
        trigger = std::string(snapshot::to_string(t));
    }
    dds::set_string(items[i].trigger, trigger);
    items[i].bytes = static_cast<std::uint64_t>(entries[i].bytes);
  }
  const auto n = static_cast<std::uint32_t>(items.size());
  msg.items = {n, n, items.data(), false};
  count(snapshot_list_.write(msg));
}

}  // namespace gl::daemon
