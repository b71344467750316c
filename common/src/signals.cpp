#include "landmarc/signals.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>

#include "landmarc/huge_pages.hpp"

namespace landmarc {

void SignalAccumulator::reserve(std::size_t tag_limit) {
  slot_of_.resize(std::max(slot_of_.size(), tag_limit), kUnheard);
  heard_.reserve(tag_limit);
  sums_.reserve(tag_limit * readers_);
  counts_.reserve(tag_limit * readers_);
  advise_huge_pages(sums_.data(), sums_.capacity() * sizeof(double));
  advise_huge_pages(counts_.data(), counts_.capacity() * sizeof(std::uint32_t));
}

std::uint32_t SignalAccumulator::open_slot(std::uint32_t tag) {
  const auto slot = static_cast<std::uint32_t>(heard_.size());
  heard_.push_back(tag);
  sums_.resize(sums_.size() + readers_, 0.0);
  counts_.resize(counts_.size() + readers_, 0);
  return slot;
}

WindowSignals SignalAccumulator::take(std::int64_t index, double start_s) {
  WindowSignals w;
  w.index = index;
  w.start_s = start_s;
  w.tags = heard_;
  // Tags mostly arrive in index order already (files list them in site order).
  if (!std::is_sorted(w.tags.begin(), w.tags.end())) std::sort(w.tags.begin(), w.tags.end());
  w.vectors.resize(static_cast<Eigen::Index>(readers_), static_cast<Eigen::Index>(w.tags.size()));
  advise_huge_pages(w.vectors.data(), static_cast<std::size_t>(w.vectors.size()) * sizeof(double));
  double* column = w.vectors.data();
  for (const auto tag : w.tags) {
    const std::size_t first = std::size_t{slot_of_[tag]} * readers_;
    for (std::size_t r = 0; r < readers_; ++r) {
      const std::uint32_t count = counts_[first + r];
      column[r] = count ? sums_[first + r] / count : missing_;
    }
    column += readers_;
    slot_of_[tag] = kUnheard;
  }
  heard_.clear();
  sums_.clear();
  counts_.clear();
  return w;
}

std::optional<std::int64_t> window_index(double time_s, double window_s) {
  const double j = std::floor(time_s / window_s);
  // The comparison is false for NaN, so NaN is rejected as well.
  if (!(std::fabs(j) <= static_cast<double>(kMaxWindowIndex))) return std::nullopt;
  return static_cast<std::int64_t>(j);
}

std::vector<WindowSignals> window_signals(std::span<const Reading> readings,
                                          std::size_t reader_count, double missing_value,
                                          std::optional<double> window_s,
                                          std::size_t* out_of_range) {
  std::vector<WindowSignals> out;
  if (out_of_range) *out_of_range = 0;
  if (readings.empty()) return out;
  // Every tag index of the file, so that the accumulator never regrows.
  std::uint32_t tag_limit = 0;
  for (const auto& r : readings) tag_limit = std::max(tag_limit, r.tag + 1);
  SignalAccumulator acc(reader_count, missing_value);
  acc.reserve(tag_limit);
  if (!window_s) {
    double earliest = readings.front().time_s;
    for (const auto& r : readings) {
      acc.add(r.tag, r.reader, r.value);
      earliest = std::min(earliest, r.time_s);
    }
    out.push_back(acc.take(0, earliest));
    return out;
  }
  const double w = *window_s;
  std::size_t rejected = 0;
  // Files mostly come in time order: then each window is a run of rows and
  // is summed as it is read, without bucketing.
  bool in_order = true;
  std::int64_t last = std::numeric_limits<std::int64_t>::min();
  for (const auto& r : readings) {
    if (const auto j = window_index(r.time_s, w)) {
      in_order = in_order && *j >= last;
      last = *j;
    } else {
      ++rejected;
    }
  }
  if (out_of_range) *out_of_range = rejected;
  if (in_order) {
    std::optional<std::int64_t> current;
    for (const auto& r : readings) {
      const auto j = window_index(r.time_s, w);
      if (!j) continue;
      if (current && *j != *current)
        out.push_back(acc.take(*current, static_cast<double>(*current) * w));
      current = j;
      acc.add(r.tag, r.reader, r.value);
    }
    if (current) out.push_back(acc.take(*current, static_cast<double>(*current) * w));
    return out;
  }
  // Otherwise bucket reading indices by window number.
  std::map<std::int64_t, std::vector<std::size_t>> buckets;
  for (std::size_t i = 0; i < readings.size(); ++i)
    if (const auto j = window_index(readings[i].time_s, w)) buckets[*j].push_back(i);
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
