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
    const auto lo = [](float extreme, float mean) { return std::isnan(extreme) ? mean : extreme; };
    const float p0 = lo(s.pdh_min, s.pdh_V), p1 = lo(s.pdh_max, s.pdh_V);
    const float t0 = lo(s.trans_min, s.trans_V), t1 = lo(s.trans_max, s.trans_V);
    const float o0 = lo(s.out_min, s.out_V), o1 = lo(s.out_max, s.out_V);
    if (out.size() == first || out.back().k != k) {
      out.push_back(Bucket{k, s.t_s, p0, p1, t0, t1, o0, o1, s.state});
      continue;
    }
    Bucket& b = out.back();
    b.pdh_min = std::min(b.pdh_min, p0);
    b.pdh_max = std::max(b.pdh_max, p1);
    b.trans_min = std::min(b.trans_min, t0);
    b.trans_max = std::max(b.trans_max, t1);
    b.out_min = std::min(b.out_min, o0);
    b.out_max = std::max(b.out_max, o1);
    b.state = s.state;
  }
}

}  // namespace gl::console
