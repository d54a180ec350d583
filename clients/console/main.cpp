// guidelock-console: a live console in the browser, and Prometheus metrics, for the cavities
// that guidelockd instances publish over DDS. A DDS client like guidelockctl: the daemon knows
// nothing of it. See the README ("Live console") and --help.
#include <fmt/format.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <thread>

#include "clients/client.hpp"
#include "clients/console/model.hpp"
#include "clients/console/server.hpp"
#include "clients/console/views.hpp"
#include "config/version.hpp"
#include "idl/commands.hpp"
#include "snapshot/snapshot.hpp"

namespace {

namespace asio = boost::asio;
using json = nlohmann::json;
using gl::console::Clock;
using gl::console::Model;

// Reads Status, Telemetry, LockEvent and Parameters into the model until stopped.
class DdsReaders {
 public:
  DdsReaders(Model& model, const std::vector<std::string>& cavities,
             const gl::dds::SecurityOptions& security)
      : model_(model), participant_(0, security), waitset_(participant_) {
    // One set of readers per followed cavity (its partition), or one for every partition.
    const std::vector<std::string> partitions =
        cavities.empty() ? std::vector<std::string>{"*"} : cavities;
    for (const std::string& p : partitions) {
      auto r = std::make_unique<Set>(participant_, p);
      waitset_.attach_reader(r->status.get());
      waitset_.attach_reader(r->telemetry.get());
      waitset_.attach_reader(r->events.get());
      waitset_.attach_reader(r->params.get());
      waitset_.attach_reader(r->snapshots.get());
      sets_.push_back(std::move(r));
    }
    thread_ = std::thread([this] { run(); });
  }
  ~DdsReaders() {
    stop_ = true;
    waitset_.wake();
    thread_.join();
  }

 private:
  struct Set {
    Set(gl::dds::Participant& p, const std::string& partition)
        : status(p, partition, gl::dds::Profile::kStatus),
          telemetry(p, partition, gl::dds::Profile::kTelemetry),
          events(p, partition, gl::dds::Profile::kLockEvent),
          params(p, partition, gl::dds::Profile::kParameters),
          snapshots(p, partition, gl::dds::Profile::kSnapshotList) {}
    gl::dds::Reader<gl_msg_Status> status;
    gl::dds::Reader<gl_msg_Telemetry> telemetry;
    gl::dds::Reader<gl_msg_LockEvent> events;
    gl::dds::Reader<gl_msg_Parameters> params;
    gl::dds::Reader<gl_msg_SnapshotList> snapshots;
  };

  void run() {
    while (!stop_) {
      waitset_.wait(std::chrono::milliseconds(100));
      for (auto& s : sets_) {
        // Taken a few at a time so that the web side never waits long for the mutex.
        for (int n = 1; n > 0 && !stop_;) {
          std::lock_guard<std::mutex> g(model_.mutex());
          const auto now = Clock::now();
          n = s->telemetry.take_each(
              [&](const gl_msg_Telemetry& t, const dds_sample_info_t& info) {
                model_.ingest_telemetry(t, info.source_timestamp, now);
              },
              8);
          n += s->status.take_each([&](const gl_msg_Status& st,
                                       const dds_sample_info_t&) { model_.ingest_status(st, now); },
                                   8);
          n += s->events.take_each([&](const gl_msg_LockEvent& e,
                                       const dds_sample_info_t&) { model_.ingest_event(e, now); },
                                   16);
          n += s->params.take_each(
              [&](const gl_msg_Parameters& p, const dds_sample_info_t&) {
                model_.ingest_parameters(p, now);
              },
              4);
          n += s->snapshots.take_each(
              [&](const gl_msg_SnapshotList& l, const dds_sample_info_t&) {
                model_.ingest_snapshot_list(l, now);
              },
              4);
        }
      }
    }
  }

