#include "landmarc/monitor/monitor.hpp"
#include "landmarc/cli_checks.hpp"
#include "landmarc/dds/location_checks.hpp"
#include "landmarc/dds/service_main.hpp"
#include "landmarc/input_limits.hpp"
#include "landmarc/monitor/state_file.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cmath>

namespace landmarc::monitor {

void add_monitor_options(CLI::App& app, MonitorOptions& o) {
  app.add_option("--window", o.window_s,
                 "Window length of the estimates (tumbling): truth is averaged over "
                 "[t0, t0+W) (README, \"Error figures\")");
  app.add_option("--truth", o.truth,
                 "Ground truth CSV (time_s,tag_id,x,y,z); default: the truth topic of a "
                 "simulating gateway, else the site's tracking-tag positions");
  app.add_option("--report-period", o.report_period_s, "Seconds between AccuracyReports")
      ->capture_default_str()
      ->check(cli_checks::Positive);
  app.add_option("--summary-period", o.summary_period_s, "Seconds between summary log lines")
      ->capture_default_str()
      ->check(cli_checks::Positive);
  app.add_option("--max-errors", o.max_errors,
                 "Errors kept per scope; beyond it the oldest are forgotten")
      ->capture_default_str()
      ->check(CLI::Range(std::size_t{1}, std::size_t{100'000'000}));
  app.add_option("--max-tag-errors", o.max_tag_errors,
                 "Errors kept per tag (its own scope); beyond it the oldest are forgotten")
      ->capture_default_str()
      ->check(CLI::Range(std::size_t{1}, std::size_t{100'000'000}));
  app.add_option("--k", o.k, "k for leave-one-out (default: the site's k)")
      ->check(CLI::Range(1, kMaxK));
  app.add_option("--algorithm", o.algorithm,
                 "Algorithm judged by leave-one-out over the reference tags (default: the "
                 "site's locator.algorithm, else landmarc): " +
                     algorithms::algorithm_names())
      ->check([](const std::string& name) -> std::string {
        return algorithms::find_algorithm(name) ? "" : "unknown algorithm '" + name + "'";
      });
  app.add_option("--state", o.state,
                 "State file: the figures so far are restored from it at start and saved to it "
                 "before every report, so a restart continues them (docs/services.md)");
  app.add_option("--lease", o.lease_s,
                 "Participant lease in seconds: how long a paused or crashed monitor holds up "
                 "the gateways before they drop it")
      ->capture_default_str()
      ->check(CLI::Range(0.2, 300.0));
  obs::add_observer_options(app, o.observe);
}

void Monitor::Scope::add(double e, std::size_t cap, std::uint64_t stamp) {
  if (errors.size() < cap) {
    errors.push_back(e);
  } else {
    errors[next] = e;
    next = (next + 1) % cap;
  }
  stamp_ns = std::max(stamp_ns, stamp);
  changed = true;
}

Monitor::Monitor(const dds::CommonOptions& common, const MonitorOptions& options, Site site)
    : common_(common),
      options_(options),
      shared_site_(std::make_shared<const Site>(std::move(site))),
      site_(*shared_site_) {
  k_ = options_.k ? options_.k : site_.k;
  loo_algorithm_ = algorithms::make_locator(
      options_.algorithm.empty() ? site_.algorithm : options_.algorithm, {k_, &site_, nullptr});
  if (options_.window_s && !(std::isfinite(*options_.window_s) && *options_.window_s > 0))
    throw dds::ConfigError("--window: must be a positive number of seconds");
  if (!options_.truth.empty()) {
    truth_ = read_truth(options_.truth);
    if (truth_.rejected.total()) spdlog::warn("{}: {}", options_.truth, truth_.rejected.summary());
  }
  tag_scopes_.resize(site_.tracking_tags.size());
  tag_counted_.resize(site_.tracking_tags.size());
  restore_state();
  host_ = std::make_unique<dds::ServiceHost>(dds::HostOptions{
      {common_.domain, "landmarc-monitor/" + common_.id, common_.transport, options_.lease_s},
      "monitor",
      common_.id,
      {}});
  auto& node = host_->node();
  // The monitor's own reader profiles (deploy/qos/landmarc_qos.xml): sized
  // for what it keeps, not for a locator's needs.
  locations_ = node.reader<LocationEstimatePubSubType>(
      dds::kLocations.with_reader_profile("monitor_locations_reader"));
  snapshots_ = node.reader<bus::CalibrationSnapshotPubSubType>(
      dds::kCalibration.with_reader_profile("monitor_calibration_reader"));
  truth_reader_ = node.reader<bus::TruthPositionPubSubType>(
      dds::kTruth.with_reader_profile("monitor_truth_reader"));
  accuracy_ = node.writer<AccuracyReportPubSubType>(dds::kAccuracy);
  readings_ = node.reader<bus::ReadingBatchPubSubType>(
      dds::kReadings.with_reader_profile("monitor_readings_reader"));
  alarm_writer_ = node.writer<AlarmReportPubSubType>(dds::kAlarms);
  try {
    observer_ = std::make_unique<obs::AccuracyObserver>(
        shared_site_, options_.observe, options_.window_s, [this] { return health(); });
    observer_->watch_output("estimates in", [this] { return counters_.estimates_in.load(); });
  } catch (const std::invalid_argument& e) {
    throw dds::ConfigError(fmt::format("alarm thresholds: {}", e.what()));
  }
  // The dashboard's HTTP server is the monitor's observer: the host starts
  // it with the worker and stops it first.
  host_->observe(dds::ServiceHost::ExternalObserver{[this] { return observer_->start(); },
                                                    [this] { observer_->stop(); }});
}

Monitor::~Monitor() = default;

void Monitor::on_truth(const bus::TruthPosition& t) {
  if (!options_.truth.empty()) return;  // a truth file wins
  if (!truth_from_topic_) {
    // The simulator's truth replaces the site's static positions.
    truth_.by_tag.clear();
    truth_from_topic_ = true;
  }
  auto& rows = truth_.by_tag[t.tag_id().to_string()];
  const double time_s = static_cast<double>(t.stamp_ns()) / 1e9;
  if (!rows.empty() && rows.back().time_s >= time_s) return;  // redelivered
  rows.push_back({time_s, Vec3(t.x(), t.y(), t.z())});
  // A simulating gateway sends every tag's truth every second, for ever:
  // only the rows an estimate can still need are kept (those within the
  // horizon of the tag's newest, and the last one before it), so memory
  // stays at a few rows per tag however long the run.
  const double horizon =
      std::max(kTruthHorizonWindows * options_.window_s.value_or(0.0), kTruthHorizonMinS);
  std::size_t stale = 0;
  while (stale + 1 < rows.size() && rows[stale + 1].time_s < time_s - horizon) ++stale;
  if (stale > 0) rows.erase(rows.begin(), rows.begin() + static_cast<std::ptrdiff_t>(stale));
}

void Monitor::on_estimate(const LocationEstimate& e) {
  counters_.estimates_in.fetch_add(1, std::memory_order_relaxed);
  const std::string tag = e.tag_id().to_string();
  // A position that is not a number would turn every figure it entered into NaN.
  if (!dds::usable_location(e)) {
    if (counters_.bad_values.fetch_add(1, std::memory_order_relaxed) == 0)
      spdlog::warn(
          "tag '{}': estimate without a tag id or with a non-finite coordinate (from '{}'); "
          "not counted in any figure (counted as a bad value)",
          escape_for_log(tag), escape_for_log(e.locator_id().to_string()));
    return;
  }
  auto& counted = counted_of(tag);
  if (counted.counted(e.stamp_ns())) {
    counters_.duplicates.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  counted.add(e.stamp_ns());
  // Counted before a restart (DDS delivers the newest estimate per tag again).
  if (auto r = restored_newest_.find(tag);
      r != restored_newest_.end() && e.stamp_ns() <= r->second) {
    counters_.duplicates.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  double t0 = static_cast<double>(e.stamp_ns()) / 1e9;
  // Recover the exact window start j*W the offline evaluation uses.
  if (options_.window_s) t0 = std::round(t0 / *options_.window_s) * *options_.window_s;
  const auto truth = truth_at(tag, t0);
  if (!truth) {
    counters_.without_truth.fetch_add(1, std::memory_order_relaxed);
    if (observer_) {
      std::vector<std::string> neighbors;
      for (const auto& n : e.neighbors()) neighbors.push_back(n.to_string());
      observer_->on_estimate(tag, t0, Vec3(e.position().x(), e.position().y(), e.position().z()),
                             std::move(neighbors), std::nullopt, e.error_m());
    }
    return;
  }
  const Vec3 p(e.position().x(), e.position().y(), e.position().z());
  if (observer_) {
    std::vector<std::string> neighbors;
    for (const auto& n : e.neighbors()) neighbors.push_back(n.to_string());
    observer_->on_estimate(tag, t0, p, std::move(neighbors), truth, e.error_m());
  }
  const double err = (p - *truth).norm();
  scopes_["all"].add(err, options_.max_errors, e.stamp_ns());
  tag_scope(tag).add(err, options_.max_tag_errors, e.stamp_ns());
  state_dirty_ = true;
}

Monitor::Scope& Monitor::tag_scope(const std::string& tag) {
  if (const auto i = site_.tracking_index(tag)) return tag_scopes_[*i];
  return scopes_[tag];
}

Monitor::CountedStamps& Monitor::counted_of(const std::string& tag) {
  if (const auto i = site_.tracking_index(tag)) return tag_counted_[*i];
  return counted_[tag];
}

std::optional<Vec3> Monitor::truth_at(const std::string& tag, double t0) const {
  if (!options_.truth.empty() || truth_from_topic_)
    return truth_for(truth_, tag, t0,
                     options_.window_s ? options_.window_s : std::optional<double>(0.0));
  const auto i = site_.tracking_index(tag);
  if (!i) return std::nullopt;
  return site_.tracking_tags[*i].position;
}

std::size_t Monitor::cap_of(const std::string& name) const {
  return name == "all" || name == "reference-loo" ? options_.max_errors : options_.max_tag_errors;
}

bool Monitor::CountedStamps::counted(std::uint64_t stamp) const {
  if (std::find(stamps.begin(), stamps.begin() + size, stamp) != stamps.begin() + size) return true;
  return size == kKept && stamp < *std::min_element(stamps.begin(), stamps.end());
}

void Monitor::CountedStamps::add(std::uint64_t stamp) {
  stamps[next] = stamp;
  next = static_cast<std::uint8_t>((next + 1) % kKept);
  if (size < kKept) ++size;
}

std::uint64_t Monitor::CountedStamps::newest() const {
  return size ? *std::max_element(stamps.begin(), stamps.begin() + size) : 0;
}

void Monitor::restore_state() {
  if (options_.state.empty()) return;
  std::optional<MonitorState> state;
  try {
    state = load_state(options_.state);
  } catch (const StateError& e) {
    // The operator's to fix (or remove): exit 2, like any bad file.
    throw dds::ConfigError(fmt::format("--state: {}", e.what()));
  }
  if (!state) {
    spdlog::info("no state file {} yet: starting from nothing", options_.state);
    return;
  }
  for (auto& s : state->scopes) {
    if (s.errors.size() > cap_of(s.name)) continue;  // saved with a larger cap
    auto& scope =
        s.name == "all" || s.name == "reference-loo" ? scopes_[s.name] : tag_scope(s.name);
    scope.errors = std::move(s.errors);
    scope.next = s.next;
    scope.stamp_ns = s.stamp_ns;
    scope.changed = true;  // reported at once
  }
  for (const auto& [tag, stamp] : state->newest_counted) counted_of(tag).add(stamp);
  restored_newest_ = std::move(state->newest_counted);
  const auto all = scopes_.find("all");
  spdlog::info("restored from {}: all {} estimates, {} scopes", options_.state,
               all == scopes_.end() ? 0 : all->second.errors.size(), state->scopes.size());
}

void Monitor::save_state() {
  if (options_.state.empty() || !state_dirty_) return;
  MonitorState state;
  for (const auto& [name, scope] : scopes_)
    if (name != "reference-loo")  // recomputed from the newest calibration
      state.scopes.push_back({name, scope.errors, scope.next, scope.stamp_ns});
  for (std::size_t i = 0; i < tag_scopes_.size(); ++i) {
    const auto& scope = tag_scopes_[i];
    if (!scope.errors.empty())
      state.scopes.push_back({site_.tracking_tags[i].id, scope.errors, scope.next, scope.stamp_ns});
  }
  for (const auto& [tag, counted] : counted_) state.newest_counted[tag] = counted.newest();
  for (std::size_t i = 0; i < tag_counted_.size(); ++i)
    if (tag_counted_[i].size)
      state.newest_counted[site_.tracking_tags[i].id] = tag_counted_[i].newest();
  try {
    monitor::save_state(options_.state, state);
    state_dirty_ = false;
    if (state_failing_) spdlog::info("state saved to {} again", options_.state);
    state_failing_ = false;
    const auto all = scopes_.find("all");
    spdlog::debug("state saved: all {}", all == scopes_.end() ? 0 : all->second.errors.size());
  } catch (const StateError& e) {
    if (!state_failing_)
      spdlog::error("{}; the figures so far would not survive a restart", e.what());
    state_failing_ = true;
  }
}

void Monitor::on_snapshot(const bus::CalibrationSnapshot& s) {
  counters_.snapshots_in.fetch_add(1, std::memory_order_relaxed);
  // Kept as the matrix leave-one-out reads, not as the sample (one string
  // and one vector per reference): the newest only.
  LatestCalibration c;
  c.time_s = s.time_s();
  c.epoch = s.epoch();
  c.theta.resize(static_cast<Eigen::Index>(site_.reader_count()),
                 static_cast<Eigen::Index>(s.references().size()));
  c.matches_site = s.reader_ids().size() == site_.reader_count();
  std::vector<bool> seen(site_.reference_tags.size());
  for (const auto& ref : s.references()) {
    auto j = site_.reference_index(ref.tag_id().to_string());
    if (!c.matches_site || !j || seen[*j] || ref.theta().size() != site_.reader_count()) {
      c.matches_site = false;
      break;
    }
    seen[*j] = true;
    const auto col = static_cast<Eigen::Index>(c.heard.size());
    for (std::size_t r = 0; r < site_.reader_count(); ++r)
      c.theta(static_cast<Eigen::Index>(r), col) = ref.theta()[r];
    c.heard.push_back(*j);
  }
  if (!c.matches_site) c.theta.resize(0, 0);
  latest_calibration_ = std::move(c);
  loo_due_ = true;
}

void Monitor::publish_reports() {
  // Saved first: no report ever shows more than a restart would restore.
  save_state();
  if (loo_due_ && latest_calibration_) {
    // Leave-one-out on the newest calibration only: its figures describe the
    // current state of the site, not history.
    loo_due_ = false;
    const auto& c = *latest_calibration_;
    const auto& heard = c.heard;
    if (c.matches_site) {
      auto& loo = scopes_["reference-loo"];
      // by_column[i]: the error of heard[i], NaN where the others could not place it.
      const auto left_out = algorithms::leave_one_out_errors(
          *loo_algorithm_, algorithms::reference_set(site_, c.theta, heard));
      std::vector<double> by_column(heard.size(), NAN);
      loo.errors.clear();
      for (std::size_t i = 0, j = 0; i < heard.size() && j < left_out.size(); ++i)
        if (left_out[j].reference == heard[i]) {
          by_column[i] = left_out[j++].error_m;
          loo.errors.push_back(by_column[i]);
        }
      loo.next = 0;
      loo.stamp_ns = dds::to_stamp_ns(c.time_s);
      loo.changed = true;
      if (observer_) observer_->on_reference_loo(heard, c.theta, by_column, c.time_s);
    } else {
      spdlog::warn("calibration epoch {} does not match site '{}'; no leave-one-out", c.epoch,
                   site_.name);
    }
  }
  AccuracyReport r;
  auto report = [&](const std::string& name, Scope& scope) {
    if (!scope.changed || scope.errors.empty()) return;
    scope.changed = false;
    const auto st = summarize(scope.errors);
    r.scope(name);
    r.count(static_cast<std::uint32_t>(st.count));
    r.mean_m(st.mean_m);
    r.p50_m(st.p50_m);
    r.p90_m(st.p90_m);
    r.max_m(st.max_m);
    r.stamp_ns(scope.stamp_ns);
    if (observer_) observer_->on_accuracy(name, st, static_cast<double>(scope.stamp_ns) / 1e9);
    if (accuracy_.write(r)) counters_.reports_out.fetch_add(1, std::memory_order_relaxed);
  };
  for (auto& [name, scope] : scopes_) report(name, scope);
  for (std::size_t i = 0; i < tag_scopes_.size(); ++i)
    report(site_.tracking_tags[i].id, tag_scopes_[i]);
}

void Monitor::log_summary() {
  auto line = [this](const char* name) -> std::string {
    auto it = scopes_.find(name);
    if (it == scopes_.end() || it->second.errors.empty()) return fmt::format("{}: none yet", name);
    const auto st = summarize(it->second.errors);
    return fmt::format("{}: {} mean {:.3f} m, p50 {:.3f}, p90 {:.3f}, max {:.3f}", name, st.count,
                       st.mean_m, st.p50_m, st.p90_m, st.max_m);
  };
  spdlog::info("accuracy {}; {}", line("all"), line("reference-loo"));
}

int Monitor::run(dds::StopSource& stop) {
  auto drain_all = [this] {
    truth_reader_.drain([this](const bus::TruthPosition& t, const auto&) { on_truth(t); });
    snapshots_.drain([this](const bus::CalibrationSnapshot& s, const auto&) { on_snapshot(s); });
    locations_.drain([this](const LocationEstimate& e, const auto&) { on_estimate(e); });
  };
  host_->on_data(locations_.get(), drain_all);
  host_->on_data(snapshots_.get(), drain_all);
  host_->on_data(truth_reader_.get(), drain_all);
  host_->on_data(readings_.get(), [this] {
    readings_.drain([this](const bus::ReadingBatch& b, const auto&) {
      for (const auto& d : b.detections())
        observer_->on_detection(d.reader_id().to_string(), d.tag_id().to_string(), d.time_s());
    });
  });
  spdlog::info("monitoring site '{}' ({}), domain {}", site_.name,
               options_.truth.empty() ? "truth: site positions or simulator" : options_.truth,
               common_.domain);
  using Clock = std::chrono::steady_clock;
  auto last_report = Clock::now(), last_summary = Clock::now();
  host_->run(stop, std::chrono::milliseconds(100), [&] {
    const auto now = Clock::now();
    if (now - last_report >= std::chrono::duration<double>(options_.report_period_s)) {
      publish_reports();
      last_report = now;
    }
    if (now - last_summary >= std::chrono::duration<double>(options_.summary_period_s)) {
      log_summary();
      last_summary = now;
    }
    observe_tick();
    host_->health().maybe_publish(
        counters_.estimates_in.load(), counters_.without_truth.load(),
        fmt::format("{} estimates, {} reports", counters_.estimates_in.load(),
                    counters_.reports_out.load()));
  });
  drain_all();
  publish_reports();
  log_summary();
  observe_tick();
  using eprosima::fastrtps::types::ReturnCode_t;
  if (accuracy_.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(2, 0)) !=
      ReturnCode_t::RETCODE_OK)
    spdlog::warn(
        "stopping: not every subscriber acknowledged the last accuracy reports within 2 s");
  if (alarm_writer_.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(2, 0)) !=
      ReturnCode_t::RETCODE_OK)
    spdlog::warn("stopping: not every subscriber acknowledged the last alarms within 2 s");
  spdlog::info(
      "stopped: {} estimates ({} duplicates, {} without truth, {} bad values), {} reports; peak "
      "RSS {} KiB",
      counters_.estimates_in.load(), counters_.duplicates.load(), counters_.without_truth.load(),
      counters_.bad_values.load(), counters_.reports_out.load(), dds::peak_rss_kib());
  return dds::kExitOk;
}

void Monitor::observe_tick() {
  matched_locations_ = locations_.matched();
  last_tick_ns_ = static_cast<std::int64_t>(dds::monotonic_ns());
  auto& m = observer_->metrics();
  m.set_matched(std::string(dds::kLocations.topic), "reader", locations_.matched());
  m.set_matched(std::string(dds::kCalibration.topic), "reader", snapshots_.matched());
  m.set_matched(std::string(dds::kReadings.topic), "reader", readings_.matched());
  m.set_matched(std::string(dds::kAccuracy.topic), "writer", accuracy_.matched());
  m.set_matched(std::string(dds::kAlarms.topic), "writer", alarm_writer_.matched());
  for (const auto& a : observer_->tick()) publish_alarm(a);
}

void Monitor::publish_alarm(const landmarc::Alarm& a) {
  AlarmReport r;
  r.kind(std::string(to_string(a.kind)));
  r.subject(a.subject.substr(0, 64));
  r.active(a.active);
  r.value(a.value);
  r.limit(a.limit);
  r.raised_ns(dds::to_stamp_ns(a.raised_s));
  r.cleared_ns(a.cleared_s ? dds::to_stamp_ns(*a.cleared_s) : 0);
  r.monitor_id(common_.id.substr(0, 64));
  r.message(a.message.substr(0, 256));
  if (!alarm_writer_.write(r)) spdlog::warn("could not publish alarm {} {}", r.kind(), r.subject());
}

obs::Health Monitor::health() const {
  // Processing: the worker loop ticks at least every 100 ms.
  const auto since_tick_s =
      (static_cast<double>(dds::monotonic_ns()) - static_cast<double>(last_tick_ns_.load())) / 1e9;
  if (last_tick_ns_.load() == 0 || since_tick_s > 5) return {false, "worker loop not running"};
  if (matched_locations_.load() == 0)
    return {false, fmt::format("no locator matched on {}", dds::kLocations.topic)};
  return {true, fmt::format("{} locations writer(s) matched, {} estimates",
                            matched_locations_.load(), counters_.estimates_in.load())};
}

int monitor_main(int argc, char** argv) {
  return dds::service_main<Monitor, MonitorOptions>(
      argc, argv, "LANDMARC accuracy monitor: publishes AccuracyReport on landmarc/accuracy",
      "landmarc-monitor", "monitor", add_monitor_options, dds::kMonitorTransport);
}

}  // namespace landmarc::monitor
