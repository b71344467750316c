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
  if (it == open_.end()) {
    Cells cells;
    if (!spare_.empty()) {
      cells = std::move(spare_.back());
      spare_.pop_back();
    }
    it = open_.emplace(j, std::move(cells)).first;
  }
  it->second.add(tag, reader, value, readers_);
  return true;
}

void TumblingWindows::Cells::add(std::uint32_t tag, std::uint32_t reader, double value,
                                 std::size_t readers) {
  if (tag >= slot_of_.size()) slot_of_.resize(std::max<std::size_t>(tag + 1, slot_of_.size() * 2));
  auto& slot = slot_of_[tag];
  if (slot == 0) {
    tags_.push_back(tag);
    slot = static_cast<std::uint32_t>(tags_.size());
    cells_.resize(cells_.size() + readers);
  }
  Cell& c = cells_[(slot - 1) * readers + reader];
  c.sum += value;
  ++c.count;
}

WindowSignals TumblingWindows::Cells::take(std::int64_t index, double start_s, std::size_t readers,
                                           double missing) {
  WindowSignals w;
  w.index = index;
  w.start_s = start_s;
  w.tags = tags_;
  std::sort(w.tags.begin(), w.tags.end());
  w.vectors.resize(static_cast<Eigen::Index>(readers), static_cast<Eigen::Index>(w.tags.size()));
  for (std::size_t c = 0; c < w.tags.size(); ++c) {
    const Cell* cell = &cells_[(slot_of_[w.tags[c]] - 1) * readers];
    double* out = w.vectors.col(static_cast<Eigen::Index>(c)).data();
    for (std::size_t r = 0; r < readers; ++r)
      out[r] = cell[r].count ? cell[r].sum / cell[r].count : missing;
  }
  for (auto t : tags_) slot_of_[t] = 0;
  tags_.clear();
  cells_.clear();
  return w;
}

std::vector<WindowSignals> TumblingWindows::close(bool everything) {
  std::vector<WindowSignals> out;
  const double mark = watermark();
  while (!open_.empty()) {
    auto it = open_.begin();
    const std::int64_t j = it->first;
    if (!everything && static_cast<double>(j + 1) * window_ > mark) break;
    out.push_back(it->second.take(j, static_cast<double>(j) * window_, readers_, missing_));
    if (spare_.size() < 2) spare_.push_back(std::move(it->second));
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
