#include "snapshot/store.hpp"

#include <algorithm>
#include <filesystem>
#include <stdexcept>
#include <system_error>

#include <fmt/format.h>

namespace gl::snapshot {
namespace fs = std::filesystem;
namespace {

constexpr std::string_view kExt = ".h5";
constexpr std::string_view kPart = ".part";

}  // namespace

bool Store::valid_id(std::string_view id) noexcept {
  if (id.empty() || id.size() > 96 || id.front() == '.') return false;
  return std::all_of(id.begin(), id.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' ||
           c == '_' || c == '-';
  });
}

Store::Store(StoreOptions options) : options_(std::move(options)) {
  if (options_.dir.empty()) throw std::runtime_error("snapshot directory: no directory given");
  std::error_code ec;
  fs::create_directories(options_.dir, ec);
  if (ec || !fs::is_directory(options_.dir)) {
    throw std::runtime_error(
        fmt::format("snapshot directory {}: cannot be created or is not a directory{}",
                    options_.dir, ec ? ": " + ec.message() : std::string()));
  }
  for (const auto& e : fs::directory_iterator(options_.dir, ec)) {
    if (!options_.remove_parts) break;
    const std::string name = e.path().filename().string();
    if (name.size() > kPart.size() && name.front() == '.' && name.ends_with(kPart)) {
      fs::remove(e.path(), ec);
    }
  }
}

std::string Store::part_path(std::string_view id) const {
  return (fs::path(options_.dir) / fmt::format(".{}{}{}", id, kExt, kPart)).string();
}

std::vector<std::string> Store::commit(std::string_view id) {
  const fs::path final_path = fs::path(options_.dir) / fmt::format("{}{}", id, kExt);
  std::error_code ec;
  fs::rename(part_path(id), final_path, ec);
  if (ec) {
    discard(id);
    throw std::runtime_error(fmt::format("snapshot {}: moving it into place failed: {}",
                                         final_path.string(), ec.message()));
  }
  std::vector<Entry> entries = list();
  std::int64_t total = 0;
  for (const auto& e : entries) total += e.bytes;
  std::vector<std::string> removed;
  // The newest (the one just written) is always kept, even beyond the size bound alone.
  std::size_t i = 0;
  while (entries.size() - i > 1 && (static_cast<int>(entries.size() - i) > options_.max_files ||
                                    total > options_.max_bytes)) {
    fs::remove(entries[i].path, ec);
    total -= entries[i].bytes;
    removed.push_back(entries[i].id);
    ++i;
  }
  return removed;
}

void Store::discard(std::string_view id) noexcept {
  std::error_code ec;
  fs::remove(part_path(id), ec);
}

std::vector<Entry> Store::list() const {
  std::vector<Entry> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(options_.dir, ec)) {
    const std::string name = e.path().filename().string();
    if (!name.ends_with(kExt)) continue;
    const std::string id = name.substr(0, name.size() - kExt.size());
    if (!valid_id(id) || !e.is_regular_file(ec)) continue;
    const auto bytes = e.file_size(ec);
    out.push_back({id, e.path().string(), ec ? 0 : static_cast<std::int64_t>(bytes)});
  }
  std::sort(out.begin(), out.end(), [](const Entry& a, const Entry& b) { return a.id < b.id; });
  return out;
}

std::string Store::find(std::string_view id) const {
  if (!valid_id(id)) return {};
  const fs::path p = fs::path(options_.dir) / fmt::format("{}{}", id, kExt);
  std::error_code ec;
  return fs::is_regular_file(p, ec) ? p.string() : std::string();
}

}  // namespace gl::snapshot
