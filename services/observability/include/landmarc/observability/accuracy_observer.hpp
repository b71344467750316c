#pragma once
// What the accuracy monitor adds for operators, free of DDS: the alarm
// engine fed with detections, estimates, leave-one-out and accuracy figures;
// the dashboard state and its HTTP server (dashboard, JSON API, /metrics,
// /healthz); and metrics. The monitor calls the on_* hooks from its worker
// thread and publishes what tick() returns on landmarc/alarms.
//
// Time: alarms run on event time (the data's time_s). Between events the
// clock moves on with the wall clock from the newest event, so that silence
// is noticed even when nothing arrives at all.

#include <Eigen/Core>
#include <chrono>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "landmarc/alarms.hpp"
#include "landmarc/evaluation.hpp"
#include "landmarc/observability/dashboard.hpp"
#include "landmarc/observability/http_server.hpp"
#include "landmarc/observability/metrics.hpp"
#include "landmarc/observability/service_http.hpp"

// Declared only: CLI11 is header-only and costs seconds per translation unit
// that includes it; the .cpp files that register options include it.
namespace CLI {
class App;
}  // namespace CLI

namespace landmarc::obs {

struct ObserverOptions {
  HttpOptions http;
  std::optional<double> reader_silent_s, tag_silent_s;
  std::optional<double> accuracy_bound_m, jump_factor, jump_margin_m, signal_jump;
  double recent_window = 400;  // errors behind the "all" accuracy alarm
};

// --http-host, --http-port (default 8080) and the --alarm-* thresholds.
void add_observer_options(CLI::App& app, ObserverOptions& options);

// The thresholds the options give, silence scaled to the window when known.
AlarmThresholds observer_thresholds(const ObserverOptions& options, std::optional<double> window_s);

class AccuracyObserver {
 public:
  // `site` is shared with the dashboard (and the caller): one copy of a
  // site of 100,000 tags, not three.
  AccuracyObserver(std::shared_ptr<const Site> site, const ObserverOptions& options,
                   std::optional<double> window_s, HealthCheck health);
  ~AccuracyObserver();

  // /healthz also fails once `output` (atomics only) has not grown for
  // --unhealthy-after seconds. Before start().
  void watch_output(std::string what, std::function<std::uint64_t()> output);
  // Starts the HTTP server (port as the options say); returns the port or -1.
  int start();
  void stop();

  void on_detection(const std::string& reader_id, const std::string& tag_id, double t_s);
  void on_estimate(const std::string& tag_id, double t_s, const Vec3& position,
                   std::vector<std::string> neighbors, std::optional<Vec3> truth,
                   double estimated_error_m = -1);
  // Leave-one-out of a calibration: heard[i] is the site index of column i
  // of theta (readers x heard) and errors[i] its error.
  void on_reference_loo(const std::vector<std::uint32_t>& heard, const Eigen::MatrixXd& theta,
                        const std::vector<double>& errors, double t_s);
  void on_accuracy(const std::string& scope, const ErrorStats& stats, double t_s);

  // Evaluates the alarms now; returns the alarms that were raised or cleared
  // (each already logged and reflected in metrics and the dashboard).
  std::vector<Alarm> tick();

  ServiceMetrics& metrics() { return *metrics_; }
  DashboardState& dashboard() { return *state_; }
  const AlarmThresholds& thresholds() const { return engine_.thresholds(); }

 private:
  void note_event(double t_s);
  std::optional<double> now() const;

  std::shared_ptr<const Site> site_;
  ObserverOptions options_;
  AlarmEngine engine_;
  bool alarm_counts_set_ = false;  // landmarc_alarms_active written once, then on changes
  std::shared_ptr<ServiceMetrics> metrics_;
  std::shared_ptr<DashboardState> state_;
  std::unique_ptr<HttpServer> http_;
  prometheus::Counter* estimates_received_;
  std::optional<double> latest_event_s_;
  std::chrono::steady_clock::time_point latest_event_wall_;
  RecentErrors recent_;  // the latest errors against truth
};

}  // namespace landmarc::obs
