#include "landmarc/observability/accuracy_observer.hpp"

#include "landmarc/cli_checks.hpp"

#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include <array>
#include <cmath>

namespace landmarc::obs {

void add_observer_options(CLI::App& app, ObserverOptions& o) {
  add_http_options(app, o.http, 8080);
  app.add_option("--alarm-reader-silent", o.reader_silent_s,
                 "Seconds without a detection before a reader is silent (default: 3 windows, "
                 "else 60)")
      ->check(cli_checks::Positive);
  app.add_option("--alarm-tag-silent", o.tag_silent_s,
                 "Seconds without a detection before a tag is silent (default: as readers)")
      ->check(cli_checks::Positive);
  app.add_option("--alarm-accuracy-bound", o.accuracy_bound_m,
                 "p90 error of the recent estimates, metres, above which accuracy alarms "
                 "(default 3)")
      ->check(cli_checks::Positive);
  app.add_option("--alarm-jump-factor", o.jump_factor,
                 "Leave-one-out error above this times its baseline is a jump (default 2)")
      ->check(CLI::Range(1.0, 1000.0));
  app.add_option("--alarm-jump-margin", o.jump_margin_m,
                 "... and at least this many metres above it (default 0.75)")
      ->check(cli_checks::NonNegative);
  app.add_option("--alarm-signal-jump", o.signal_jump,
                 "Signal change (RMS over readers) of a reference tag that is a jump (default: "
                 "3 dB RSSI, 1.5 power levels)")
      ->check(cli_checks::Positive);
}

AlarmThresholds observer_thresholds(const ObserverOptions& o, std::optional<double> window_s) {
  AlarmThresholds t = window_s ? thresholds_for_interval(*window_s) : AlarmThresholds{};
  if (o.reader_silent_s) t.reader_silent_s = *o.reader_silent_s;
  if (o.tag_silent_s) {
    t.tracking_silent_s = *o.tag_silent_s;
    t.reference_silent_s = *o.tag_silent_s;
  } else if (!window_s && o.reader_silent_s) {
    t.tracking_silent_s = t.reference_silent_s = *o.reader_silent_s;
  }
  if (o.accuracy_bound_m) t.accuracy_bound_m = *o.accuracy_bound_m;
  if (o.jump_factor) t.jump_factor = *o.jump_factor;
  if (o.jump_margin_m) t.jump_margin_m = *o.jump_margin_m;
  if (o.signal_jump) t.signal_jump = *o.signal_jump;
  return t;
}

AccuracyObserver::AccuracyObserver(std::shared_ptr<const Site> site, const ObserverOptions& options,
                                   std::optional<double> window_s, HealthCheck health)
    : site_(site),
      options_(options),
      engine_(*site_, observer_thresholds(options, window_s)),
      metrics_(std::make_shared<ServiceMetrics>("monitor")),
      state_(std::make_shared<DashboardState>(site)),
      http_(std::make_unique<HttpServer>(metrics_, std::move(health))),
      estimates_received_(
          &metrics_->counter("landmarc_estimates_received_total", "Location estimates received")),
      recent_(static_cast<std::size_t>(std::max(1.0, options.recent_window))) {
  install_dashboard(*http_, state_);
  const auto& t = engine_.thresholds();
  spdlog::info(
      "alarms: reader silent > {} s, tag silent > {} s (reference {} s), accuracy p90 > {} m, "
      "reference jump > max({} x baseline, baseline + {} m) or signal change",
      t.reader_silent_s, t.tracking_silent_s, t.reference_silent_s, t.accuracy_bound_m,
      t.jump_factor, t.jump_margin_m);
}

AccuracyObserver::~AccuracyObserver() { stop(); }

void AccuracyObserver::watch_output(std::string what, std::function<std::uint64_t()> output) {
  http_->watch_output(std::move(what), options_.http.unhealthy_after_s, std::move(output));
}

int AccuracyObserver::start() {
  const int port = start_http(*http_, options_.http);
  if (port > 0)
    spdlog::info("dashboard on http://{}:{}/ (JSON API under /api)", options_.http.host, port);
  return port;
}

void AccuracyObserver::stop() {
  if (http_) http_->stop();
}

void AccuracyObserver::note_event(double t_s) {
  if (!std::isfinite(t_s)) return;
  if (!latest_event_s_ || t_s >= *latest_event_s_) {
    latest_event_s_ = t_s;
    latest_event_wall_ = std::chrono::steady_clock::now();
  }
}

std::optional<double> AccuracyObserver::now() const {
  if (!latest_event_s_) return std::nullopt;
  return *latest_event_s_ +
         std::chrono::duration<double>(std::chrono::steady_clock::now() - latest_event_wall_)
             .count();
}

void AccuracyObserver::on_detection(const std::string& reader_id, const std::string& tag_id,
                                    double t_s) {
  engine_.reader_heard(reader_id, t_s);
  engine_.tag_heard(tag_id, t_s);
  note_event(t_s);
}

void AccuracyObserver::on_estimate(const std::string& tag_id, double t_s, const Vec3& position,
                                   std::vector<std::string> neighbors, std::optional<Vec3> truth,
                                   double estimated_error_m) {
  estimates_received_->Increment();
  state_->add_estimate(tag_id, t_s, position, std::move(neighbors), truth, estimated_error_m);
  if (truth) {
    recent_.add((position - *truth).norm());
    const auto stats = recent_.stats();
    engine_.accuracy("all", stats, t_s);
    metrics_->set_accuracy("recent", stats.p50_m, stats.p90_m, stats.count);
  }
  note_event(t_s);
}

void AccuracyObserver::on_reference_loo(const std::vector<std::uint32_t>& heard,
                                        const Eigen::MatrixXd& theta,
                                        const std::vector<double>& errors, double t_s) {
  std::vector<std::pair<std::string, double>> named;
  for (std::size_t i = 0; i < heard.size() && i < errors.size(); ++i) {
    const auto& id = site_->reference_tags[heard[i]].id;
    named.emplace_back(id, errors[i]);
    engine_.reference_sample(id, errors[i], theta.col(static_cast<Eigen::Index>(i)), t_s);
  }
  state_->set_reference_errors(named, t_s);
  note_event(t_s);
}

void AccuracyObserver::on_accuracy(const std::string& scope, const ErrorStats& stats, double t_s) {
  state_->set_accuracy(scope, stats, t_s);
  // Series for the site-wide scopes only: three per tracking tag were
  // 300,000 series on a site of 100,000 tags (most of the monitor's memory,
  // and a /metrics page of tens of megabytes). A tag's own figures are on
  // landmarc/accuracy and /api/accuracy.
  if (!site_->tracking_index(scope))
    metrics_->set_accuracy(scope, stats.p50_m, stats.p90_m, stats.count);
}

std::vector<Alarm> AccuracyObserver::tick() {
  const auto t = now();
  if (!t) return {};  // no data yet: the dashboard says so
  auto changes = engine_.evaluate(*t);
  for (const auto& a : changes) {
    if (a.update) {
      spdlog::debug("alarm updated: {}", a.message);
      continue;
    }
    // A series per subject for readers and site-wide alarms; reference
    // tags are counted per kind only (a warehouse has 10,000 of them, and a
    // series each was 11 MB of the monitor): /api/alarms and
    // landmarc/alarms name them.
    if (a.kind != AlarmKind::ReferenceTagSilent && a.kind != AlarmKind::ReferenceTagJump)
      metrics_->set_alarm(std::string(to_string(a.kind)), a.subject, a.active);
    if (a.active)
      spdlog::warn("alarm raised: {}", a.message);
    else
      spdlog::info("alarm cleared: {} {} (now {:.2f}, limit {:.2f})", to_string(a.kind), a.subject,
                   a.value, a.limit);
  }
  if (!changes.empty() || !alarm_counts_set_) {
    auto alarms = engine_.all();
    std::array<std::size_t, kAlarmKindCount> active{};
    for (const auto& a : alarms)
      if (a.active) ++active[static_cast<std::size_t>(a.kind)];
    for (std::size_t k = 0; k < kAlarmKindCount; ++k)
      metrics_->set_alarms_active(std::string(to_string(static_cast<AlarmKind>(k))), active[k]);
    alarm_counts_set_ = true;
    if (!changes.empty()) state_->set_alarms(std::move(alarms));
  }
  return changes;
}

}  // namespace landmarc::obs
