// guidelock-console's web server (Boost.Beast, one thread): the page and its files, a WebSocket
// per page with a tick every `tick_s`, /metrics, /api/state, and, with commands allowed,
// POST /api/command. It never blocks on the DDS side: the model's mutex is held only to build
// a message, and commands are handed to a worker (CommandSink) whose answer comes back later.
#pragma once

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "clients/console/model.hpp"

namespace gl::console {

// A file the server serves (embedded in the binary at build time).
struct Asset {
  std::string_view path;  // "/", "/static/console.js", ...
  std::string_view content_type;
  std::string_view body;
};
const std::vector<Asset>& assets();

// A command a page asked for, checked: kind arm | disarm | abort | release | reset.
struct CommandRequest {
  std::string cavity;
  std::string kind;
  std::string strategy;  // arm
  std::string mode;      // arm
  double ratio = NAN;    // arm; NaN: the daemon's default
};

// Parses and checks a command request's JSON body; an error (what, and what is valid) or empty.
std::string parse_command_request(std::string_view body, CommandRequest& out);

// Where commands go (the console's DDS command worker). submit() returns false at once when
// it cannot take more; otherwise `done` is called later (on any thread) with the answer as
// JSON: {"result": "completed" | "accepted" | "rejected" | "timeout" | "no_daemon" | "error",
// "reason": ..., "state": ..., "client": ..., "correlation": ...}.
class CommandSink {
 public:
  virtual ~CommandSink() = default;
  virtual bool submit(const CommandRequest& r, std::function<void(nlohmann::json)> done) = 0;
};

struct ServerOptions {
  boost::asio::ip::tcp::endpoint listen{boost::asio::ip::make_address("127.0.0.1"), 8787};
  bool allow_commands = false;
  std::string token;                 // every command request carries it (X-Guidelock-Token)
  std::size_t max_pages = 8;         // WebSockets at once; more are refused with 503 and why
  std::size_t max_connections = 64;  // HTTP connections at once; more are closed at accept
  double tick_s = 0.04;              // a page's update period (25 per second)
  std::size_t max_page_backlog = 4;  // messages queued to a slow page before it is skipped
};

class Server {
 public:
  // Binds at once (std::system_error naming the address when it cannot).
  Server(boost::asio::io_context& io, Model& model, ServerOptions o, CommandSink* commands);
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  boost::asio::ip::tcp::endpoint local_endpoint() const;
  // The origins a command request may come from: http://ADDR:PORT (and http://localhost:PORT
  // for a loopback address).
  const std::vector<std::string>& origins() const noexcept;
  void start();
  void stop();

  struct Counters {
    std::uint64_t pages = 0;             // open now
    std::uint64_t pages_refused = 0;     // over max_pages
    std::uint64_t pages_closed_bad = 0;  // closed for a bad message or frame
    std::uint64_t connections_refused = 0;
    std::uint64_t requests = 0;
    std::uint64_t commands = 0;
    std::uint64_t commands_refused = 0;  // 403
  };
  Counters counters() const;  // on the server's thread

  struct Impl;

 private:
  std::shared_ptr<Impl> impl_;
};

}  // namespace gl::console
