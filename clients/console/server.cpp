#include "clients/console/server.hpp"

#include "idl/commands.hpp"
#include "interface/states.hpp"

#include <fmt/format.h>

#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <cmath>
#include <deque>
#include <optional>
#include <set>

#include "clients/console/metrics.hpp"
#include "clients/console/views.hpp"

namespace gl::console {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;
using json = nlohmann::json;

std::string parse_command_request(std::string_view body, CommandRequest& out) {
  const json j = json::parse(body, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return "the body is not a JSON object";
  CommandRequest r;
  auto string_member = [&](const char* key, std::string& into, bool required) -> std::string {
    const auto it = j.find(key);
    if (it == j.end()) return required ? fmt::format("\"{}\" is missing", key) : std::string();
    if (!it->is_string()) return fmt::format("\"{}\" is not a string", key);
    into = it->get<std::string>();
    return {};
  };
  if (auto e = string_member("cavity", r.cavity, true); !e.empty()) return e;
  if (auto e = string_member("kind", r.kind, true); !e.empty()) return e;
  if (auto e = string_member("strategy", r.strategy, false); !e.empty()) return e;
  if (auto e = string_member("mode", r.mode, false); !e.empty()) return e;
  const auto console_kind = [](const gl::dds::CommandKindInfo& c) { return c.console; };
  const gl::dds::CommandKindInfo* kind = gl::dds::find_command(r.kind);
  if (kind == nullptr || !console_kind(*kind)) {
    return fmt::format("\"kind\" \"{}\" is not a command; valid: {}", r.kind,
                       gl::dds::command_list(console_kind));
  }
  if (r.kind == "arm") {
    if (r.strategy.empty()) r.strategy = "model";
    if (r.mode.empty()) r.mode = "lock";
    static const std::set<std::string, std::less<>> strategies = {"model", "guided2", "guided1",
                                                                  "none"};
    if (!strategies.contains(r.strategy)) {
      return fmt::format("\"strategy\" \"{}\"; valid: model, guided2, guided1, none", r.strategy);
    }
    if (r.mode != "lock" && r.mode != "decel") {
      return fmt::format("\"mode\" \"{}\"; valid: lock, decel", r.mode);
    }
    if (const auto it = j.find("ratio"); it != j.end() && !it->is_null()) {
      if (!it->is_number()) return "\"ratio\" is not a number";
      r.ratio = it->get<double>();
      if (!(r.ratio >= 0.0 && r.ratio <= 1.0)) {
        return fmt::format("\"ratio\" {:g}; valid: 0 to 1 (or null: the daemon's default)",
                           r.ratio);
      }
    }
  } else if (!r.strategy.empty() || !r.mode.empty() || j.contains("ratio")) {
    return fmt::format("\"{}\" takes no strategy, mode or ratio", r.kind);
  }
  out = std::move(r);
  return {};
}

namespace {

class WsSession;

std::int64_t wall_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

}  // namespace

struct Server::Impl : std::enable_shared_from_this<Server::Impl> {
  Impl(asio::io_context& io_, Model& m, ServerOptions o, CommandSink* c)
      : io(io_), model(m), options(std::move(o)), commands(c), acceptor(io_), timer(io_) {}

  asio::io_context& io;
  Model& model;
  ServerOptions options;
  CommandSink* commands;
  tcp::acceptor acceptor;
  asio::steady_timer timer;
  std::vector<std::string> origins;
  std::vector<std::string> hosts;  // the Host headers accepted (empty: any)
  std::set<std::shared_ptr<WsSession>> pages;
  std::size_t pending_pages = 0;  // WebSocket handshakes under way (they count as pages)
  std::size_t connections = 0;
  bool any_address = false;  // bound to 0.0.0.0 or ::: the page's origin is its Host

  // Whether a browser page from `origin` may use the console, given the request's Host.
  bool origin_ok(const std::string& origin, const std::string& host) const {
    if (std::find(origins.begin(), origins.end(), origin) != origins.end()) return true;
    return any_address && !host.empty() && origin == "http://" + host;
  }
  Counters counters;
  bool stopped = false;

  void accept();
  void accept_later();
  void tick();
  void broadcast(const std::string& text);
  std::string state_json();
};

namespace {

// One page's WebSocket.
class WsSession : public std::enable_shared_from_this<WsSession> {
 public:
  WsSession(std::shared_ptr<Server::Impl> server, beast::tcp_stream&& stream)
      : server_(std::move(server)), ws_(std::move(stream)) {}

  template <class Body>
  void start(http::request<Body> req) {
    ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
    ws_.read_message_max(kMaxPageMessage);
    ++server_->pending_pages;
    ws_.async_accept(req, [self = shared_from_this()](beast::error_code ec) {
      --self->server_->pending_pages;
      if (ec) return self->finish();
      self->server_->pages.insert(self);
      self->read();
    });
  }

  // A tick for this page, unless it is behind (its streams then catch up on a later tick).
  void tick() {
    if (closing_ || queue_.size() >= server_->options.max_page_backlog) return;
    std::string text;
    {
      std::lock_guard<std::mutex> g(server_->model.mutex());
      text = tick_message(server_->model, view_, Clock::now(), wall_ms());
    }
    send(std::move(text));
  }

  void send(std::string text) {
    if (closing_) return;
    queue_.push_back(std::move(text));
    if (queue_.size() == 1) write();
  }

  void close() {
    if (closing_) return;
    closing_ = true;
    beast::get_lowest_layer(ws_).cancel();
  }

 private:
  void read() {
    ws_.async_read(buffer_, [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) return self->finish();
      self->on_message();
    });
  }

  void on_message() {
    if (!ws_.got_text()) return refuse("binary messages are not accepted; send JSON text");
    const std::string text = beast::buffers_to_string(buffer_.data());
    buffer_.consume(buffer_.size());
    std::optional<RangeRequest> range;
    const std::string error = apply_page_message(text, view_, range);
    if (!error.empty()) return refuse(error);
    if (range) {
      if (queue_.size() >= server_->options.max_page_backlog) {
        send(to_text(json{{"type", "range"}, {"id", range->id}, {"error", "busy: try again"}}));
      } else {
        std::string answer;
        {
          std::lock_guard<std::mutex> g(server_->model.mutex());
          answer = range_message(server_->model, *range);
        }
        send(std::move(answer));
      }
    }
    read();
  }

  // A bad message closes this page's connection with the reason (and nothing else).
  void refuse(const std::string& why) {
    ++server_->counters.pages_closed_bad;
    closing_ = true;
    websocket::close_reason reason(websocket::close_code::policy_error,
                                   why.substr(0, 120));  // a close frame holds 123 bytes
    ws_.async_close(reason, [self = shared_from_this()](beast::error_code) { self->finish(); });
  }

  void write() {
    ws_.text(true);
    ws_.async_write(asio::buffer(queue_.front()),
                    [self = shared_from_this()](beast::error_code ec, std::size_t) {
                      if (ec) return self->finish();
                      self->queue_.pop_front();
                      if (!self->queue_.empty()) self->write();
                    });
  }

  void finish() {
    closing_ = true;
    server_->pages.erase(shared_from_this());
  }

  std::shared_ptr<Server::Impl> server_;
  websocket::stream<beast::tcp_stream> ws_;
  beast::flat_buffer buffer_;
  std::deque<std::string> queue_;
  View view_;
  bool closing_ = false;
};

// One HTTP connection (keep-alive); it becomes a WsSession on an upgrade to /ws.
class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(std::shared_ptr<Server::Impl> server, tcp::socket&& socket)
      : server_(std::move(server)), stream_(std::move(socket)) {}
  ~HttpSession() { --server_->connections; }

  void start() { read(); }

 private:
  using Request = http::request<http::string_body>;
  using Response = http::response<http::string_body>;

  void read() {
    parser_.emplace();
    parser_->header_limit(8192);
    parser_->body_limit(8192);
    stream_.expires_after(std::chrono::seconds(30));
    http::async_read(stream_, buffer_, *parser_,
                     [self = shared_from_this()](beast::error_code ec, std::size_t) {
                       if (ec == http::error::body_limit || ec == http::error::header_limit) {
                         return self->reply_and_close(http::status::payload_too_large,
                                                      "request too large: headers and body "
                                                      "each at most 8 KiB\n");
                       }
                       if (ec) return;  // closed, timed out or not HTTP: the connection ends
                       self->on_request(self->parser_->release());
                     });
  }

  Response text(http::status st, std::string body, const char* type = "text/plain; charset=utf-8") {
    Response res{st, 11};
    res.set(http::field::server, "guidelock-console");
    res.set(http::field::content_type, type);
    res.set(http::field::cache_control, "no-store");
    res.set("X-Content-Type-Options", "nosniff");
    res.keep_alive(keep_alive_);
    res.body() = std::move(body);
    res.prepare_payload();
    return res;
  }

  void on_request(Request req) {
    ++server_->counters.requests;
    keep_alive_ = req.keep_alive();
    const std::string target(req.target());
    const std::string path = target.substr(0, target.find('?'));
    const auto& hosts = server_->hosts;
    if (!hosts.empty() &&
        std::find(hosts.begin(), hosts.end(), std::string(req[http::field::host])) == hosts.end()) {
      keep_alive_ = false;
      return write(text(http::status::forbidden,
                        fmt::format("Host \"{}\" is not this console; open {}/\n",
                                    std::string(req[http::field::host]).substr(0, 100),
                                    server_->origins.front())));
    }
    if (websocket::is_upgrade(req)) {
      if (path != "/ws") return write(text(http::status::not_found, "WebSockets are at /ws\n"));
      // A browser says where the page that opens the socket came from: only the console's own
      // pages may read its stream (a client without an Origin is not a browser page).
      const auto origin = req.find(http::field::origin);
      if (origin != req.end() &&
          std::find(server_->origins.begin(), server_->origins.end(),
                    std::string(origin->value())) == server_->origins.end()) {
        return write(text(http::status::forbidden,
                          fmt::format("origin \"{}\" is not this console's\n",
                                      std::string(origin->value()).substr(0, 100))));
      }
      if (server_->pages.size() + server_->pending_pages >= server_->options.max_pages) {
        ++server_->counters.pages_refused;
        return write(text(http::status::service_unavailable,
                          fmt::format("too many pages open: this console serves at most {} at "
                                      "once (--max-pages); close one and reload\n",
                                      server_->options.max_pages)));
      }
      stream_.expires_never();
      std::make_shared<WsSession>(server_, std::move(stream_))->start(std::move(req));
      return;
    }
    if (path == "/api/command") return command(std::move(req));
    if (req.method() != http::verb::get && req.method() != http::verb::head) {
      return write(text(http::status::method_not_allowed,
                        fmt::format("{} is not served: {} answers GET (and POST /api/command)\n",
                                    std::string(req.method_string()), path)));
    }
    if (path == "/metrics") {
      std::string body;
      {
        std::lock_guard<std::mutex> g(server_->model.mutex());
        body = metrics_text(cavity_metrics(server_->model, Clock::now()));
      }
      body += console_metrics();
      return write(
          text(http::status::ok, std::move(body), "text/plain; version=0.0.4; charset=utf-8"));
    }
    if (path == "/favicon.ico") {
      Response res = text(http::status::no_content, "");
      return write(std::move(res));
    }
    if (path == "/api/state") {
      return write(text(http::status::ok, server_->state_json(), "application/json"));
    }
    for (const Asset& a : assets()) {
      if (a.path == path) {
        return write(
            text(http::status::ok, std::string(a.body), std::string(a.content_type).c_str()));
      }
    }
    write(text(http::status::not_found,
               fmt::format("no such page: {}; the console serves /, /metrics, /api/state, /ws "
                           "and POST /api/command\n",
                           path.substr(0, 200))));
  }

  std::string console_metrics() const {
    const Server::Counters& c = server_->counters;
    return fmt::format(
        "# HELP guidelock_console_pages pages connected to the console now\n"
        "# TYPE guidelock_console_pages gauge\nguidelock_console_pages {}\n"
        "# HELP guidelock_console_pages_refused_total pages refused (too many at once)\n"
        "# TYPE guidelock_console_pages_refused_total counter\n"
        "guidelock_console_pages_refused_total {}\n"
        "# HELP guidelock_console_commands_total command requests the console sent on\n"
        "# TYPE guidelock_console_commands_total counter\nguidelock_console_commands_total {}\n"
        "# HELP guidelock_console_commands_refused_total command requests refused (403)\n"
        "# TYPE guidelock_console_commands_refused_total counter\n"
        "guidelock_console_commands_refused_total {}\n",
        server_->pages.size(), c.pages_refused, c.commands, c.commands_refused);
  }

  Response json_reply(http::status st, const char* result, const std::string& reason) {
    return text(st, to_text(json{{"result", result}, {"reason", reason}}) + "\n",
                "application/json");
  }

  void command(Request req) {
    if (req.method() != http::verb::post) {
      return write(text(http::status::method_not_allowed, "/api/command takes POST\n"));
    }
    auto refuse = [&](const std::string& why) {
      ++server_->counters.commands_refused;
      write(json_reply(http::status::forbidden, "refused", why));
    };
    if (!server_->options.allow_commands || server_->commands == nullptr) {
      return refuse("commands are off: start guidelock-console with --allow-commands");
    }
    const auto token = req.find("X-Guidelock-Token");
    if (token == req.end() || token->value() != server_->options.token) {
      return refuse("missing or wrong token: open the URL with ?token= that the console printed");
    }
    const auto origin = req.find(http::field::origin);
    const std::string o = origin == req.end() ? std::string() : std::string(origin->value());
    if (!server_->origin_ok(o, std::string(req[http::field::host]))) {
      return refuse(fmt::format("origin \"{}\" is not this console's ({})", o.substr(0, 100),
                                fmt::join(server_->origins, ", ")));
    }
    CommandRequest r;
    if (const std::string e = parse_command_request(req.body(), r); !e.empty()) {
      return write(json_reply(http::status::bad_request, "bad_request", e));
    }
    {
      std::lock_guard<std::mutex> g(server_->model.mutex());
      if (!server_->model.follows(r.cavity)) {
        return write(json_reply(
            http::status::bad_request, "bad_request",
            fmt::format("\"{}\" is not a cavity this console follows", r.cavity.substr(0, 40))));
      }
    }
    // The answer comes on the command worker's thread; everything after it runs on the server's
    // (the session, and its last reference, move into the posted handler). `io` outlives the
    // worker (main destroys the worker first).
    asio::io_context& io = server_->io;
    std::weak_ptr<Server::Impl> server = server_;
    const bool taken = server_->commands->submit(
        r, [self = shared_from_this(), &io, server, r](json answer) mutable {
          asio::post(io, [self = std::move(self), server, r, answer = std::move(answer)]() mutable {
            answer["cavity"] = r.cavity;
            answer["kind"] = r.kind;
            if (auto s = server.lock()) {
              ++s->counters.commands;
              s->broadcast(to_text(json{{"type", "ack"}, {"ack", answer}}));
            }
            self->write(self->text(http::status::ok, to_text(answer) + "\n", "application/json"));
          });
        });
    if (!taken) {
      write(json_reply(http::status::service_unavailable, "busy",
                       "commands are queued already; try again"));
    }
  }

  void reply_and_close(http::status st, std::string body) {
    keep_alive_ = false;
    write(text(st, std::move(body)));
  }

  void write(Response res) {
    auto sp = std::make_shared<Response>(std::move(res));
    http::async_write(stream_, *sp,
                      [self = shared_from_this(), sp](beast::error_code ec, std::size_t) {
                        if (ec) return;
                        if (!sp->keep_alive()) {
                          beast::error_code ignored;
                          self->stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
                          return;
                        }
                        self->read();
                      });
  }

  std::shared_ptr<Server::Impl> server_;
  beast::tcp_stream stream_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
  bool keep_alive_ = true;
};

}  // namespace

