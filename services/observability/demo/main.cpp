// landmarc-dashboard-demo: replays a readings file through the core LANDMARC
// locator, window by window at a chosen pace, into the same dashboard, JSON
// API, alarms and metrics that the accuracy monitor serves, without DDS.
// Useful to look at the dashboard on recorded data, and to test it.
#include <fmt/format.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <atomic>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <optional>
#include <thread>

#include "landmarc/alarms.hpp"
#include "landmarc/cli_checks.hpp"
#include "landmarc/csv.hpp"
#include "landmarc/evaluation.hpp"
#include "landmarc/exit_codes.hpp"
#include "landmarc/locator.hpp"
#include "landmarc/observability/dashboard.hpp"
#include "landmarc/observability/http_server.hpp"
#include "landmarc/offline.hpp"
#include "landmarc/signals.hpp"
#include "landmarc/site.hpp"

namespace {

// Errors behind the "all" accuracy figures: the most recent ones only.
constexpr std::size_t kRecentErrors = 400;

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) { g_stop = true; }

// Sleeps up to `seconds`, waking early when asked to stop.
void pause_for(double seconds) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (!g_stop && std::chrono::steady_clock::now() < end)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
}

}  // namespace

int main(int argc, char** argv) {
  using namespace landmarc;
  spdlog::set_default_logger(spdlog::stderr_color_mt("dashboard-demo"));
  spdlog::set_pattern("%^%l%$: %v");

  CLI::App app{"Replays readings through the LANDMARC locator into the monitor's dashboard",
               "landmarc-dashboard-demo"};
  std::string site_path, readings_path, truth_path, host = "127.0.0.1", log_level = "info";
  double window_s = 10, speed = 20;
  int http_port = 8080;
  std::optional<double> reader_silent_s, tag_silent_s, accuracy_bound_m;
  app.add_option("--site", site_path, "site file (JSON)")->required()->check(CLI::ExistingFile);
  app.add_option("--readings", readings_path, "readings CSV")->required()->check(CLI::ExistingFile);
  app.add_option("--truth", truth_path, "ground truth CSV (default: the site's tag positions)")
      ->check(CLI::ExistingFile);
  app.add_option("--window", window_s, "window length, seconds")->capture_default_str();
  app.add_option("--speed", speed, "site seconds replayed per second; 0 = all at once")
      ->capture_default_str();
  app.add_option("--http-port", http_port, "HTTP port; 0 picks a free one")->capture_default_str();
  app.add_option("--http-host", host, "address to listen on")->capture_default_str();
  app.add_option("--reader-silent", reader_silent_s,
                 "reader silent alarm, seconds (default: 3 windows)");
  app.add_option("--tag-silent", tag_silent_s, "tag silent alarm, seconds (default: 3 windows)");
  app.add_option("--accuracy-bound", accuracy_bound_m, "p90 error bound, metres (default 2)");
  bool wait_for_viewer = false;
  app.add_flag("--wait-for-viewer", wait_for_viewer,
               "start the replay once a dashboard has its live stream open");
  cli_checks::add_log_level(app, log_level);
  if (const auto done = cli_checks::parse(app, argc, argv)) return *done;
  spdlog::set_level(spdlog::level::from_str(log_level));
  if (!(window_s > 0) || !(speed >= 0) || http_port < 0 || http_port > 65535) {
    std::cerr << "landmarc-dashboard-demo: --window must be > 0, --speed >= 0 and --http-port "
                 "within 0..65535 (see --help)\n";
    return kExitUsage;
  }

  Site site;
  TagTable tags(site);
  ReadingsFile readings;
  std::optional<TruthFile> truth;
  std::optional<AlarmEngine> engine;
  try {
    site = load_site(site_path);
    tags = TagTable(site);
    readings = read_readings(readings_path, site, tags);
    if (!truth_path.empty()) truth = read_truth(truth_path);
    auto thresholds = thresholds_for_interval(window_s);
    if (reader_silent_s) thresholds.reader_silent_s = *reader_silent_s;
    if (tag_silent_s) thresholds.tracking_silent_s = thresholds.reference_silent_s = *tag_silent_s;
    if (accuracy_bound_m) thresholds.accuracy_bound_m = *accuracy_bound_m;
    engine.emplace(site, thresholds);
  } catch (const std::exception& e) {
    std::cerr << "landmarc-dashboard-demo: error: " << e.what() << "\n";
    return kExitUsage;
  }
  if (readings.rejected.total() > 0)
    spdlog::warn("{}: {}", readings_path, readings.rejected.summary());
  std::sort(readings.readings.begin(), readings.readings.end(),
            [](const Reading& a, const Reading& b) { return a.time_s < b.time_s; });

  auto metrics = std::make_shared<obs::ServiceMetrics>("dashboard-demo");
  auto state = std::make_shared<obs::DashboardState>(site);
  std::atomic<bool> replaying{true};
  obs::HttpServer http(metrics, [&] {
    return obs::Health{true, replaying ? "replaying readings" : "replay finished, serving"};
  });
  obs::install_dashboard(http, state);
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  try {
    const int port = http.start(host, http_port);
    // Machine-readable, for scripts that asked for a free port.
    std::printf("listening on http://%s:%d/\n", host.c_str(), port);
    std::fflush(stdout);
  } catch (const std::exception& e) {
    std::cerr << "landmarc-dashboard-demo: error: " << e.what() << "\n";
    return kExitFailure;
  }

  if (wait_for_viewer) {
    spdlog::info("waiting for a dashboard to open the live stream");
    while (!g_stop && state->open_streams() == 0) pause_for(0.05);
  }
  const auto windows =
      window_signals(readings.readings, site.reader_count(), site.missing_value, window_s);
  CalibrationTable calibration(site);
  RecentErrors recent(kRecentErrors);
  std::size_t next_reading = 0;
  auto& detections_in = metrics->detections_in();
  auto& detections_rejected = metrics->detections_rejected("bad_row");
  detections_rejected.Increment(static_cast<double>(readings.rejected.total()));

  for (std::size_t w = 0; w < windows.size() && !g_stop; ++w) {
    const auto& window = windows[w];
    const double window_end = window.start_s + window_s;
    for (; next_reading < readings.readings.size() &&
           readings.readings[next_reading].time_s < window_end;
         ++next_reading) {
      const auto& r = readings.readings[next_reading];
      engine->reader_heard(site.readers[r.reader].id, r.time_s);
      engine->tag_heard(tags.id(r.tag), r.time_s);
      detections_in.Increment();
    }
    calibration.update(window);
    const LandmarcLocator locator(site.k, calibration.candidates());
    std::size_t published = 0;
    for (std::size_t c = 0; c < window.tags.size(); ++c) {
      const auto tag = window.tags[c];
      if (tags.is_reference(tag) || locator.reference_count() == 0) continue;
      const auto est = to_estimate(locator.locate(window.vectors.col(static_cast<Eigen::Index>(c))),
                                   window.start_s, tags.id(tag), site);
      std::optional<Vec3> true_pos;
      if (truth)
        true_pos = truth_for(*truth, est.tag_id, window.start_s, window_s);
      else if (auto i = site.tracking_index(est.tag_id); i && site.tracking_tags[*i].position)
        true_pos = site.tracking_tags[*i].position;
      if (true_pos) recent.add((est.position - *true_pos).norm());
      state->add_estimate(est.tag_id, window.start_s, est.position, est.neighbors, true_pos);
      ++published;
    }
    metrics->estimates_published(published);

    std::vector<std::pair<std::string, double>> loo;
    std::vector<double> loo_errors;
    for (const auto& e : leave_one_out_errors(calibration, site, site.k)) {
      const auto& id = site.reference_tags[e.reference].id;
      loo.emplace_back(id, e.error_m);
      loo_errors.push_back(e.error_m);
      engine->reference_error(id, e.error_m, window_end);
    }
    state->set_reference_errors(loo, window_end);
    const auto loo_stats = summarize(loo_errors);
    state->set_accuracy("reference-loo", loo_stats, window_end);
    metrics->set_accuracy("reference-loo", loo_stats.p50_m, loo_stats.p90_m, loo_stats.count);
    if (recent.size() > 0) {
      const auto stats = recent.stats();
      state->set_accuracy("all", stats, window_end);
      metrics->set_accuracy("all", stats.p50_m, stats.p90_m, stats.count);
      engine->accuracy("all", stats, window_end);
    }
    for (const auto& a : engine->evaluate(window_end)) {
      metrics->set_alarm(std::string(to_string(a.kind)), a.subject, a.active);
      if (a.active)
        spdlog::warn("alarm raised: {}", a.message);
      else
        spdlog::info("alarm cleared: {} {}", to_string(a.kind), a.subject);
    }
    state->set_alarms(engine->all());
    if (speed > 0) pause_for(window_s / speed);
  }
  replaying = false;
  spdlog::info("replayed {} windows; serving until stopped", windows.size());
  while (!g_stop) pause_for(1.0);
  spdlog::info("stopping");
  http.stop();
  return kExitOk;
}
