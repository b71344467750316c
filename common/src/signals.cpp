#include "landmarc/signals.hpp"

#include <algorithm>
#include <cmath>
#include <map>

namespace landmarc {

void SignalAccumulator::add(std::uint32_t tag, std::uint32_t reader, double value) {
  auto [it, inserted] = slots_.try_emplace(tag, cells_.size());
  if (inserted) cells_.resize(cells_.size() + readers_);
  Cell& c = cells_[it->second + reader];
  c.sum += value;
  ++c.count;
}

WindowSignals SignalAccumulator::take(std::int64_t index, double start_s) {
  WindowSignals w;
  w.index = index;
  w.start_s = start_s;
  w.tags.reserve(slots_.size());
  for (const auto& [tag, slot] : slots_) w.tags.push_back(tag);
  std::sort(w.tags.begin(), w.tags.end());
  w.vectors.resize(static_cast<Eigen::Index>(readers_), static_cast<Eigen::Index>(w.tags.size()));
  for (std::size_t c = 0; c < w.tags.size(); ++c) {
    const std::size_t slot = slots_[w.tags[c]];
    for (std::size_t r = 0; r < readers_; ++r) {
      const Cell& cell = cells_[slot + r];
      w.vectors(static_cast<Eigen::Index>(r), static_cast<Eigen::Index>(c)) =
          cell.count ? cell.sum / cell.count : missing_;
    }
  }
  slots_.clear();
  cells_.clear();
  return w;
}

std::optional<std::int64_t> window_index(double time_s, double window_s) {
  const double j = std::floor(time_s / window_s);
  // The comparison is false for NaN, so NaN is rejected as well.
  if (!(std::fabs(j) <= static_cast<double>(kMaxWindowIndex))) return std::nullopt;
  return static_cast<std::int64_t>(j);
}

std::vector<WindowSignals> window_signals(const std::vector<Reading>& readings,
                                          std::size_t reader_count, double missing_value,
                                          std::optional<double> window_s,
                                          std::size_t* out_of_range) {
  std::vector<WindowSignals> out;
  if (out_of_range) *out_of_range = 0;
  if (readings.empty()) return out;
  if (!window_s) {
    SignalAccumulator acc(reader_count, missing_value);
    double earliest = readings.front().time_s;
    for (const auto& r : readings) {
      acc.add(r.tag, r.reader, r.value);
      earliest = std::min(earliest, r.time_s);
    }
    out.push_back(acc.take(0, earliest));
    return out;
  }
  const double w = *window_s;
  // Bucket reading indices by window number; readings need not be sorted.
  std::map<std::int64_t, std::vector<std::size_t>> buckets;
  std::size_t rejected = 0;
  for (std::size_t i = 0; i < readings.size(); ++i) {
    if (const auto j = window_index(readings[i].time_s, w))
      buckets[*j].push_back(i);
    else
      ++rejected;
  }
  if (out_of_range) *out_of_range = rejected;
  SignalAccumulator acc(reader_count, missing_value);
  for (const auto& [j, rows] : buckets) {
    for (auto i : rows) acc.add(readings[i].tag, readings[i].reader, readings[i].value);
    out.push_back(acc.take(j, static_cast<double>(j) * w));
  }
  return out;
}

CalibrationTable::CalibrationTable(const Site& site)
    : site_(&site),
      vectors_(Eigen::MatrixXd::Constant(static_cast<Eigen::Index>(site.reader_count()),
                                         static_cast<Eigen::Index>(site.reference_tags.size()),
                                         site.missing_value)),
      heard_(site.reference_tags.size(), false) {}

std::size_t CalibrationTable::update(const WindowSignals& window) {
  std::size_t changed = 0;
  for (std::size_t c = 0; c < window.tags.size(); ++c) {
    const auto tag = window.tags[c];
    if (tag >= heard_.size()) break;  // tags are ascending: the rest are tracking tags
    set(tag, window.vectors.col(static_cast<Eigen::Index>(c)));
    ++changed;
  }
  return changed;
}

void CalibrationTable::set(std::uint32_t reference, const Eigen::Ref<const Eigen::VectorXd>& v) {
  vectors_.col(reference) = v;
  heard_[reference] = true;
}

std::size_t CalibrationTable::heard_count() const {
  return static_cast<std::size_t>(std::count(heard_.begin(), heard_.end(), true));
}

ReferenceSet CalibrationTable::candidates(std::optional<std::uint32_t> exclude) const {
  ReferenceSet set;
  for (std::uint32_t j = 0; j < heard_.size(); ++j)
    if (heard_[j] && j != exclude) set.site_index.push_back(j);
  const auto m = static_cast<Eigen::Index>(set.site_index.size());
  set.signals.resize(m, vectors_.rows());
  set.positions.resize(m, 3);
  for (Eigen::Index row = 0; row < m; ++row) {
    const auto j = set.site_index[static_cast<std::size_t>(row)];
    set.signals.row(row) = vectors_.col(j).transpose();
    set.positions.row(row) = site_->reference_tags[j].position->transpose();
  }
  return set;
}

}  // namespace landmarc
