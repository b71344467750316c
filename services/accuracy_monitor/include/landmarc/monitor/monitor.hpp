#pragma once
// The accuracy monitor: error of every estimate against ground truth
// (CONTRACT 6) and leave-one-out over the reference tags, published as
// AccuracyReport per scope ("all", each tag, "reference-loo").

#include <atomic>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>

#include "landmarc.h"
#include "landmarc/csv.hpp"
#include "landmarc/dds/health.hpp"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/dds/service_host.hpp"
#include "landmarc/evaluation.hpp"
#include "landmarc/locator.hpp"
#include "landmarc/monitor/seen_estimates.hpp"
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
  std::size_t max_errors = 1'000'000;  // per scope; older errors are forgotten beyond it
  int k = 0;
  std::string state;  // state file: restored at start, saved before each report
  // Participant lease: how long a paused or dead monitor holds up the
  // gateways' reliable detections before they drop it.
  double lease_s = 5;
  obs::ObserverOptions observe;  // alarms, dashboard, /metrics, /healthz
};

void add_monitor_options(CLI::App& app, MonitorOptions& options);

// Leave-one-out over a calibration: each heard reference tag located from
// the others (needs at least two), error against its known position.
std::vector<double> leave_one_out_errors(const Site& site, const Eigen::MatrixXd& theta,
                                         const std::vector<std::uint32_t>& heard, int k);

struct MonitorCounters {
  std::atomic<std::uint64_t> estimates_in{0};
  std::atomic<std::uint64_t> duplicates{0};
  std::atomic<std::uint64_t> without_truth{0};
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
    std::vector<double> errors;  // ring buffer once max_errors is reached
    std::size_t next = 0;
    std::uint64_t stamp_ns = 0;
    bool changed = false;
    void add(double e, std::size_t cap, std::uint64_t stamp);
  };

  dds::CommonOptions common_;
  MonitorOptions options_;
  Site site_;
  int k_;
  TruthFile truth_;
  bool truth_from_topic_ = false;
  std::map<std::string, Scope> scopes_;  // "all", tag ids, "reference-loo"
  SeenEstimates seen_;                   // (tag, stamp) already counted
  std::optional<bus::CalibrationSnapshot> latest_snapshot_;
  bool loo_due_ = false;
  std::map<std::string, std::uint64_t> newest_counted_;   // tag -> newest stamp counted
  std::map<std::string, std::uint64_t> restored_newest_;  // the same, from the state file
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
