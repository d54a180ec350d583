// What the daemon remembers about the clients that sent it commands: the recent (client,
// correlation) pairs and the answer each got, so that a repeated command is answered again and
// not executed again. Remote peers create this state, so it is bounded: at most `max_clients`
// clients (the least recently heard from is forgotten first, and reported so that its DDS ack
// instance can be unregistered), at most `window` commands per client (oldest first). Not
// thread-safe: the command thread owns it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <list>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>

namespace gl::daemon {

template <class Status>
class ClientTable {
 public:
  struct Answer {
    std::uint64_t correlation = 0;
    Status status{};
    std::string reason;
  };

  ClientTable(std::size_t max_clients, std::size_t window)
      : max_clients_(max_clients < 1 ? 1 : max_clients), window_(window < 1 ? 1 : window) {}

  // The answer last recorded for (client, correlation), if it is still remembered; marks the
  // client as just heard from.
  const Answer* find(const std::string& client, std::uint64_t correlation) {
    const auto it = index_.find(client);
    if (it == index_.end()) return nullptr;
    touch(it->second);
    for (const Answer& a : it->second->answers) {
      if (a.correlation == correlation) return &a;
    }
    return nullptr;
  }

  // Records (or replaces) the answer to (client, correlation). Returns the client forgotten to
  // make room for a new one, if any.
  std::optional<std::string> record(const std::string& client, std::uint64_t correlation,
                                    Status status, std::string_view reason) {
    std::optional<std::string> evicted;
    auto it = index_.find(client);
    if (it == index_.end()) {
      if (lru_.size() >= max_clients_) {
        evicted = std::move(lru_.back().client);
        index_.erase(*evicted);
        lru_.pop_back();
      }
      lru_.push_front(Entry{client, {}});
      it = index_.emplace(client, lru_.begin()).first;
    } else {
      touch(it->second);
    }
    std::deque<Answer>& answers = it->second->answers;
    for (Answer& a : answers) {
      if (a.correlation == correlation) {
        a.status = status;
        a.reason.assign(reason);
        return evicted;
      }
    }
    answers.push_back(Answer{correlation, status, std::string(reason)});
    if (answers.size() > window_) answers.pop_front();
    return evicted;
  }

  std::size_t clients() const noexcept { return lru_.size(); }
  std::size_t max_clients() const noexcept { return max_clients_; }
  std::size_t window() const noexcept { return window_; }

 private:
  struct Entry {
    std::string client;
    std::deque<Answer> answers;
  };
  using Iter = typename std::list<Entry>::iterator;

  void touch(Iter it) { lru_.splice(lru_.begin(), lru_, it); }

  std::size_t max_clients_;
  std::size_t window_;
  std::list<Entry> lru_;  // most recently heard from first
  std::unordered_map<std::string, Iter> index_;
};

}  // namespace gl::daemon
