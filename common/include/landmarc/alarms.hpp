#pragma once
// Operator alarms of the accuracy monitor, free of DDS so that they can be
// tested with synthetic or simulated inputs:
//   - a reader not heard for longer than a threshold;
//   - a reference tag not heard for longer than a threshold (broken, flat battery);
//   - a reference tag that jumps against its own learnt baseline (moved,
//     broken or blocked: the paper's partition case, 5.4), seen in its
//     leave-one-out error or in the signal vector the readers report for it;
//   - overall accuracy (p90 of the error) worse than a configured bound;
//   - tracking tags not heard for longer than a threshold: one alarm for all
//     of them (subject kSilentTrackingSubject), its value the number of
//     silent tags and its examples the longest silent, so that a site of
//     100,000 tags going quiet costs one alarm, not 100,000.
// Each alarm is raised once when its cause appears and cleared once when the
// cause has gone, with hysteresis so that a value hovering at the limit does
// not flap. Time is the site's event time in seconds, supplied by the caller.

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <tuple>
#include <vector>

#include "landmarc/evaluation.hpp"
#include "landmarc/signals.hpp"
#include "landmarc/site.hpp"

namespace landmarc {

namespace algorithms {
class Locator;
}

enum class AlarmKind {
  ReaderSilent,
  ReferenceTagSilent,
  ReferenceTagJump,
  AccuracyBound,
  TrackingTagSilent,
};
inline constexpr std::size_t kAlarmKindCount = 5;

// Stable names used on DDS, in the JSON API and in metrics labels.
std::string_view to_string(AlarmKind kind);
std::optional<AlarmKind> alarm_kind_from_string(std::string_view name);

struct AlarmThresholds {
  double reader_silent_s = 60.0;
  double reference_silent_s = 120.0;
  double tracking_silent_s = 60.0;

  // Reference tag jump. The first `baseline_samples` samples of a reference
  // tag give its baseline: b, the median of its leave-one-out errors, and
  // its mean signal vector. Afterwards a sample is a jump when its error is
  // above max(jump_factor * b, b + jump_margin_m), or when its signal vector
  // is more than signal_jump (RMS over the readers) away from the baseline
  // one (or 3 times the scatter seen while learning, if larger). Readers
  // that did not hear the tag (missing_value) are left out of the signal test:
  // a silent reader has its own alarm. The signal test matters where
  // multipath makes leave-one-out errors large anyway: a moved or shadowed
  // tag then changes its fingerprint far more than its error.
  std::size_t baseline_samples = 5;
  double jump_factor = 2.0;
  double jump_margin_m = 0.75;
  // In the site's signal unit; 0 = by the site's signal: 3 dB for RSSI_DBM,
  // 1.5 levels for POWER_LEVEL.
  double signal_jump = 0;
  // While healthy the baseline follows slow drift (exponential average).
  double baseline_follow = 0.05;

  // Overall accuracy: p90 of the error above this bound, once at least
  // `accuracy_min_count` errors make up the figure.
  double accuracy_bound_m = 3.0;
  std::size_t accuracy_min_count = 8;

  // Hysteresis. A value alarm is raised after `raise_after` consecutive bad
  // samples and cleared after `clear_after` consecutive samples below the
  // clear level: clear_ratio of the way from the healthy level to the limit
  // (for silence and accuracy, clear_ratio * limit).
  int raise_after = 2;
  int clear_after = 2;
  double clear_ratio = 0.8;
};

// Throws std::invalid_argument naming the field when a threshold is unusable.
void validate(const AlarmThresholds& thresholds);

// Defaults with the silence limits scaled to how often detections arrive:
// report_interval_s is the locator's window (for power-level readers at least
// one scan cycle). Silent = not heard for kSilentIntervals intervals.
inline constexpr double kSilentIntervals = 3.0;
AlarmThresholds thresholds_for_interval(double report_interval_s);

// The subject of the one tracking_tag_silent alarm, and how many of the
// silent tags it names (longest silent first).
inline constexpr std::string_view kSilentTrackingSubject = "tracking tags";
inline constexpr std::size_t kSilentExamples = 10;

struct Alarm {
  AlarmKind kind = AlarmKind::ReaderSilent;
  std::string subject;  // reader id, tag id, or accuracy scope
  bool active = false;
  double raised_s = 0;                // site time when raised
  std::optional<double> cleared_s;    // site time when cleared (inactive alarms)
  double value = 0;                   // seconds silent or metres of error when last assessed
  double limit = 0;                   // the threshold that was crossed
  std::string message;                // one line for operators
  std::vector<std::string> examples;  // tracking_tag_silent: the longest silent tags
  bool update = false;  // in evaluate(): an active alarm whose value changed, not a new raise
};

class AlarmEngine {
 public:
  AlarmEngine(const Site& site, AlarmThresholds thresholds = {});