  Model& model_;
  gl::dds::Participant participant_;
  gl::dds::WaitSet waitset_;
  std::vector<std::unique_ptr<Set>> sets_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// Sends the pages' commands, one at a time, as ordinary Commands with the console's client id.
class DdsCommands : public gl::console::CommandSink {
 public:
  DdsCommands(std::string client_id, gl::dds::SecurityOptions security)
      : client_id_(std::move(client_id)), security_(std::move(security)) {
    thread_ = std::thread([this] { run(); });
  }
  ~DdsCommands() override {
    {
      std::lock_guard<std::mutex> g(mutex_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  const std::string& client_id() const noexcept { return client_id_; }

  bool submit(const gl::console::CommandRequest& r, std::function<void(json)> done) override {
    std::lock_guard<std::mutex> g(mutex_);
    if (queue_.size() >= kMaxQueued) return false;
    queue_.emplace_back(r, std::move(done));
    cv_.notify_one();
    return true;
  }

 private:
  static constexpr std::size_t kMaxQueued = 4;

  void run() {
    for (;;) {
      std::pair<gl::console::CommandRequest, std::function<void(json)>> job;
      {
        std::unique_lock<std::mutex> g(mutex_);
        cv_.wait(g, [&] { return stop_ || !queue_.empty(); });
        if (stop_) return;
        job = std::move(queue_.front());
        queue_.pop_front();
      }
      job.second(execute(job.first));
    }
  }

  json execute(const gl::console::CommandRequest& r) {
    gl::client::CommandSpec spec;
    spec.kind = gl::dds::find_command(r.kind)->kind;  // parse_command_request checked the name
    if (spec.kind == gl_msg_ARM) {
      spec.strategy = r.strategy;
      spec.mode = r.mode;
      spec.ratio = r.ratio;
    }
    json answer = {{"client", client_id_}};
    try {
      auto& c = clients_[r.cavity];
      if (!c) c = std::make_unique<gl::client::Client>(r.cavity, client_id_, security_);
      const gl::client::CommandOutcome out = c->send(spec, std::chrono::seconds(5));
      if (out.final) {
        answer["result"] = out.final->status == gl_msg_COMPLETED ? "completed" : "rejected";
        answer["reason"] = out.final->reason;
        answer["state"] = out.final->state;
      } else if (out.accepted) {
        answer["result"] = "accepted";
        answer["reason"] = "accepted; no final answer within 5 s";
        answer["state"] = out.accepted->state;
      } else {
        answer["result"] = out.exit == gl::client::kNoDaemon ? "no_daemon" : "timeout";
        answer["reason"] = out.message;
      }
      answer["ms"] = std::chrono::duration<double, std::milli>(out.to_final).count();
    } catch (const std::exception& e) {
      answer["result"] = "error";
      answer["reason"] = e.what();
    }
    return answer;
  }

  std::string client_id_;
  gl::dds::SecurityOptions security_;
  std::map<std::string, std::unique_ptr<gl::client::Client>> clients_;  // followed cavities only
  std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<std::pair<gl::console::CommandRequest, std::function<void(json)>>> queue_;
  bool stop_ = false;
  std::thread thread_;
};

// Fetches each followed cavity's newest snapshot (FETCH_SNAPSHOT, the one command a read-only
// console sends: it changes nothing on the daemon) and puts its reduced view into the model for
// the pages. One fetch at a time; a cavity whose newest snapshot was fetched (or failed) waits
// for the next one.
class SnapshotFetcher {
 public:
  SnapshotFetcher(Model& model, std::string client_id, gl::dds::SecurityOptions security)
      : model_(model), client_id_(std::move(client_id)), security_(std::move(security)) {
    thread_ = std::thread([this] { run(); });
  }
  ~SnapshotFetcher() {
    {
      std::lock_guard<std::mutex> g(mutex_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }

 private:
  static constexpr int kColumns = 800;

  void run() {
    for (;;) {
      {
        std::unique_lock<std::mutex> g(mutex_);
        if (cv_.wait_for(g, std::chrono::milliseconds(300), [&] { return stop_; })) return;
      }
      std::string cavity, id;
      {
        std::lock_guard<std::mutex> g(model_.mutex());
        for (auto& [name, c] : model_.cavities()) {
          if (!c.newest_snapshot.empty() && c.newest_snapshot != c.fetched_snapshot) {
            cavity = name;
            id = c.newest_snapshot;
            model_.find(name)->fetched_snapshot = id;
            break;
          }
        }
      }
      if (!id.empty()) fetch(cavity, id);
    }
  }

  void fetch(const std::string& cavity, const std::string& id) {
    json view;
    try {
      auto& c = clients_[cavity];
      if (!c) c = std::make_unique<gl::client::Client>(cavity, client_id_, security_);
      const auto got = gl::client::fetch_snapshot(*c, id, std::chrono::seconds(10));
      if (got.exit != gl::client::kOk) throw std::runtime_error(got.message);
      view = gl::console::snapshot_view(gl::snapshot::read_hdf5_image(got.bytes, id), kColumns);
      view["fetch_ms"] = std::chrono::duration<double, std::milli>(got.elapsed).count();
    } catch (const std::exception& e) {
      view = {{"id", id}, {"error", e.what()}};
    }
    std::lock_guard<std::mutex> g(model_.mutex());
    if (auto* c = model_.find(cavity)) {
      c->snapshot = std::move(view);
      ++c->snapshot_version;
    }
  }

  Model& model_;
  std::string client_id_;
  gl::dds::SecurityOptions security_;
  std::map<std::string, std::unique_ptr<gl::client::Client>> clients_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool stop_ = false;
  std::thread thread_;
};

std::string random_token() {
  std::random_device rd;
  std::string t;
  for (int i = 0; i < 4; ++i) t += fmt::format("{:08x}", rd());
  return t;
}

// "ADDR:PORT" (an IPv6 address in brackets) into an endpoint, or an error.
std::optional<asio::ip::tcp::endpoint> parse_listen(const std::string& s, std::string& error) {
  const auto colon = s.rfind(':');
  if (colon == std::string::npos || colon + 1 == s.size()) {
    error = "--listen \"" + s + "\" is not ADDR:PORT (e.g. 127.0.0.1:8787)";
    return std::nullopt;
  }
  std::string host = s.substr(0, colon);
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']')
    host = host.substr(1, host.size() - 2);
  const std::string port = s.substr(colon + 1);
  boost::system::error_code ec;
  const auto addr = asio::ip::make_address(host, ec);
  if (ec) {
    error = "--listen: \"" + host + "\" is not an IP address (e.g. 127.0.0.1)";
    return std::nullopt;
  }
  char* end = nullptr;
  const long p = std::strtol(port.c_str(), &end, 10);
  if (*end != '\0' || p < 0 || p > 65535) {
    error = "--listen: port \"" + port + "\" is not 0 to 65535";
    return std::nullopt;
  }
  return asio::ip::tcp::endpoint(addr, static_cast<unsigned short>(p));
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "guidelock-console: a live console in the browser (traces, state, attempts) and "
      "Prometheus metrics (/metrics) for the cavities guidelockd publishes over DDS. "
      "Read-only unless --allow-commands. Exit codes: 0 stopped by a signal, 2 usage, 6 DDS or "
      "the listening socket could not be set up."};
  app.set_version_flag("--version", gl::version_line("guidelock-console"));
  std::vector<std::string> cavities;
  app.add_option("--cavity", cavities,
                 "a cavity to follow (repeatable); none: every cavity discovered, up to "
                 "--max-cavities");
  std::string listen = "127.0.0.1:8787";
  app.add_option("--listen", listen, "ADDR:PORT to serve on (port 0: any free port)")
      ->capture_default_str();
  bool allow_commands = false;
  app.add_flag("--allow-commands", allow_commands,
               "buttons for arm, disarm, abort, release and reset; every request must carry the "
               "token of the URL printed at start and come from the console's own origin");
  gl::console::ServerOptions so;
  app.add_option("--max-pages", so.max_pages, "browser pages served at once")
      ->check(CLI::Range(1, 256))
      ->capture_default_str();
  gl::console::ModelOptions mo;
  app.add_option("--max-cavities", mo.max_cavities,
                 "cavities followed at most when discovering (each keeps its trace in memory)")
      ->check(CLI::Range(1, 256))
      ->capture_default_str();
  double fps = 25.0;
  app.add_option("--rate", fps, "page updates per second")
      ->check(CLI::Range(1.0, 60.0))
      ->capture_default_str();
  app.add_option("--stale", mo.stale_s, "seconds without a Status before a daemon is shown gone")
      ->check(CLI::Range(0.2, 60.0))
      ->capture_default_str();
  bool no_snapshots = false;
  app.add_flag("--no-snapshots", no_snapshots,
               "do not fetch the cavities' newest snapshots (by default the console fetches each "
               "new one, FETCH_SNAPSHOT, and shows it beside the live traces)");
  std::string secure_dir;
  app.add_option("--secure", secure_dir,
                 "DDS Security: a role directory made by guidelock-pki (an operator's, for "
                 "--allow-commands)")
      ->envname("GUIDELOCK_SECURE_DIR");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? 0 : 2;
  }
  for (const std::string& c : cavities) {
    if (!gl::dds::valid_cavity_name(c)) {
      std::fprintf(stderr, "guidelock-console: --cavity \"%s\" is not a cavity name (%s)\n",
                   c.c_str(), gl::dds::kValidCavityNames);
      return 2;
    }
  }
  std::string error;
  const auto ep = parse_listen(listen, error);
  if (!ep) {
    std::fprintf(stderr, "guidelock-console: %s\n", error.c_str());
    return 2;
  }
  mo.follow = cavities;
  so.listen = *ep;
  so.allow_commands = allow_commands;
  so.token = random_token();
  so.tick_s = 1.0 / fps;
  gl::dds::SecurityOptions security;
  if (!secure_dir.empty()) {
    security.enabled = true;
    security.files = gl::dds::security_files_in(secure_dir);
  }

  asio::io_context io;
  Model model(mo);
  std::unique_ptr<DdsCommands> commands;
  std::unique_ptr<DdsReaders> readers;
  std::unique_ptr<SnapshotFetcher> fetcher;
  std::unique_ptr<gl::console::Server> server;
  try {
    if (allow_commands) {
      char host[256] = {0};
      gethostname(host, sizeof host - 1);
      commands = std::make_unique<DdsCommands>(
          gl::client::client_id_for(std::string("console-") + host), security);
    }
    server = std::make_unique<gl::console::Server>(io, model, so, commands.get());
    readers = std::make_unique<DdsReaders>(model, cavities, security);
    if (!no_snapshots) {
      char host[256] = {0};
      gethostname(host, sizeof host - 1);
      fetcher = std::make_unique<SnapshotFetcher>(
          model, gl::client::client_id_for(std::string("console-snap-") + host), security);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "guidelock-console: %s\n", e.what());
    return 6;
  }
  server->start();
  const std::string url = server->origins().front() + "/";
  if (allow_commands) {
    std::printf("guidelock-console: serving %s?token=%s (commands allowed, client id %s)\n",
                url.c_str(), so.token.c_str(), commands->client_id().c_str());
  } else {
    std::printf("guidelock-console: serving %s (read-only)\n", url.c_str());
  }
  std::printf("guidelock-console: metrics at %smetrics; following %s\n", url.c_str(),
              cavities.empty() ? "every cavity discovered"
                               : fmt::format("{}", fmt::join(cavities, ", ")).c_str());
  std::fflush(stdout);

  asio::signal_set signals(io, SIGINT, SIGTERM);
  signals.async_wait([&](const boost::system::error_code&, int) {
    server->stop();
    io.stop();
  });
  io.run();
  fetcher.reset();
  readers.reset();
  commands.reset();
  return 0;
}
