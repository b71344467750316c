#include "landmarc/locator_service/locator_service.hpp"
#include "landmarc/dds/service_main.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <charconv>

#include "landmarc/evaluation.hpp"

namespace landmarc::locator_service {

namespace fdds = eprosima::fastdds::dds;

void add_locator_options(CLI::App& app, LocatorOptions& o) {
  obs::add_http_options(app, o.http, -1);
  app.add_option("--k", o.k, "Nearest reference tags used (default: the site's k)")
      ->check(CLI::Range(1, kMaxK));
  app.add_option("--strength", o.strength,
                 "Ownership strength on landmarc/locations: subscribers follow the strongest "
                 "live locator per tag")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--shard", o.shard,
                 "i/N: serve only tags whose FNV-1a hash of tag_id modulo N is i")
      ->capture_default_str();
  app.add_option("--wait-calibration", o.wait_calibration_s,
                 "Seconds a window waits for the calibration epoch it was computed with")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
}

std::uint64_t shard_hash(std::string_view tag_id) {
  std::uint64_t h = 0xcbf29ce484222325ull;
  for (unsigned char c : tag_id) {
    h ^= c;
    h *= 0x100000001b3ull;
  }
  return h;
}

std::pair<std::uint32_t, std::uint32_t> parse_shard(const std::string& text) {
  const auto slash = text.find('/');
  std::uint32_t i = 0, n = 0;
  auto parse = [](std::string_view s, std::uint32_t& v) {
    auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    return !s.empty() && ec == std::errc() && p == s.data() + s.size();
  };
  if (slash == std::string::npos || !parse(std::string_view(text).substr(0, slash), i) ||
      !parse(std::string_view(text).substr(slash + 1), n) || n == 0 || i >= n)
    throw dds::ConfigError(fmt::format("--shard: '{}' is not i/N with 0 <= i < N", text));
  return {i, n};
}

