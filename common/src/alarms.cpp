#include "landmarc/alarms.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>

#include "landmarc/algorithms/locator_algorithm.hpp"

namespace landmarc {

namespace {

constexpr std::array<std::string_view, kAlarmKindCount> kKindNames = {
    "reader_silent", "reference_tag_silent", "reference_tag_jump", "accuracy_bound",
    "tracking_tag_silent"};

double median(std::vector<double> v) { return percentile(std::move(v), 0.5); }

}  // namespace

std::string_view to_string(AlarmKind kind) { return kKindNames[static_cast<std::size_t>(kind)]; }

std::optional<AlarmKind> alarm_kind_from_string(std::string_view name) {
  for (std::size_t i = 0; i < kKindNames.size(); ++i)
    if (kKindNames[i] == name) return static_cast<AlarmKind>(i);
  return std::nullopt;
}

void validate(const AlarmThresholds& t) {
  auto positive = [](double v, const char* field) {
    if (!(std::isfinite(v) && v > 0))
      throw std::invalid_argument(fmt::format("{}: must be a positive number, got {}", field, v));
  };
  positive(t.reader_silent_s, "reader_silent_s");
  positive(t.reference_silent_s, "reference_silent_s");
  positive(t.tracking_silent_s, "tracking_silent_s");
  positive(t.jump_factor, "jump_factor");
  positive(t.accuracy_bound_m, "accuracy_bound_m");
  if (!(std::isfinite(t.signal_jump) && t.signal_jump >= 0))
    throw std::invalid_argument(
        fmt::format("signal_jump: must be zero (by signal) or more, got {}", t.signal_jump));
  if (!(std::isfinite(t.jump_margin_m) && t.jump_margin_m >= 0))
    throw std::invalid_argument(
        fmt::format("jump_margin_m: must be zero or more, got {}", t.jump_margin_m));
  if (t.jump_factor < 1.0)
    throw std::invalid_argument(
        fmt::format("jump_factor: must be at least 1, got {}", t.jump_factor));
  if (!(t.baseline_follow >= 0 && t.baseline_follow <= 1))
    throw std::invalid_argument(
        fmt::format("baseline_follow: must be within 0..1, got {}", t.baseline_follow));
  if (!(t.clear_ratio > 0 && t.clear_ratio <= 1))
    throw std::invalid_argument(
        fmt::format("clear_ratio: must be within (0, 1], got {}", t.clear_ratio));
  if (t.baseline_samples < 1) throw std::invalid_argument("baseline_samples: must be at least 1");
  if (t.raise_after < 1) throw std::invalid_argument("raise_after: must be at least 1");
  if (t.clear_after < 1) throw std::invalid_argument("clear_after: must be at least 1");
}

AlarmThresholds thresholds_for_interval(double report_interval_s) {
  AlarmThresholds t;
  if (std::isfinite(report_interval_s) && report_interval_s > 0) {
    t.reader_silent_s = kSilentIntervals * report_interval_s;
    t.reference_silent_s = kSilentIntervals * report_interval_s;
    t.tracking_silent_s = kSilentIntervals * report_interval_s;
  }
  return t;
}

AlarmEngine::AlarmEngine(const Site& site, AlarmThresholds thresholds)
    : site_(&site),
      thresholds_(thresholds),
      signal_jump_(thresholds.signal_jump > 0           ? thresholds.signal_jump
                   : site.signal == SignalKind::RssiDbm ? 3.0
                                                        : 1.5) {
  validate(thresholds_);
  for (const auto& r : site.readers) readers_.emplace(r.id, Silence{});
  for (const auto& r : site.reference_tags) {
    reference_silence_.emplace(r.id, Silence{});
    references_.emplace(r.id, Reference{});
  }
  tracking_.resize(site.tracking_tags.size());
}

void AlarmEngine::note_time(double t_s) {
  if (!std::isfinite(t_s)) return;
  if (!start_s_ || t_s < *start_s_) start_s_ = t_s;
}

void AlarmEngine::reader_heard(std::string_view reader_id, double t_s) {
  auto it = readers_.find(reader_id);
  if (it == readers_.end() || !std::isfinite(t_s)) return;
  note_time(t_s);
  auto& last = it->second.last_heard_s;
  if (!last || t_s > *last) last = t_s;
}

void AlarmEngine::tag_heard(std::string_view tag_id, double t_s) {
  if (!std::isfinite(t_s) || tag_id.empty()) return;
  note_time(t_s);
  std::optional<double>* last = nullptr;
  if (auto it = reference_silence_.find(tag_id); it != reference_silence_.end())
    last = &it->second.last_heard_s;
  else if (auto i = site_->tracking_index(tag_id))
    last = &tracking_[*i].last_heard_s;
  else
    last = &visitors_.try_emplace(std::string(tag_id)).first->second.last_heard_s;
  if (!*last || t_s > **last) *last = t_s;
}

void AlarmEngine::reference_sample(std::string_view reference_id, double loo_error_m,
                                   const Eigen::VectorXd& signal, double t_s) {
  auto it = references_.find(reference_id);
  if (it == references_.end() || !std::isfinite(loo_error_m) || !std::isfinite(t_s)) return;
  const bool has_signal = signal.size() == static_cast<Eigen::Index>(site_->reader_count()) &&
                          signal.size() > 0 && signal.allFinite();
  note_time(t_s);
  auto& ref = it->second;
  if (!ref.baseline) {
    ref.learning.push_back(loo_error_m);
    if (has_signal) ref.learning_signals.push_back(signal);
    if (ref.learning.size() >= thresholds_.baseline_samples) {
      ref.baseline = median(ref.learning);
      // A signal baseline only when every learning sample had a signal:
      // per reader, the mean of the values heard.
      if (ref.learning_signals.size() == ref.learning.size()) {
        const auto n = signal.size();
        ref.baseline_signal = Eigen::VectorXd::Constant(n, std::nan(""));
        for (Eigen::Index r = 0; r < n; ++r) {
          double sum = 0;
          int heard = 0;
          for (const auto& v : ref.learning_signals)
            if (v[r] != site_->missing_value) sum += v[r], ++heard;
          if (heard) ref.baseline_signal[r] = sum / heard;
        }
        double sq = 0;
        int terms = 0;
        for (const auto& v : ref.learning_signals)
          for (Eigen::Index r = 0; r < n; ++r)
            if (v[r] != site_->missing_value && std::isfinite(ref.baseline_signal[r])) {
              sq += (v[r] - ref.baseline_signal[r]) * (v[r] - ref.baseline_signal[r]);
              ++terms;
            }
        ref.signal_spread = terms ? std::sqrt(sq / terms) : 0.0;
      }
      ref.learning.clear();
      ref.learning_signals.clear();
    }
    return;
  }
  const double b = *ref.baseline;
  const double limit = std::max(thresholds_.jump_factor * b, b + thresholds_.jump_margin_m);
  const double clear_level = b + thresholds_.clear_ratio * (limit - b);
  // Signal shift over the readers that heard the tag now and while learning;
  // judged only when at least half of the readers can be compared.
  double sq = 0;
  Eigen::Index compared = 0;
  if (has_signal && ref.baseline_signal.size() == signal.size()) {
    for (Eigen::Index r = 0; r < signal.size(); ++r)
      if (signal[r] != site_->missing_value && std::isfinite(ref.baseline_signal[r])) {
        sq += (signal[r] - ref.baseline_signal[r]) * (signal[r] - ref.baseline_signal[r]);
        ++compared;
      }
  }
  const bool use_signal = compared > 0 && 2 * compared >= signal.size();
  const double shift = use_signal ? std::sqrt(sq / static_cast<double>(compared)) : 0.0;
  const double signal_limit = std::max(signal_jump_, 3.0 * ref.signal_spread);
  const bool error_bad = loo_error_m > limit, signal_bad = use_signal && shift > signal_limit;
  const bool good = loo_error_m <= clear_level &&
                    (!use_signal || shift <= thresholds_.clear_ratio * signal_limit);
  const std::string_view unit = site_->signal == SignalKind::RssiDbm ? "dB" : "levels";
  // The alarm reports the test that fired: the signal shift when it did.
  const bool report_signal = signal_bad && !error_bad;
  assess_value(AlarmKind::ReferenceTagJump, it->first, ref.value, error_bad || signal_bad, good,
               report_signal ? shift : loo_error_m, report_signal ? signal_limit : limit, t_s,
               fmt::format("reference tag {}: leave-one-out error {:.2f} m (baseline {:.2f} m, "
                           "limit {:.2f} m), signal {:.1f} {} from its usual vector (limit {:.1f}):"
                           " moved, broken or blocked?",
                           it->first, loo_error_m, b, limit, shift, unit, signal_limit));
  // Follow slow drift only while healthy, so a moved tag never becomes normal.
  if (!is_active(AlarmKind::ReferenceTagJump, it->first) && good) {
    const double a = thresholds_.baseline_follow;
    ref.baseline = (1 - a) * b + a * loo_error_m;
    if (use_signal)
      for (Eigen::Index r = 0; r < signal.size(); ++r)
        if (signal[r] != site_->missing_value && std::isfinite(ref.baseline_signal[r]))
          ref.baseline_signal[r] = (1 - a) * ref.baseline_signal[r] + a * signal[r];
  }
}

void AlarmEngine::accuracy(std::string_view scope, const ErrorStats& stats, double t_s) {
  if (scope.empty() || stats.count < thresholds_.accuracy_min_count || !std::isfinite(t_s) ||
      !std::isfinite(stats.p90_m))
    return;
  note_time(t_s);
  auto it = scopes_.try_emplace(std::string(scope)).first;
  const double limit = thresholds_.accuracy_bound_m;
  assess_value(AlarmKind::AccuracyBound, it->first, it->second, stats.p90_m > limit,
               stats.p90_m <= thresholds_.clear_ratio * limit, stats.p90_m, limit, t_s,
               fmt::format("accuracy of {}: p90 error {:.2f} m is worse than the bound {:.2f} m "
                           "({} errors)",
                           it->first, stats.p90_m, limit, stats.count));
}

void AlarmEngine::assess_value(AlarmKind kind, const std::string& subject, Value& state, bool bad,
                               bool good, double value, double limit, double t_s,
                               const std::string& what) {
  if (bad) {
    ++state.bad_run;
    state.good_run = 0;
  } else if (good) {
    ++state.good_run;
    state.bad_run = 0;
  } else {  // inside the hysteresis band: neither raises nor clears
    state.bad_run = 0;
    state.good_run = 0;
  }
  const bool active = is_active(kind, subject);
  if (!active && state.bad_run >= thresholds_.raise_after) {
    raise(kind, subject, value, limit, t_s, what);
  } else if (active && state.good_run >= thresholds_.clear_after) {
    clear(kind, subject, value, t_s);
  } else if (active) {
    alarms_[{kind, subject}].value = value;
  }
}

void AlarmEngine::check_silence(AlarmKind kind, const std::string& subject, const Silence& s,
                                double limit, double now_s) {
  const double since = s.last_heard_s.value_or(*start_s_);
  const double silent_for = std::max(0.0, now_s - since);
  const bool active = is_active(kind, subject);
  if (!active && silent_for > limit) {
    std::string_view what = kind == AlarmKind::ReaderSilent         ? "reader"
                            : kind == AlarmKind::ReferenceTagSilent ? "reference tag"
                                                                    : "tracking tag";
    raise(kind, subject, silent_for, limit, now_s,
          s.last_heard_s ? fmt::format("{} {} not heard for {:.1f} s (limit {:.1f} s)", what,
                                       subject, silent_for, limit)
                         : fmt::format("{} {} never heard in {:.1f} s (limit {:.1f} s)", what,
                                       subject, silent_for, limit));
  } else if (active && silent_for <= thresholds_.clear_ratio * limit) {
    clear(kind, subject, silent_for, now_s);
  } else if (active) {
    alarms_[{kind, subject}].value = silent_for;
  }
}

void AlarmEngine::check_tracking_silence(double now_s) {
  const double limit = thresholds_.tracking_silent_s;
  std::size_t silent = 0;
  // The longest silent, as (seconds, id), kept sorted: longest first, ties by site order.
  std::vector<std::pair<double, const std::string*>> longest;
  auto judge = [&](const std::string& id, TagSilence& s) {
    const double silent_for = std::max(0.0, now_s - s.last_heard_s.value_or(*start_s_));
    if (!s.silent && silent_for > limit) s.silent = true;
    if (s.silent && silent_for <= thresholds_.clear_ratio * limit) s.silent = false;
    if (!s.silent) return;
    ++silent;
    if (longest.size() == kSilentExamples && silent_for <= longest.back().first) return;
    auto at = std::upper_bound(longest.begin(), longest.end(), silent_for,
                               [](double v, const auto& e) { return v > e.first; });
    longest.insert(at, {silent_for, &id});
    if (longest.size() > kSilentExamples) longest.pop_back();
  };
  for (std::size_t i = 0; i < tracking_.size(); ++i)
    judge(site_->tracking_tags[i].id, tracking_[i]);
  for (auto& [id, s] : visitors_) judge(id, s);

  const std::string subject(kSilentTrackingSubject);
  const bool active = is_active(AlarmKind::TrackingTagSilent, subject);
  if (silent == 0) {
    if (active) {
      alarms_[{AlarmKind::TrackingTagSilent, subject}].examples.clear();
      clear(AlarmKind::TrackingTagSilent, subject, 0, now_s);
    }
    return;
  }
  std::vector<std::string> examples;
  std::string names;
  for (const auto& [_, id] : longest) {
    examples.push_back(*id);
    names += (names.empty() ? "" : ", ") + *id;
  }
  const auto count = static_cast<double>(silent);
  std::string message = fmt::format(
      "{} tracking tag{} not heard for more than {:.1f} s (longest silent {:.1f} s): {}{}", silent,
      silent == 1 ? "" : "s", limit, longest.front().first, names,
      silent > longest.size() ? fmt::format(" and {} more", silent - longest.size()) : "");
  if (!active) {
    raise(AlarmKind::TrackingTagSilent, subject, count, limit, now_s, std::move(message));
    alarms_[{AlarmKind::TrackingTagSilent, subject}].examples = examples;
    transitions_.back().examples = std::move(examples);
    return;
  }
  auto& a = alarms_[{AlarmKind::TrackingTagSilent, subject}];
  const bool changed = a.value != count || a.examples != examples;
  a.value = count;
  a.message = std::move(message);
  a.examples = std::move(examples);
  if (changed) {
    transitions_.push_back(a);
    transitions_.back().update = true;
  }
}

std::vector<Alarm> AlarmEngine::evaluate(double now_s) {
  if (std::isfinite(now_s)) {
    note_time(now_s);
    for (const auto& [id, s] : readers_)
      check_silence(AlarmKind::ReaderSilent, id, s, thresholds_.reader_silent_s, now_s);
    for (const auto& [id, s] : reference_silence_)
      check_silence(AlarmKind::ReferenceTagSilent, id, s, thresholds_.reference_silent_s, now_s);
    check_tracking_silence(now_s);
  }
  std::vector<Alarm> out;
  out.swap(transitions_);
  return out;
}

bool AlarmEngine::is_active(AlarmKind kind, const std::string& subject) const {
  auto it = alarms_.find({kind, subject});
  return it != alarms_.end() && it->second.active;
}

void AlarmEngine::raise(AlarmKind kind, const std::string& subject, double value, double limit,
                        double t_s, std::string message) {
  auto& a = alarms_[{kind, subject}];
  a.kind = kind;
  a.subject = subject;
  a.active = true;
  a.raised_s = t_s;
  a.cleared_s.reset();
  a.value = value;
  a.limit = limit;
  a.message = std::move(message);
  transitions_.push_back(a);
}

void AlarmEngine::clear(AlarmKind kind, const std::string& subject, double value, double t_s) {
  auto& a = alarms_[{kind, subject}];
  a.active = false;
  a.cleared_s = t_s;
  a.value = value;
  transitions_.push_back(a);
}

std::vector<Alarm> AlarmEngine::active() const {
  std::vector<Alarm> out;
  for (const auto& [_, a] : alarms_)
    if (a.active) out.push_back(a);
  return out;
}

std::vector<Alarm> AlarmEngine::all() const {
  std::vector<Alarm> out;
  for (const auto& [_, a] : alarms_) out.push_back(a);
  std::stable_sort(out.begin(), out.end(), [](const Alarm& x, const Alarm& y) {
    if (x.active != y.active) return x.active;
    return x.raised_s > y.raised_s;
  });
  return out;
}

std::optional<double> AlarmEngine::baseline(std::string_view reference_id) const {
  auto it = references_.find(reference_id);
  if (it == references_.end()) return std::nullopt;
  return it->second.baseline;
}

std::vector<ReferenceLooError> leave_one_out_errors(const CalibrationTable& table, const Site& site,
                                                    int k) {
  const auto algorithm = algorithms::make_locator("landmarc", {k, &site, nullptr});
  return leave_one_out_errors(table, *algorithm);
}

std::vector<ReferenceLooError> leave_one_out_errors(const CalibrationTable& table,
                                                    const algorithms::Locator& algorithm) {
  std::vector<ReferenceLooError> out;
  for (const auto& e : algorithms::leave_one_out_errors(algorithm, table.candidates()))
    out.push_back({e.reference, e.error_m, e.fix.location.position});
  return out;
}

}  // namespace landmarc
