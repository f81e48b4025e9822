#include "rtt_stats.h"

#include <algorithm>
#include <cmath>

namespace handlift::client::internal {

RttWindow::RttWindow(size_t capacity)
    : rtt_ns_(std::max<size_t>(1, capacity)), server_ns_(std::max<size_t>(1, capacity)) {}

void RttWindow::Add(int64_t rtt_ns, int64_t server_ns) {
  rtt_ns_[next_] = rtt_ns;
  server_ns_[next_] = server_ns;
  next_ = (next_ + 1) % rtt_ns_.size();
  size_ = std::min(size_ + 1, rtt_ns_.size());
}

RttStats RttWindow::Snapshot() const {
  RttStats s;
  s.samples = size_;
  if (size_ == 0) return s;
  // The ring's first size_ slots hold the samples until it wraps, then all.
  std::vector<int64_t> v(rtt_ns_.begin(), rtt_ns_.begin() + static_cast<std::ptrdiff_t>(size_));
  std::sort(v.begin(), v.end());
  auto rank = [&](double p) {
    const auto k = static_cast<size_t>(std::ceil(p / 100.0 * static_cast<double>(v.size())));
    return 1e-3 * static_cast<double>(v[std::clamp<size_t>(k, 1, v.size()) - 1]);
  };
  s.p50_us = rank(50);
  s.p90_us = rank(90);
  s.p99_us = rank(99);
  s.max_us = 1e-3 * static_cast<double>(v.back());
  double sum = 0, server_sum = 0;
  for (size_t i = 0; i < size_; ++i) {
    sum += static_cast<double>(rtt_ns_[i]);
    server_sum += static_cast<double>(server_ns_[i]);
  }
  s.mean_us = 1e-3 * sum / static_cast<double>(size_);
  s.mean_server_us = 1e-3 * server_sum / static_cast<double>(size_);
  return s;
}

}  // namespace handlift::client::internal