  const AlarmThresholds& thresholds() const { return thresholds_; }

  // Inputs. Ids that the site does not know are ignored for readers and
  // reference tags; unknown tags are taken as tracking tags once heard.
  void reader_heard(std::string_view reader_id, double t_s);
  void tag_heard(std::string_view tag_id, double t_s);
  // One leave-one-out sample of a reference tag: its error and, optionally,
  // its current signal vector (readers in site order; empty = not known).
  void reference_sample(std::string_view reference_id, double loo_error_m,
                        const Eigen::VectorXd& signal, double t_s);
  void reference_error(std::string_view reference_id, double loo_error_m, double t_s) {
    reference_sample(reference_id, loo_error_m, Eigen::VectorXd(), t_s);
  }
  void accuracy(std::string_view scope, const ErrorStats& stats, double t_s);

  // Checks the silence alarms at site time now_s and returns every alarm
  // that changed state since the previous call (raised or cleared), in the
  // order it happened.
  std::vector<Alarm> evaluate(double now_s);

  std::vector<Alarm> active() const;
  // Every alarm raised so far, in its latest state, active ones first.
  std::vector<Alarm> all() const;
  // Learnt baseline of a reference tag's leave-one-out error; nullopt while learning.
  std::optional<double> baseline(std::string_view reference_id) const;

 private:
  struct Silence {
    std::optional<double> last_heard_s;
  };
  // A tracking tag's own silence, with its hysteresis state.
  struct TagSilence {
    std::optional<double> last_heard_s;
    bool silent = false;
  };
  struct Value {
    int bad_run = 0;
    int good_run = 0;
  };
  struct Reference {
    std::vector<double> learning;
    std::vector<Eigen::VectorXd> learning_signals;
    std::optional<double> baseline;
    Eigen::VectorXd baseline_signal;  // per reader; NaN where never heard; empty: no signals
    double signal_spread = 0;         // RMS scatter of the learning samples about it
    Value value;
  };
  using Key = std::tuple<AlarmKind, std::string>;

  void note_time(double t_s);
  void check_silence(AlarmKind kind, const std::string& subject, const Silence& s, double limit,
                     double now_s);
  void check_tracking_silence(double now_s);
  // Feeds one sample into a value alarm: bad counts towards raising, good
  // towards clearing, neither resets both runs. Records transitions.
  void assess_value(AlarmKind kind, const std::string& subject, Value& state, bool bad, bool good,
                    double value, double limit, double t_s, const std::string& what);
  bool is_active(AlarmKind kind, const std::string& subject) const;
  void raise(AlarmKind kind, const std::string& subject, double value, double limit, double t_s,
             std::string message);
  void clear(AlarmKind kind, const std::string& subject, double value, double t_s);

  const Site* site_;
  AlarmThresholds thresholds_;
  double signal_jump_;  // resolved for the site's signal
  std::optional<double> start_s_;
  std::map<std::string, Silence, std::less<>> readers_;
  std::map<std::string, Silence, std::less<>> reference_silence_;
  std::vector<TagSilence> tracking_;  // by site index: no copy of the site's ids
  std::map<std::string, TagSilence, std::less<>> visitors_;  // tags the site does not list
  std::map<std::string, Reference, std::less<>> references_;
  std::map<std::string, Value, std::less<>> scopes_;
  std::map<Key, Alarm> alarms_;
  std::vector<Alarm> transitions_;
};

// Leave-one-out error of every heard reference tag: the tag is located from
// the other candidates as if it were a tracking tag, and the distance to its
// known position is its error. The calibration table's latest vectors are used,
// through the algorithm seam (algorithms::leave_one_out_errors): exact
// LANDMARC with k neighbours, or any algorithm.
struct ReferenceLooError {
  std::uint32_t reference = 0;  // site index
  double error_m = 0;
  Vec3 estimate = Vec3::Zero();  // where the others place it
};
std::vector<ReferenceLooError> leave_one_out_errors(const CalibrationTable& table, const Site& site,
                                                    int k);
std::vector<ReferenceLooError> leave_one_out_errors(const CalibrationTable& table,
                                                    const algorithms::Locator& algorithm);

}  // namespace landmarc
