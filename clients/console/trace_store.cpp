#include "clients/console/trace_store.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace gl::console {

TraceStore::TraceStore(std::size_t capacity) : capacity_(capacity) {
  if (capacity == 0) throw std::invalid_argument("TraceStore: capacity must be at least 1");
}

bool TraceStore::append(const TraceSample& s) {
  if (buf_.empty()) buf_.resize(capacity_);
  bool cleared = false;
  if (size_ > 0 && s.t_s < at(size_ - 1).t_s) {
    clear();
    cleared = true;
  }
  buf_[head_] = s;
  head_ = (head_ + 1) % buf_.size();
  size_ = std::min(size_ + 1, buf_.size());
  return cleared;
}

void TraceStore::clear() noexcept {
  head_ = 0;
  size_ = 0;
}

const TraceSample& TraceStore::at(std::size_t i) const noexcept {
  return buf_[(head_ + buf_.size() - size_ + i) % buf_.size()];
}

std::optional<double> TraceStore::first_t() const noexcept {
  if (size_ == 0) return std::nullopt;
  return at(0).t_s;
}

std::optional<double> TraceStore::last_t() const noexcept {
  if (size_ == 0) return std::nullopt;
  return at(size_ - 1).t_s;
}

std::int64_t TraceStore::bucket_of(double t_s, double w_s) noexcept {
  return static_cast<std::int64_t>(std::floor(t_s / w_s));
}

std::size_t TraceStore::lower_bound(double t_s) const noexcept {
  std::size_t lo = 0, hi = size_;
  while (lo < hi) {
    const std::size_t mid = lo + (hi - lo) / 2;
    if (at(mid).t_s < t_s) {
      lo = mid + 1;
    } else {
      hi = mid;
    }
  }
  return lo;
}

void TraceStore::envelope(std::int64_t k0, std::int64_t k1, double w_s,
                          std::vector<Bucket>& out) const {
  if (size_ == 0 || k1 <= k0 || !(w_s > 0.0)) return;
  // Start a little before k0 * w: floor(t / w) decides membership, and t / w can round.
  std::size_t i = lower_bound(static_cast<double>(k0) * w_s - w_s);
  const std::size_t first = out.size();  // buckets before it are the caller's
  for (; i < size_; ++i) {
    const TraceSample& s = at(i);
    const std::int64_t k = bucket_of(s.t_s, w_s);
    if (k < k0) continue;
    if (k >= k1) break;
    if (out.size() == first || out.back().k != k) {
      out.push_back(
          Bucket{k, s.t_s, s.pdh_V, s.pdh_V, s.trans_V, s.trans_V, s.out_V, s.out_V, s.state});
      continue;
    }
    Bucket& b = out.back();
    b.pdh_min = std::min(b.pdh_min, s.pdh_V);
    b.pdh_max = std::max(b.pdh_max, s.pdh_V);
    b.trans_min = std::min(b.trans_min, s.trans_V);
    b.trans_max = std::max(b.trans_max, s.trans_V);
    b.out_min = std::min(b.out_min, s.out_V);
    b.out_max = std::max(b.out_max, s.out_V);
    b.state = s.state;
  }
}

}  // namespace gl::console
