#include "landmarc/aggregator/windows.hpp"

#include <algorithm>
#include <cmath>

namespace landmarc::aggregator {

TumblingWindows::TumblingWindows(std::size_t reader_count, double missing_value, double window_s,
                                 double grace_s)
    : readers_(reader_count), missing_(missing_value), window_(window_s), grace_(grace_s) {}

bool TumblingWindows::add(std::uint32_t tag, std::uint32_t reader, double value, double time_s) {
  // The same window numbering as the offline path (window_signals).
  const auto index = window_index(time_s, window_);
  if (!index) {
    ++out_of_range_;
    return false;
  }
  const std::int64_t j = *index;
  if (any_closed_ && j <= last_closed_) {
    ++late_;
    return false;
  }
  newest_ = std::max(newest_, time_s);
  auto it = open_.find(j);
  if (it == open_.end()) it = open_.emplace(j, SignalAccumulator(readers_, missing_)).first;
  it->second.add(tag, reader, value);
  return true;
}

std::vector<WindowSignals> TumblingWindows::close(bool everything) {
  std::vector<WindowSignals> out;
  const double mark = watermark();
  while (!open_.empty()) {
    auto it = open_.begin();
    const std::int64_t j = it->first;
    if (!everything && static_cast<double>(j + 1) * window_ > mark) break;
    out.push_back(it->second.take(j, static_cast<double>(j) * window_));
    open_.erase(it);
    any_closed_ = true;
    last_closed_ = j;
  }
  return out;
}

SlidingWindows::SlidingWindows(std::size_t reader_count, double missing_value, double window_s)
    : readers_(reader_count), missing_(missing_value), window_(window_s) {}

void SlidingWindows::add(std::uint32_t tag, std::uint32_t reader, double value, double time_s) {
  newest_ = std::max(newest_, time_s);
  auto& cells = cells_[tag];
  if (cells.empty()) cells.resize(readers_);
  auto& c = cells[reader];
  // Readings usually arrive in time order; an older one is inserted in place.
  if (c.readings.empty() || c.readings.back().first <= time_s) {
    c.readings.emplace_back(time_s, value);
  } else {
    auto pos = std::upper_bound(c.readings.begin(), c.readings.end(), time_s,
                                [](double t, const auto& r) { return t < r.first; });
    c.readings.insert(pos, {time_s, value});
  }
  c.sum += value;
}

bool SlidingWindows::vector(std::uint32_t tag, Eigen::Ref<Eigen::VectorXd> out, double* newest_s) {
  auto it = cells_.find(tag);
  if (it == cells_.end()) return false;
  const double oldest_kept = newest_ - window_;
  bool any = false;
  double newest = -1e300;
  for (std::size_t r = 0; r < readers_; ++r) {
    auto& c = it->second[r];
    while (!c.readings.empty() && c.readings.front().first <= oldest_kept) {
      c.sum -= c.readings.front().second;
      c.readings.pop_front();
    }
    if (c.readings.empty()) {
      c.sum = 0;  // no drift carried into the next burst
      out[static_cast<Eigen::Index>(r)] = missing_;
      continue;
    }
    any = true;
    newest = std::max(newest, c.readings.back().first);
    out[static_cast<Eigen::Index>(r)] = c.sum / static_cast<double>(c.readings.size());
  }
  if (newest_s) *newest_s = newest;
  return any;
}

}  // namespace landmarc::aggregator