LocatorService::LocatorService(const dds::CommonOptions& common, const LocatorOptions& options,
                               Site site)
    : common_(common), options_(options), site_(std::move(site)) {
  k_ = options_.k ? options_.k : site_.k;
  std::tie(shard_index_, shard_count_) = parse_shard(options_.shard);
  node_ = std::make_unique<dds::Node>(
      dds::NodeOptions{common_.domain, "landmarc-locator/" + common_.id, common_.transport});
  snapshots_ = node_->reader<bus::CalibrationSnapshotPubSubType>(dds::kCalibration);
  signals_ = node_->reader<bus::TrackingSignalsPubSubType>(dds::kSignals);
  const int strength = options_.strength;
  locations_ = node_->writer<LocationEstimatePubSubType>(
      dds::kLocations, [strength](fdds::DataWriterQos& q) {
        q.ownership_strength().value = static_cast<std::uint32_t>(strength);
      });
  health_ = std::make_unique<dds::HealthPublisher>(*node_, "locator", common_.id);
  observer_ = std::make_unique<obs::ServiceObserver>("locator", options_.http, [this] {
    const auto tick = last_tick_ns_.load();
    if (tick == 0 || dds::monotonic_ns() - tick > 5'000'000'000ull)
      return obs::Health{false, "worker loop not running"};
    if (signals_.matched() == 0)
      return obs::Health{false, fmt::format("no aggregator matched on {}", dds::kSignals.topic)};
    return obs::Health{true, fmt::format("{} estimates", counters_.estimates_out.load())};
  });
  observer_->on_scrape([this](obs::ServiceMetrics& m) {
    obs::mirror(m.detections_in(), counters_.vectors_in.load());
    obs::mirror(m.detections_rejected("no_calibration"), counters_.no_calibration.load());
    obs::mirror(m.detections_rejected("other_shard"), counters_.vectors_other_shard.load());
    obs::mirror(m.detections_rejected("snapshot_rejected"), counters_.snapshots_rejected.load());
    m.set_matched(std::string(dds::kSignals.topic), "reader", signals_.matched());
    m.set_matched(std::string(dds::kCalibration.topic), "reader", snapshots_.matched());
    m.set_matched(std::string(dds::kLocations.topic), "writer", locations_.matched());
  });
  estimate_.locator_id(common_.id);
  estimate_.algorithm("landmarc");
}

LocatorService::~LocatorService() {
  health_.reset();
  node_.reset();
}

void LocatorService::on_snapshot(const bus::CalibrationSnapshot& s) {
  counters_.snapshots_in.fetch_add(1, std::memory_order_relaxed);
  const auto& ids = s.reader_ids();
  bool readers_match = ids.size() == site_.reader_count();
  for (std::size_t r = 0; readers_match && r < ids.size(); ++r)
    readers_match = ids[r].to_string() == site_.readers[r].id;
  if (!readers_match) {
    counters_.snapshots_rejected.fetch_add(1);
    spdlog::error(
        "calibration epoch {} from {}: its readers differ from site '{}' (same site "
        "file on every service?); ignored",
        s.epoch(), s.aggregator_id().to_string(), site_.name);
    return;
  }
  std::vector<std::pair<std::uint32_t, const bus::ReferenceVector*>> rows;
  for (const auto& ref : s.references()) {
    auto j = site_.reference_index(ref.tag_id().to_string());
    if (!j || ref.theta().size() != site_.reader_count()) {
      counters_.snapshots_rejected.fetch_add(1);
      spdlog::error(
          "calibration epoch {}: reference tag '{}' unknown or of the wrong length; "
          "ignored",
          s.epoch(), ref.tag_id().to_string());
      return;
    }
    rows.emplace_back(*j, &ref);
  }
  // Candidates in site order: ties between equal distances go to the earlier tag.
  std::sort(rows.begin(), rows.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  ReferenceSet refs;
  const auto m = static_cast<Eigen::Index>(rows.size());
  refs.signals.resize(m, static_cast<Eigen::Index>(site_.reader_count()));
  refs.positions.resize(m, 3);
  for (Eigen::Index i = 0; i < m; ++i) {
    const auto& [j, ref] = rows[static_cast<std::size_t>(i)];
    refs.site_index.push_back(j);
    for (std::size_t r = 0; r < site_.reader_count(); ++r)
      refs.signals(i, static_cast<Eigen::Index>(r)) = ref->theta()[r];
    refs.positions.row(i) = site_.reference_tags[j].position->transpose();
  }
  calibrations_[s.epoch()] = std::make_shared<const LandmarcLocator>(k_, std::move(refs));
  while (calibrations_.size() > 64) calibrations_.erase(calibrations_.begin());
  // Windows that waited for this epoch can go now.
  while (!pending_.empty() && try_locate(pending_.front().signals, false)) pending_.pop_front();
}

void LocatorService::on_signals(const bus::TrackingSignals& s) {
  counters_.signals_in.fetch_add(1, std::memory_order_relaxed);
  counters_.vectors_in.fetch_add(s.tags().size(), std::memory_order_relaxed);
  // Keep window order: nothing overtakes a window that is still waiting.
  if (!pending_.empty() || !try_locate(s, false)) {
    pending_.push_back({s, std::chrono::steady_clock::now()});
    if (pending_.size() > 4096) {
      try_locate(pending_.front().signals, true);
      pending_.pop_front();
    }
  }
}

bool LocatorService::try_locate(const bus::TrackingSignals& s, bool force) {
  if (calibrations_.empty()) {
    if (!force) return false;
    counters_.no_calibration.fetch_add(s.tags().size());
    return true;
  }
  if (!s.tumbling()) {  // sliding: the newest calibration is the right one
    locate(s, *calibrations_.rbegin()->second);
    return true;
  }
  if (auto it = calibrations_.find(s.calibration_epoch()); it != calibrations_.end()) {
    locate(s, *it->second);
    return true;
  }
  if (!force && calibrations_.rbegin()->first < s.calibration_epoch()) return false;
  // The exact epoch is no longer (or never will be) here: the newest is the
  // best available; counted so that an inexact answer is visible.
  counters_.stale_calibration.fetch_add(s.tags().size());
  spdlog::warn("window {}: calibration epoch {} unavailable, using epoch {}", s.window_index(),
               s.calibration_epoch(), calibrations_.rbegin()->first);
  locate(s, *calibrations_.rbegin()->second);
  return true;
}

void LocatorService::locate(const bus::TrackingSignals& s, const LandmarcLocator& locator) {
  const auto readers = static_cast<Eigen::Index>(site_.reader_count());
  std::vector<std::size_t> mine;
  mine.reserve(s.tags().size());
  for (std::size_t c = 0; c < s.tags().size(); ++c) {
    const auto& t = s.tags()[c];
    if (t.values().size() != site_.reader_count()) continue;
    if (shard_count_ > 1 &&
        shard_hash(std::string_view(t.tag_id().c_str(), t.tag_id().size())) % shard_count_ !=
            shard_index_) {
      counters_.vectors_other_shard.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    mine.push_back(c);
  }
  if (mine.empty() || locator.reference_count() == 0) return;
  Eigen::MatrixXd vectors(readers, static_cast<Eigen::Index>(mine.size()));
  for (std::size_t i = 0; i < mine.size(); ++i)
    vectors.col(static_cast<Eigen::Index>(i)) =
        Eigen::Map<const Eigen::VectorXd>(s.tags()[mine[i]].values().data(), readers);
  std::vector<Location> out(mine.size());
  locator.locate_batch(vectors, out);
  const auto& refs = locator.references();
  for (std::size_t i = 0; i < mine.size(); ++i) {
    const auto& t = s.tags()[mine[i]];
    const auto& loc = out[i];
    estimate_.tag_id(t.tag_id());
    estimate_.position().x(loc.position.x());
    estimate_.position().y(loc.position.y());
    estimate_.position().z(loc.position.z());
    estimate_.stamp_ns(dds::to_stamp_ns(t.time_s()));
    auto& nb = estimate_.neighbors();
    nb.clear();
    for (int n = 0; n < loc.count; ++n) nb.push_back(site_.reference_tags[loc.neighbors[n]].id);
    (void)refs;
    locations_.write(estimate_);
  }
  counters_.estimates_out.fetch_add(mine.size(), std::memory_order_relaxed);
  observer_->metrics().estimates_published(mine.size());
  if (!s.tumbling() && s.ingest_ns()) {
    const auto us = (dds::monotonic_ns() - s.ingest_ns()) / 1000;
    if (latency_samples_us_.size() < 4'000'000)
      latency_samples_us_.push_back(
          static_cast<std::uint32_t>(std::min<std::uint64_t>(us, UINT32_MAX)));
    observer_->metrics().estimate_latency().Observe(static_cast<double>(us) / 1e6);
  }
}

std::pair<double, double> LocatorService::latency_us() const {
  if (latency_samples_us_.empty()) return {0, 0};
  std::vector<double> v(latency_samples_us_.begin(), latency_samples_us_.end());
  return {percentile(v, 0.5), percentile(v, 0.99)};
}

void LocatorService::tick() {
  last_tick_ns_ = dds::monotonic_ns();
  observer_->metrics().queue_depth("pending_windows").Set(static_cast<double>(pending_.size()));
  const auto now = std::chrono::steady_clock::now();
  const auto limit = std::chrono::duration<double>(options_.wait_calibration_s);
  while (!pending_.empty() && now - pending_.front().since > limit) {
    spdlog::warn("window {} waited {} s for calibration epoch {}",
                 pending_.front().signals.window_index(), options_.wait_calibration_s,
                 pending_.front().signals.calibration_epoch());
    try_locate(pending_.front().signals, true);
    pending_.pop_front();
  }
  health_->maybe_publish(
      counters_.estimates_out.load(),
      counters_.no_calibration.load() + counters_.stale_calibration.load(),
      fmt::format("shard {}, strength {}: {} estimates, calibration epoch {}", options_.shard,
                  options_.strength, counters_.estimates_out.load(),
                  calibrations_.empty() ? 0 : calibrations_.rbegin()->first));
}

int LocatorService::run(dds::StopSource& stop) {
  dds::Dispatcher dispatcher;
  stop.on_stop([&dispatcher] { dispatcher.stop(); });
  // Snapshots first in every round, so a window never waits for an epoch
  // that is already in the reader's queue.
  auto drain_all = [this] {
    snapshots_.drain([this](const bus::CalibrationSnapshot& s, const auto&) { on_snapshot(s); });
    signals_.drain([this](const bus::TrackingSignals& s, const auto&) { on_signals(s); });
  };
  dispatcher.add(snapshots_.get(), drain_all);
  dispatcher.add(signals_.get(), drain_all);
  spdlog::info("locating site '{}' with k={} as '{}' (shard {}, strength {}) on domain {}",
               site_.name, k_, common_.id, options_.shard, options_.strength, common_.domain);
  observer_->start();
  dispatcher.run(std::chrono::milliseconds(50), [this] { tick(); });
  observer_->stop();
  drain_all();
  while (!pending_.empty()) {
    try_locate(pending_.front().signals, true);
    pending_.pop_front();
  }
  locations_.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(2, 0));
  const auto [p50, p99] = latency_us();
  spdlog::info(
      "stopped: {} signal samples ({} vectors), {} estimates published, {} without "
      "calibration, {} with a newer epoch; sliding latency p50 {:.0f} us p99 {:.0f} us "
      "over {} samples; peak RSS {} KiB",
      counters_.signals_in.load(), counters_.vectors_in.load(), counters_.estimates_out.load(),
      counters_.no_calibration.load(), counters_.stale_calibration.load(), p50, p99,
      latency_samples_us_.size(), dds::peak_rss_kib());
  return dds::kExitOk;
}

int locator_main(int argc, char** argv) {
  return dds::service_main<LocatorService, LocatorOptions>(
      argc, argv, "LANDMARC locator: publishes tag positions on landmarc/locations",
      "landmarc-locator", "locator", add_locator_options);
}

}  // namespace landmarc::locator_service