void Server::Impl::accept() {
  acceptor.async_accept([self = shared_from_this()](beast::error_code ec, tcp::socket socket) {
    if (self->stopped) return;
    if (ec) return self->accept_later();  // out of descriptors, say: try again soon, not now
    if (self->connections >= self->options.max_connections) {
      ++self->counters.connections_refused;
      beast::error_code ignored;
      socket.close(ignored);
    } else {
      ++self->connections;
      std::make_shared<HttpSession>(self, std::move(socket))->start();
    }
    self->accept();
  });
}

void Server::Impl::accept_later() {
  auto t = std::make_shared<asio::steady_timer>(io, std::chrono::milliseconds(100));
  t->async_wait([self = shared_from_this(), t](beast::error_code) {
    if (!self->stopped) self->accept();
  });
}

void Server::Impl::tick() {
  timer.expires_after(std::chrono::microseconds(static_cast<long>(options.tick_s * 1e6)));
  timer.async_wait([self = shared_from_this()](beast::error_code ec) {
    if (ec || self->stopped) return;
    const std::vector<std::shared_ptr<WsSession>> now(self->pages.begin(), self->pages.end());
    for (const auto& p : now) p->tick();
    self->tick();
  });
}

void Server::Impl::broadcast(const std::string& text) {
  const std::vector<std::shared_ptr<WsSession>> now(pages.begin(), pages.end());
  for (const auto& p : now) p->send(text);
}

