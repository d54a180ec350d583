#include "daemon/command_server.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <thread>

#include <fmt/format.h>

#include "idl/commands.hpp"
#include "idl/dds.hpp"
#include "idl/wire.hpp"
#include "params/suggest.hpp"
#include "rt/loop.hpp"
#include "setup/pipeline.hpp"

namespace gl::daemon {
namespace {

using Clock = std::chrono::steady_clock;

std::string_view strip_prefix(std::string_view name, std::string_view prefix) {
  if (name.substr(0, prefix.size()) == prefix) name.remove_prefix(prefix.size());
  return name;
}

// A peer's text in a reason, quoted so that an empty or space-padded value shows as what it is:
// "guided2 ", "".
std::string quoted(std::string_view text, std::size_t max) {
  return text.empty() ? std::string("\"\"") : "\"" + printable(text, max) + "\"";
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

// The keys of `table` on which two option sets differ (same_param), passed to `f`.
template <class O, class Table, class F>
void for_each_change(const O& a, const O& b, const Table& table, F&& f) {
  for (const auto& row : table) {
    if (!same_param(a, b, row)) f(row.key);
  }
}

template <class O, class Table>
bool same_values(const O& a, const O& b, const Table& table) {
  bool same = true;
  for_each_change(a, b, table, [&](std::string_view) { same = false; });
  return same;
}

std::string_view kind_name(gl_msg_CommandKind k) { return dds::command_name(k); }

// Why the RT loop refused a command, in words for the operator.
std::string refusal(gl_msg_CommandKind kind, const rt::CommandResult& r, lock::FaultCode fault) {
  const std::string_view state = lock::to_string(r.state);
  switch (r.status) {
    case lock::CommandStatus::kOk:
      return "";
    case lock::CommandStatus::kRejectedInFault:
      return fmt::format("{}: the daemon is in fault ({}); send reset first", kind_name(kind),
                         lock::to_string(fault));
    case lock::CommandStatus::kInvalidArgument:
      return fmt::format("{}: refused by the control loop as invalid", kind_name(kind));
    case lock::CommandStatus::kNotApplicable: {
      const CommandServer::Row* row = CommandServer::row(kind);
      const std::string_view text =
          row != nullptr && !row->not_applicable.empty()
              ? row->not_applicable
              : std::string_view("{name}: not applicable in state {state}");
      return fmt::format(fmt::runtime(text), fmt::arg("name", kind_name(kind)),
                         fmt::arg("state", state));
    }
  }
  return "refused";
}

}  // namespace

// --- the command kinds ----------------------------------------------------------------------
// One row per kind of the Command topic (names and help: idl/commands.hpp): what the RT loop is
// asked to do, the handler that parses and checks the command first, and the refusal when the
// controller finds it not applicable ({name}, {state}). Adding a command: its IDL enumerator,
// its row in idl/commands.hpp, a row here with its handler, and the loop's case (rt/loop.cpp)
// if the loop executes it. tests/unit/daemon_command_server_test.cpp holds the tables equal.
const std::array<CommandServer::Row, 9>& CommandServer::rows() {
  using S = CommandServer;
  using K = rt::CommandKind;
  static const std::array<Row, 9> table = {{
      {gl_msg_ARM, K::kArm, &S::parse_arm,
       "arm: not applicable in state {state} (valid when idle, armed, lost, resting or damping, "
       "the last three arming when their hold ends; disarm or release first)"},
      {gl_msg_DISARM, K::kDisarm, &S::to_loop, ""},
      {gl_msg_ABORT, K::kAbort, &S::to_loop, "abort: no attempt in progress (state {state})"},
      {gl_msg_SET_PARAMETERS, K::kApplyConfig, &S::parse_set,
       "set: nothing was changed: these values change the servo, which would restart from zero "
       "and drop the lock (state {state}); release first, or change only parameters the servo "
       "does not use"},
      {gl_msg_RESET_FAULT, K::kResetFault, &S::to_loop, "reset: not in fault (state {state})"},
      {gl_msg_RELEASE, K::kRelease, &S::to_loop,
       "release: not locked (state {state}); valid only when locked"},
      {gl_msg_SNAPSHOT, std::nullopt, &S::snapshot_or_fetch, ""},
      {gl_msg_FETCH_SNAPSHOT, std::nullopt, &S::snapshot_or_fetch, ""},
      {gl_msg_FORGET_TRACKED, K::kForgetTracked, &S::to_loop, ""},
  }};
  return table;
}

const CommandServer::Row* CommandServer::row(gl_msg_CommandKind kind) {
  for (const Row& r : rows())
    if (r.kind == kind) return &r;
  return nullptr;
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
    const auto* lp = want_servo ? nullptr : find_row(lock::controller_params(), bare);
    const auto* sp = want_lock ? nullptr : find_row(lock::servo_params(), bare);
    const std::string_view key = lp != nullptr ? lp->key : sp != nullptr ? sp->key : bare;
    if (lp == nullptr && sp == nullptr) {
      errors.push_back({quoted(name, 64), unknown_parameter(name)});
      continue;
    }
    if (key != bare) {
      // A script from before the keys took their units: told the name to use, and nothing of
      // the set is applied (a file with the former name still loads, with a warning).
      // Named as it was given: with its section if it came with one (as `set` shows it, bare).
      const bool sectioned = want_lock || want_servo;
      errors.push_back({name, fmt::format("renamed {}{}: keys with a unit end with it now",
                                          sectioned ? (want_lock ? "lock." : "servo.") : "", key)});
      continue;
    }
    const void* row = lp != nullptr ? static_cast<const void*>(lp) : static_cast<const void*>(sp);
    const auto twice =
        std::find_if(seen.begin(), seen.end(), [row](const auto& r) { return r.first == row; });
    if (twice != seen.end()) {
      errors.push_back({name, fmt::format("given twice in one set (also as '{}'); give each "
                                          "parameter once",
                                          twice->second)});
      continue;
    }
    seen.emplace_back(row, name);
    if (auto e = lp != nullptr ? set_param(l, *lp, value) : set_param(s, *sp, value)) {
      errors.push_back(*e);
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

CommandServer::CommandServer(const setup::Config& config, const lock::ControllerConfig& running,
                             const rt::BackendInfo& backend, Io io)
    : cavity_(config.daemon.cavity),
      loop_options_(config.loop),
      backend_(backend),
      io_(std::move(io)),
      clients_(static_cast<std::size_t>(config.daemon.max_clients),
               static_cast<std::size_t>(config.daemon.duplicate_window)) {
  in_force_.lock = running.options;
  in_force_.servo = running.servo.options;
  in_force_.revision = running.revision;
  in_force_.sources = setup::parameter_sources(config);
}

ParameterSet CommandServer::parameters(bool mark_published) {
  std::lock_guard<std::mutex> g(mutex_);
  if (mark_published) parameters_changed_ = false;
  return in_force_;
}

bool CommandServer::parameters_changed() {
  std::lock_guard<std::mutex> g(mutex_);
  return parameters_changed_;
}

void CommandServer::poll(bool final) {
  rt::CommandResult r;
  while (io_.pop_result(r)) handle_result(r);
  answer_finished();
  const auto now = Clock::now();
  for (LogLimiter* l :
       {&log_rejected_, &log_done_, &log_noop_, &log_refused_, &log_unanswerable_}) {
    l->flush(now, final);
  }
}

bool CommandServer::duplicate(const std::string& client, std::uint64_t correlation) {
  const auto* a = clients_.find(client, correlation);
  if (a == nullptr) return false;
  const rt::LoopStatus s = io_.status();
  // ack() records the answer again: copy it out of the table first.
  const gl_msg_AckStatus status = a->status;
  const std::string reason = a->reason;
  ack(client, correlation, status, reason, s.state, s.config_revision);
  return true;
}

void CommandServer::ack(const std::string& client, std::uint64_t correlation,
                        gl_msg_AckStatus status, const std::string& reason, lock::State state,
                        std::uint32_t revision) {
  Ack a;
  a.client = client;
  a.correlation = correlation;
  a.status = status;
  // The reason is string<256>: a longer one (many errors in one set) is cut with a pointer to
  // the daemon's log, which has it whole.
  constexpr std::size_t kReason = sizeof(gl_msg_CommandAck{}.reason) - 1;
  if (reason.size() > kReason) {
    static constexpr std::string_view kCut = " ... (the rest in guidelockd's log)";
    a.reason = reason.substr(0, kReason - kCut.size()) + std::string(kCut);
  } else {
    a.reason = reason;
  }
  a.state = state;
  a.revision = revision;
  io_.send_ack(a);
  // Remember the final answer (or ACCEPTED until the final one replaces it), as sent: at most
  // 255 characters, so that what a client can make the daemon remember stays small. The table
  // forgets the least recently heard from client to make room for a new one.
  clients_.record(client, correlation, status, a.reason);
}

void CommandServer::handle(const gl_msg_Command& c, const dds::WireFinding& wire_check) {
  ++commands_;
  const std::string_view cavity = c.cavity != nullptr ? c.cavity : "";
  const std::string_view client_id = c.client != nullptr ? c.client : "";
  // What cannot be answered is logged: an ack is keyed by (cavity, client), and one that does
  // not name the command's sender exactly would be an answer to someone else.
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
  if (cavity != cavity_) {
    // Not this daemon's: the partition keeps other cavities' commands away, so this one was
    // misaddressed (or forged). Said in the log, at most once a second.
    return unanswerable(
        fmt::format("it names another cavity than {} (sent in its partition)", cavity_));
  }
  if (client_id.empty() || client_id.size() > dds::kMaxClientId) {
    return unanswerable(fmt::format("a client id is 1 to {} characters (it has {})",
                                    dds::kMaxClientId, client_id.size()));
  }
  const std::string client(client_id);
  if (duplicate(client, c.correlation)) return;

  const rt::LoopStatus status = io_.status();
  const auto reject = [&](const std::string& why) { this->reject(c, client, status, why); };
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

  const Row* row = CommandServer::row(c.kind);
  if (row == nullptr) {
    return reject(fmt::format("unknown command kind {}; valid: {}", static_cast<int>(c.kind),
                              dds::command_enumerators()));
  }
  Incoming in{c, client, status, {}, {}};
  in.cmd.id = next_id_++;
  if (row->rt_kind) in.cmd.kind = *row->rt_kind;
  in.pending.who = {client, c.correlation, c.kind};
  if (const auto why = (this->*row->handler)(in)) return reject(*why);
  if (in.answered) return;
  if (!row->rt_kind) {  // a handler that neither answered nor has the loop do it: a bug here
    return reject(
        fmt::format("{}: not handled (a guidelockd bug; see its log)", kind_name(c.kind)));
  }
  if (in.pending.has_config) {
    if (const auto why = expired()) return reject(*why);  // settling can take 200 ms
  }

  if (!io_.push(in.cmd)) {
    return reject("the control loop's command queue is full; try again");
  }
  const std::uint32_t id = in.cmd.id;
  pending_[id] = std::move(in.pending);
  ack(client, c.correlation, gl_msg_ACCEPTED, "", status.state, status.config_revision);
}

void CommandServer::reject(const gl_msg_Command& c, const std::string& client,
                           const rt::LoopStatus& status, const std::string& why) {
  log_rejected_.log(spdlog::level::warn,
                    fmt::format("dds: {} from {} rejected: {}", kind_name(c.kind),
                                printable(client), printable_line(why)));
  ack(client, c.correlation, gl_msg_REJECTED, why, status.state, status.config_revision);
}

std::optional<std::string> CommandServer::to_loop(Incoming&) { return std::nullopt; }

std::optional<std::string> CommandServer::parse_arm(Incoming& in) {
  const gl_msg_Command& c = in.c;
  const std::string_view strategy = c.strategy != nullptr && *c.strategy ? c.strategy : "model";
  const std::string_view mode = c.mode != nullptr && *c.mode ? c.mode : "lock";
  const auto s = lock::parse_strategy(strategy);
  const auto m = lock::parse_mode(mode);
  if (!s) {
    return "strategy " + quoted(strategy, 40) +
           " is not valid; valid: none, guided1, guided2, model";
  }
  if (!m) return "mode " + quoted(mode, 40) + " is not valid; valid: lock, decel";
  std::lock_guard<std::mutex> g(mutex_);
  // Not given (a zero-initialised Command): the default; given, it must be a D.
  const double ratio = c.ratio_given ? c.ratio : in_force_.lock.ratio;
  if (const char* e = lock::arm_error(*s, ratio, *m)) {
    if (!lock::valid_ratio(ratio)) {  // said with the default the daemon would take
      return fmt::format(
          "ratio: {:g} is out of range; valid range [0, 1] (or "
          "ratio_given false for the daemon's default, {:g})",
          ratio, in_force_.lock.ratio);
    }
    return std::string(e);
  }
  in.cmd.strategy = *s;
  in.cmd.mode = *m;
  in.cmd.ratio = ratio;
  return std::nullopt;
}

std::optional<std::string> CommandServer::parse_set(Incoming& in) {
  const gl_msg_Command& c = in.c;
  if (c.settings._length > gl_msg_MAX_SETTINGS) {
    return fmt::format("set: {} settings in one command; at most {}; nothing was changed",
                       c.settings._length, gl_msg_MAX_SETTINGS);
  }
  std::vector<std::pair<std::string, double>> settings;
  for (std::uint32_t i = 0; i < c.settings._length; ++i) {
    const std::string_view name =
        c.settings._buffer[i].name != nullptr ? c.settings._buffer[i].name : "";
    if (name.size() > dds::kMaxSettingName) {
      return fmt::format(
          "set: {} is not a parameter: names are at most {} characters; nothing was changed",
          printable(name, 48), dds::kMaxSettingName);
    }
    settings.emplace_back(name, c.settings._buffer[i].value);
  }
  if (settings.empty()) return "set: no parameters given";
  // A set is built on the parameters in force: an earlier set still on its way to the loop
  // (applied between two blocks) is waited for, so that two sets in flight cannot build on the
  // same revision and the second silently undo the first.
  if (!settle_pending_sets(std::chrono::milliseconds(200))) {
    return "set: the previous parameter set was not applied within 200 ms (is the real-time "
           "loop running?); nothing was changed, try again";
  }
  lock::ControllerOptions l{};
  lock::ServoOptions s{};
  std::uint32_t revision = 0;
  {
    std::lock_guard<std::mutex> g(mutex_);
    l = in_force_.lock;
    s = in_force_.servo;
    revision = in_force_.revision;
  }
  ConfigErrors errors = apply_settings(settings, l, s);
  // Every value given is the one in force: nothing to apply, so nothing is disturbed (an
  // applied set aborts an attempt in progress, whose plan was made with the old values). The
  // set in force changes only on this thread.
  bool unchanged = false;
  if (errors.empty()) {
    std::lock_guard<std::mutex> g(mutex_);
    unchanged = same_values(l, in_force_.lock, lock::controller_params()) &&
                same_values(s, in_force_.servo, lock::servo_params());
  }
  if (unchanged) {
    log_noop_.log(spdlog::level::info, fmt::format("dds: set from {} changed nothing (revision {})",
                                                   printable(in.client), revision));
    ack(in.client, c.correlation, gl_msg_COMPLETED,
        "nothing to change: every value given is the one in force", in.status.state, revision);
    in.answered = true;
    return std::nullopt;
  }
  if (errors.empty()) {
    for (auto& e : rt::check_consistency(loop_options_, backend_, l)) errors.push_back(e);
  }
  if (errors.empty()) {
    try {
      in.cmd.config = lock::prepare(l, s, revision + 1);
    } catch (const ConfigException& e) {  // the servo design (margins)
      for (const auto& x : e.errors()) errors.push_back(x);
    }
  }
  if (!errors.empty()) return "nothing was changed: " + join_errors(errors);
  in.pending.has_config = true;
  in.pending.lock_options = l;
  in.pending.servo_options = s;
  return std::nullopt;
}

bool CommandServer::settle_pending_sets(std::chrono::microseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    rt::CommandResult r;
    while (io_.pop_result(r)) handle_result(r);
    const bool pending_set = std::any_of(pending_.begin(), pending_.end(),
                                         [](const auto& kv) { return kv.second.has_config; });
    if (!pending_set) return true;
    if (Clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::microseconds(50));
  }
}

void CommandServer::handle_result(const rt::CommandResult& r) {
  const auto it = pending_.find(r.id);
  if (it == pending_.end()) {  // not from DDS (e.g. --arm at start): log it as the supervisor would
    spdlog::log(r.status == lock::CommandStatus::kOk ? spdlog::level::info : spdlog::level::warn,
                "[{}] command {} (id {}): {}, state {}", cavity_, rt::to_string(r.kind), r.id,
                lock::to_string(r.status), lock::to_string(r.state));
    return;
  }
  const Pending p = std::move(it->second);
  pending_.erase(it);
  if (r.status == lock::CommandStatus::kOk) {
    if (p.has_config) {
      std::lock_guard<std::mutex> g(mutex_);
      // The values this set changed are the set's from now on.
      const auto mark_set = [&](std::string_view key) {
        in_force_.sources[std::string(key)] = "set";
      };
      for_each_change(in_force_.lock, p.lock_options, lock::controller_params(), mark_set);
      for_each_change(in_force_.servo, p.servo_options, lock::servo_params(), mark_set);
      in_force_.lock = p.lock_options;
      in_force_.servo = p.servo_options;
      in_force_.revision = r.config_revision;
      parameters_changed_ = true;
    }
    log_done_.log(spdlog::level::info,
                  fmt::format("dds: {} from {} completed (state {})", kind_name(p.who.kind),
                              printable(p.who.client), lock::to_string(r.state)));
    ack(p.who.client, p.who.correlation, gl_msg_COMPLETED, "", r.state, r.config_revision);
  } else {
    const std::string why = refusal(p.who.kind, r, io_.status().fault);
    log_refused_.log(spdlog::level::warn,
                     fmt::format("dds: {} from {} refused: {}", kind_name(p.who.kind),
                                 printable(p.who.client), why));
    ack(p.who.client, p.who.correlation, gl_msg_REJECTED, why, r.state, r.config_revision);
  }
}

std::optional<std::string> CommandServer::snapshot_or_fetch(Incoming& in) {
  const gl_msg_Command& c = in.c;
  if (!snapshots_) {
    return fmt::format("{}: snapshots are off on this daemon ([daemon] snapshots = false)",
                       kind_name(c.kind));
  }
  // Not for the RT loop: the snapshot and fetch threads answer these (answer_later).
  in.answered = true;
  const Requester who{in.client, c.correlation, c.kind};
  if (c.kind == gl_msg_SNAPSHOT) {
    const std::uint64_t tag = in.cmd.id;
    if (auto why = snapshots_->request(tag)) return "snapshot: " + *why;
    snapshot_requests_[tag] = who;
  } else {
    const std::string_view id = c.snapshot != nullptr ? c.snapshot : "";
    if (!snapshot::Store::valid_id(id)) {
      return fmt::format(
          "fetch_snapshot: {} is not a snapshot id (1 to 96 characters of "
          "A-Z a-z 0-9 . _ -; guidelockctl snapshots lists them)",
          printable(id, 100));
    }
    const std::string path = snapshots_->find(std::string(id));
    if (path.empty()) {
      return fmt::format(
          "fetch_snapshot: no snapshot {} (removed, or never taken; "
          "guidelockctl snapshots lists them)",
          id);
    }
    if (auto why = snapshots_->fetch(who, std::string(id), path)) return *why;
  }
  ack(in.client, c.correlation, gl_msg_ACCEPTED, "", in.status.state, in.status.config_revision);
  return std::nullopt;
}

void CommandServer::answer_later(std::uint64_t tag, const Requester& who, bool ok,
                                 std::string reason) {
  std::lock_guard<std::mutex> g(later_mutex_);
  later_.push_back({tag, who, ok, std::move(reason)});
}

void CommandServer::answer_finished() {
  std::vector<Later> answers;
  {
    std::lock_guard<std::mutex> g(later_mutex_);
    if (later_.empty()) return;
    answers.swap(later_);
  }
  const rt::LoopStatus s = io_.status();
  for (auto& a : answers) {
    Requester who = std::move(a.who);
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

}  // namespace gl::daemon
