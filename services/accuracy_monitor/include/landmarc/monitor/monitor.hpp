#pragma once
// The accuracy monitor: error of every estimate against ground truth
// (CONTRACT 6) and leave-one-out over the reference tags, published as
// AccuracyReport per scope ("all", each tag, "reference-loo").

#include <array>
#include <atomic>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <unordered_map>

#include "landmarc.h"
#include "landmarc/algorithms/locator_algorithm.hpp"
#include "landmarc/csv.hpp"
#include "landmarc/dds/health.hpp"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/dds/service_host.hpp"
#include "landmarc/evaluation.hpp"
#include "landmarc/locator.hpp"
#include "landmarc/observability/accuracy_observer.hpp"
#include "landmarc/site.hpp"
#include "landmarcPubSubTypes.h"
#include "landmarc_alarmsPubSubTypes.h"
#include "landmarc_internalPubSubTypes.h"

namespace landmarc::monitor {

struct MonitorOptions {
  std::optional<double> window_s;  // the estimates' window (tumbling); absent: latest truth
  std::string truth;               // truth CSV instead of site positions / truth topic
  double report_period_s = 1;
  double summary_period_s = 10;
  std::size_t max_errors = 1'000'000;  // "all"; older errors are forgotten beyond it
  // Per tag: a site of 100,000 tags keeps 100,000 of these, so each holds
  // the tag's recent errors only (its figures are over them).
  std::size_t max_tag_errors = 32;
  int k = 0;
  std::string algorithm;  // judged by leave-one-out; empty: the site's locator.algorithm
  std::string state;      // state file: restored at start, saved before each report
  // Participant lease: how long a paused or dead monitor holds up the
  // gateways' reliable detections before they drop it.
  double lease_s = 5;
  obs::ObserverOptions observe;  // alarms, dashboard, /metrics, /healthz
};

void add_monitor_options(CLI::App& app, MonitorOptions& options);

// Truth from the topic is kept for this long behind each tag's newest row:
// the later of 4 windows and 60 s, far more than an estimate's lag.
inline constexpr double kTruthHorizonWindows = 4;
inline constexpr double kTruthHorizonMinS = 60;

struct MonitorCounters {
  std::atomic<std::uint64_t> estimates_in{0};
  std::atomic<std::uint64_t> duplicates{0};
  std::atomic<std::uint64_t> without_truth{0};
  std::atomic<std::uint64_t> bad_values{0};  // no tag id, or a coordinate not finite
  std::atomic<std::uint64_t> reports_out{0};
  std::atomic<std::uint64_t> snapshots_in{0};
};

class Monitor {
 public:
  Monitor(const dds::CommonOptions& common, const MonitorOptions& options, Site site);
  ~Monitor();
  int run(dds::StopSource& stop);
  const MonitorCounters& counters() const { return counters_; }

 private:
  void on_estimate(const LocationEstimate& e);
  void on_snapshot(const bus::CalibrationSnapshot& s);
  void on_truth(const bus::TruthPosition& t);
  void publish_reports();
  void restore_state();
  void save_state();
  void log_summary();
  // Alarms, dashboard and metrics (docs/observability.md).
  void observe_tick();
  void publish_alarm(const landmarc::Alarm& alarm);
  obs::Health health() const;

  struct Scope {
    std::vector<double> errors;  // ring buffer once the scope's cap is reached
    std::size_t next = 0;
    std::uint64_t stamp_ns = 0;
    bool changed = false;
    void add(double e, std::size_t cap, std::uint64_t stamp);
  };

  // The stamps of a tag's estimates counted last: an estimate already among
  // them is a duplicate (DDS delivers the newest ones again after a rematch),
  // and so is one older than all of them once they are full (a window that
  // long overdue is a redelivery, never new). A fixed size per tag, so the
  // monitor's memory does not grow with the estimates it has seen.
  struct CountedStamps {
    static constexpr std::size_t kKept = 4;
    std::array<std::uint64_t, kKept> stamps{};
    std::uint8_t size = 0, next = 0;
    bool counted(std::uint64_t stamp) const;
    void add(std::uint64_t stamp);
    std::uint64_t newest() const;
  };
  // Truth at the estimate's window: the truth file or topic, else the
  // site's position of the tracking tag (looked up, not copied).
  std::optional<Vec3> truth_at(const std::string& tag, double t0) const;
  // Errors kept in the scope `name`: --max-tag-errors for a tag's own.
  std::size_t cap_of(const std::string& name) const;

  dds::CommonOptions common_;
  MonitorOptions options_;
  // One copy of the site, shared with the alarm engine and the dashboard.
  std::shared_ptr<const Site> shared_site_;
  const Site& site_;
  int k_;
  std::unique_ptr<algorithms::Locator> loo_algorithm_;  // judged by leave-one-out
  TruthFile truth_;                                     // from --truth or the truth topic
  bool truth_from_topic_ = false;
  // "all", "reference-loo", and tags the site does not list; a tracking
  // tag's own scope is in tag_scopes_, by its site index (100,000 tags:
  // no string key, map node or hash bucket apiece).
  std::map<std::string, Scope> scopes_;
  std::vector<Scope> tag_scopes_;
  Scope& tag_scope(const std::string& tag);
  struct LatestCalibration {
    Eigen::MatrixXd theta;             // readers x heard
    std::vector<std::uint32_t> heard;  // site index of each column
    double time_s = 0;
    std::uint64_t epoch = 0;
    bool matches_site = false;  // readers and reference ids as the site has them
  };
  std::optional<LatestCalibration> latest_calibration_;
  bool loo_due_ = false;
  // Per tag: by site index, else by id (a tag the site does not list).
  std::vector<CountedStamps> tag_counted_;
  std::unordered_map<std::string, CountedStamps> counted_;
  CountedStamps& counted_of(const std::string& tag);
  std::map<std::string, std::uint64_t> restored_newest_;  // newest counted, from the state file
  bool state_dirty_ = false;
  bool state_failing_ = false;  // the last save failed (said once)

  dds::Reader<LocationEstimate> locations_;
  dds::Reader<bus::CalibrationSnapshot> snapshots_;
  dds::Reader<bus::TruthPosition> truth_reader_;
  dds::Writer<AccuracyReport> accuracy_;
  MonitorCounters counters_;

  std::unique_ptr<obs::AccuracyObserver> observer_;
  dds::Reader<bus::ReadingBatch> readings_;  // detections, for the silence alarms
  dds::Writer<AlarmReport> alarm_writer_;
  std::atomic<int> matched_locations_{0};
  std::atomic<std::int64_t> last_tick_ns_{0};
  // Last: destroyed first, so HTTP stops before anything it reads goes.
  std::unique_ptr<dds::ServiceHost> host_;
};

int monitor_main(int argc, char** argv);

}  // namespace landmarc::monitor