std::string Server::Impl::state_json() {
  json cavities = json::array();
  {
    std::lock_guard<std::mutex> g(model.mutex());
    const auto now = Clock::now();
    for (const auto& [name, c] : model.cavities()) {
      cavities.push_back({{"name", name},
                          {"liveness", to_string(model.liveness(c, now))},
                          {"status", c.status},
                          {"params", c.params},
                          {"events", c.events.size()},
                          {"batches", c.batches},
                          {"batches_lost", c.batches_lost}});
    }
  }
  json states = json::array();
  for (const std::string_view name : kStateNames) states.push_back(name);
  return to_text(json{{"allow_commands", options.allow_commands},
                      {"states", std::move(states)},
                      {"pages", pages.size()},
                      {"max_pages", options.max_pages},
                      {"cavities", std::move(cavities)}});
}

Server::Server(asio::io_context& io, Model& model, ServerOptions o, CommandSink* commands)
    : impl_(std::make_shared<Impl>(io, model, std::move(o), commands)) {
  Impl& s = *impl_;
  const tcp::endpoint ep = s.options.listen;
  auto fail = [&](beast::error_code ec, const char* what) {
    if (ec) {
      throw std::system_error(ec,
                              fmt::format("{} {}:{}", what, ep.address().to_string(), ep.port()));
    }
  };
  beast::error_code ec;
  s.acceptor.open(ep.protocol(), ec);
  fail(ec, "cannot open a socket for");
  s.acceptor.set_option(asio::socket_base::reuse_address(true), ec);
  s.acceptor.bind(ep, ec);
  fail(ec, "cannot listen on");
  s.acceptor.listen(asio::socket_base::max_listen_connections, ec);
  fail(ec, "cannot listen on");
  const tcp::endpoint bound = s.acceptor.local_endpoint();
  const std::string port = std::to_string(bound.port());
  const std::string host = bound.address().is_v6() ? "[" + bound.address().to_string() + "]"
                                                   : bound.address().to_string();
  s.origins.push_back("http://" + host + ":" + port);
  s.any_address = bound.address().is_unspecified();
  if (bound.address().is_loopback()) {
    s.origins.push_back("http://localhost:" + port);
    // On loopback, only requests addressed to it: a web page whose name an attacker re-points
    // at 127.0.0.1 (DNS rebinding) sends its own name as Host, and is refused.
    s.hosts = {host + ":" + port, "localhost:" + port};
  }
}

Server::~Server() { stop(); }

tcp::endpoint Server::local_endpoint() const { return impl_->acceptor.local_endpoint(); }
const std::vector<std::string>& Server::origins() const noexcept { return impl_->origins; }

void Server::start() {
  impl_->accept();
  impl_->tick();
}

void Server::stop() {
  if (impl_->stopped) return;
  impl_->stopped = true;
  beast::error_code ignored;
  impl_->acceptor.close(ignored);
  impl_->timer.cancel();
  const std::vector<std::shared_ptr<WsSession>> now(impl_->pages.begin(), impl_->pages.end());
  for (const auto& p : now) p->close();
}

Server::Counters Server::counters() const {
  Counters c = impl_->counters;
  c.pages = impl_->pages.size();
  return c;
}

}  // namespace gl::console
