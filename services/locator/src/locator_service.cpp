#include "landmarc/locator_service/locator_service.hpp"
#include "landmarc/dds/service_host.hpp"
#include "landmarc/dds/service_main.hpp"
#include "landmarc/dds/topics.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include <signal.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>

#include "landmarc/cli_checks.hpp"
#include "landmarc/evaluation.hpp"
#include "landmarc/input_limits.hpp"

namespace landmarc::locator_service {

namespace fdds = eprosima::fastdds::dds;

namespace {

// Set by SIGCONT: the process was stopped, perhaps longer than its lease.
std::atomic<bool> g_continued{false};
void on_sigcont(int) { g_continued.store(true); }

}  // namespace

void LocatorService::ObservedListener::on_subscription_matched(
    fdds::DataReader*, const fdds::SubscriptionMatchedStatus& s) {
  matched_.store(s.current_count, std::memory_order_relaxed);
  if (s.current_count_change >= 0) return;
  std::lock_guard lock(mutex_);
  lost_.push_back(writer_key(s.last_publication_handle));
}

void LocatorService::ObservedListener::on_data_available(fdds::DataReader* reader) {
  // Taken without mutex_ held: two DDS threads may deliver at once, each
  // holding the reader's own lock.
  LocationEstimate e;
  fdds::SampleInfo info;
  std::vector<Observed> taken;
  while (reader->take_next_sample(&e, &info) == eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK)
    if (info.valid_data)
      taken.push_back({e.tag_id(),
                       e.locator_id() == own_id_ ? std::string() : e.locator_id().to_string(),
                       e.stamp_ns(), writer_key(info.publication_handle)});
  if (taken.empty()) return;
  std::lock_guard lock(mutex_);
  observed_.insert(observed_.end(), std::make_move_iterator(taken.begin()),
                   std::make_move_iterator(taken.end()));
}

std::vector<failover::WriterKey> LocatorService::ObservedListener::take_lost() {
  std::lock_guard lock(mutex_);
  return std::exchange(lost_, {});
}

std::vector<LocatorService::Observed> LocatorService::ObservedListener::take_observed() {
  std::lock_guard lock(mutex_);
  return std::exchange(observed_, {});
}

namespace {

// A number in [lo, hi] (a whole one if `whole`), with a message that names
// the bounds as written and the value given; NaN and infinities refused.
CLI::Validator within(double lo, double hi, bool whole, std::string name) {
  return CLI::Validator(
      [=](std::string& input) -> std::string {
        double v = 0;
        if (!CLI::detail::lexical_cast(input, v) || !std::isfinite(v))
          return fmt::format("'{}' is not a {}", input, whole ? "whole number" : "finite number");
        if (whole && v != std::floor(v)) return fmt::format("'{}' is not a whole number", input);
        if (v < lo || v > hi) return fmt::format("must be from {} to {}, got {}", lo, hi, input);
        return {};
      },
      std::move(name));
}

}  // namespace

void add_locator_options(CLI::App& app, LocatorOptions& o) {
  obs::add_http_options(app, o.http, -1);
  app.add_option("--k", o.k, "Nearest reference tags used (default: the site's k)")
      ->check(within(1, kMaxK, true, fmt::format("1..{}", kMaxK)));
  app.add_option("--algorithm", o.algorithm,
                 "Locator algorithm (default: the site's locator.algorithm, else landmarc): " +
                     algorithms::algorithm_names())
      ->check([](const std::string& name) {
        const auto* a = algorithms::find_algorithm(name);
        if (!a) return "unknown algorithm '" + name + "'";
        return a->offline_only ? "'" + name + "' revises a whole run: offline only" : std::string();
      });
  app.add_option("--strength", o.strength,
                 "Ownership strength on landmarc/locations: subscribers follow the strongest "
                 "live locator per tag")
      ->capture_default_str()
      ->check(within(0, 2147483647, true, "0..2^31-1"));
  app.add_option("--shard", o.shard,
                 "i/N: serve only tags whose FNV-1a hash of tag_id modulo N is i")
      ->capture_default_str()
      ->check([](const std::string& text) {
        try {
          parse_shard(text);
          return std::string();
        } catch (const dds::ConfigError&) {
          return fmt::format("'{}' is not i/N with 0 <= i < N", text);
        }
      });
  app.add_option("--wait-calibration", o.wait_calibration_s,
                 "Seconds a window waits for the calibration epoch it was computed with")
      ->capture_default_str()
      ->check(cli_checks::NonNegative);
  app.add_option("--lease", o.lease_s,
                 "Participant lease in seconds: how soon subscribers drop a crashed locator and "
                 "follow the standby")
      ->capture_default_str()
      ->check(within(0.2, 300, false, "0.2..300"));
  app.add_option("--replace", o.replace,
                 "Planned swap: take over from the running locator with this --id without a gap "
                 "or a duplicate; it exits once this instance publishes (docs/services.md)");
  app.add_option("--handover-timeout", o.handover_timeout_s,
                 "Seconds a swap step may wait for the other locator before it is given up")
      ->capture_default_str()
      ->check(cli_checks::Positive);
  app.add_option("--threads", o.threads, "Locator threads (default 0: the machine's cores)")
      ->check(within(0, 1024, true, "0..1024"));
  app.add_option("--writers", o.writers,
                 "DataWriters of landmarc/locations the tags are split over (default 0: one per "
                 "12,500 tracking tags this shard serves, at most 16)")
      ->check(within(0, LocationsWriters::kMaxWriters, true, "0..16"));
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
    : common_(common),
      options_(options),
      site_(std::move(site)),
      pool_(std::make_unique<WorkerPool>(options_.threads)) {
  k_ = options_.k ? options_.k : site_.k;
  const auto& name = options_.algorithm.empty() ? site_.algorithm : options_.algorithm;
  if (const auto* a = algorithms::find_algorithm(name); a && a->offline_only)
    throw std::invalid_argument("algorithm '" + name + "' revises a whole run: offline only");
  algorithm_ = algorithms::make_locator(name, {k_, &site_, pool_.get()});
  std::tie(shard_index_, shard_count_) = parse_shard(options_.shard);
  writer_count_ =
      LocationsWriters::count_for(site_.tracking_tags.size() / shard_count_, options_.writers);
  // Fast DDS 2.9 hands a tag to the standby only once the owner's writer is
  // gone (not when its liveliness lapses), so a crashed locator must be
  // dropped fast: its participant lease is short.
  host_ = std::make_unique<dds::ServiceHost>(dds::HostOptions{
      {common_.domain, "landmarc-locator/" + common_.id, common_.transport, options_.lease_s},
      "locator",
      common_.id,
      options_.http});
  auto& node = host_->node();
  snapshots_ = node.reader<bus::CalibrationSnapshotPubSubType>(dds::kCalibration);
  signals_ = node.reader<bus::TrackingSignalsPubSubType>(dds::kSignals);
  if (options_.replace == common_.id)
    throw dds::ConfigError(fmt::format("--replace: '{}' is this instance's own --id", common_.id));
  handover_in_ = node.reader<bus::LocatorHandoverPubSubType>(dds::kHandover);
  handover_out_ = node.writer<bus::LocatorHandoverPubSubType>(dds::kHandover);
  swap_config_ = {common_.id, options_.replace, options_.shard, options_.strength,
                  std::chrono::duration_cast<swap::Clock::duration>(
                      std::chrono::duration<double>(options_.handover_timeout_s))};
  // A starting locator first watches for one that publishes its shard
  // already (a restarted owner and its standby): two lease periods, at
  // least a second, so discovery and the durable last estimates arrive.
  swap_config_.discover = std::chrono::duration_cast<swap::Clock::duration>(
      std::chrono::duration<double>(std::max(1.0, 2 * options_.lease_s)));
  const auto lease = std::chrono::duration<double>(options_.lease_s);
  ledger_ = failover::Ledger<LocationEstimate>(
      {std::chrono::duration_cast<failover::Clock::duration>(6 * lease + std::chrono::seconds(1)),
       std::chrono::duration_cast<failover::Clock::duration>(lease / 2), std::size_t{1} << 18});
  // Only this shard's locators' estimates: those of other shards are of no
  // use to the ledger, and acknowledging them slowed every shard's writes.
  observed_ =
      node.reader<LocationEstimatePubSubType>(dds::kLocations, [this](fdds::DataReaderQos& q) {
        q.properties().properties().emplace_back(
            "partitions", LocationsWriters::shard_partition(shard_index_, shard_count_));
      });
  observed_listener_.set_own_id(common_.id);
  if (observed_.get()->set_listener(&observed_listener_,
                                    fdds::StatusMask::subscription_matched()
                                        << fdds::StatusMask::data_available()) !=
      eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK)
    throw dds::ConfigError("landmarc/locations: cannot watch its writers");
  struct sigaction action {};
  action.sa_handler = on_sigcont;
  sigemptyset(&action.sa_mask);
  action.sa_flags = SA_RESTART;
  if (sigaction(SIGCONT, &action, nullptr) != 0)
    throw dds::ConfigError(fmt::format("SIGCONT handler: {}", std::strerror(errno)));
  // Joining a swap, the writer waits for the old instance's strength.
  swap_ = swap::initial_state(swap_config_);
  shared_role_.set(swap_.role);
  if (swap_.has_writer) create_locations_writer(swap_.strength);
  host_->observe([this] {
    const auto tick = last_tick_ns_.load();
    if (tick == 0 || dds::monotonic_ns() - tick > 5'000'000'000ull)
      return obs::Health{false, "worker loop not running"};
    if (signals_.matched() == 0)
      return obs::Health{false, fmt::format("no aggregator matched on {}", dds::kSignals.topic)};
    if (shared_role_.get() == swap::Role::Joining)
      return obs::Health{true, "joining: not publishing yet (a swap or a reclaim)"};
    return obs::Health{true, fmt::format("{} estimates", counters_.estimates_out.load())};
  });
  host_->observer().watch_output("estimates out",
                                 [this] { return counters_.estimates_out.load(); });
  stages_ = std::make_unique<obs::StageMetrics>(host_->observer().metrics());
  host_->observer().on_scrape([this](obs::ServiceMetrics& m) {
    obs::mirror(m.detections_in(), counters_.vectors_in.load());
    obs::mirror(m.detections_rejected("no_calibration"),
                counters_.no_calibration.load() + counters_.no_run_calibration.load());
    obs::mirror(m.detections_rejected("other_shard"), counters_.vectors_other_shard.load());
    obs::mirror(m.detections_rejected("snapshot_rejected"), counters_.snapshots_rejected.load());
    m.set_matched(std::string(dds::kSignals.topic), "reader", signals_.matched());
    stages_->mirror("queue_wait", counters_.stage_queue_wait);
    stages_->mirror("calibrate", counters_.stage_calibrate);
    stages_->mirror("locate", counters_.stage_locate);
    stages_->mirror("publish", counters_.stage_publish);
    m.queue_depth("signals_unread").Set(static_cast<double>(signals_unread_.load()));
    m.set_matched(std::string(dds::kCalibration.topic), "reader", snapshots_.matched());
    m.set_matched(std::string(dds::kLocations.topic), "writer", locations_matched_.load());
    // The failover reader: the writers of this shard's locators it hears.
    m.set_matched(std::string(dds::kLocations.topic), "reader", observed_listener_.matched());
  });
  estimate_.locator_id(common_.id);
  estimate_.algorithm(std::string(algorithm_->name()));
}

void LocatorService::create_locations_writer(int strength) {
  locations_.create(host_->node(), strength, writer_count_,
                    LocationsWriters::shard_partition(shard_index_, shard_count_));
  for (const auto& key : locations_.keys()) own_writers_.insert(key);
}

void LocatorService::drop_locations_writer() {
  if (!locations_.exists()) return;
  locations_matched_ = 0;
  if (!locations_.drop()) spdlog::error("landmarc/locations: an old writer could not be deleted");
}

void LocatorService::on_observed(const Observed& o) {
  ledger_.observed(o.tag_id.to_string(), o.stamp_ns, o.writer, std::chrono::steady_clock::now());
  if (swap_.discovering && !o.other_locator.empty() && serves(o.tag_id))
    publisher_seen_ = o.other_locator;
}

void LocatorService::observe_taken() {
  for (const auto& o : observed_listener_.take_observed()) on_observed(o);
}

void LocatorService::take_over_lost_owners() {
  const auto now = std::chrono::steady_clock::now();
  observe_taken();
  for (const auto& key : observed_listener_.take_lost())
    if (!own_writers_.count(key)) ledger_.writer_lost(key, now);
  if (!ledger_.has_gaps()) return;
  const auto due = ledger_.due(now);
  if (due.empty()) return;
  std::size_t sent = 0;
  std::set<std::string> tags;
  std::optional<swap::SampleId> window;  // of the last estimate sent
  for (const auto& k : due) {
    // Only what this instance may publish now (not while joining, not past
    // a swap boundary that is the other side's).
    if (!locations_.exists() || swap_.role == swap::Role::Joining ||
        !swap::may_publish(swap_, k.sample))
      continue;
    // Oldest first, one window at a time: a tag's next estimate must not
    // replace the one before untaken (one sample per tag).
    if (window &&
        (window->incarnation != k.sample.incarnation || window->sequence != k.sample.sequence))
      wait_for_subscribers_to_take();
    window = k.sample;
    if (!locations_.write(k.estimate)) {
      counters_.write_failures.fetch_add(1);
      continue;
    }
    ++sent;
    tags.insert(k.tag);
  }
  if (sent == 0) return;
  // These estimates are of other windows: the next chunk of signals waits
  // for them to be taken, whatever window it is of.
  last_written_window_.reset();
  counters_.taken_over.fetch_add(sent);
  counters_.estimates_out.fetch_add(sent);
  host_->observer().metrics().estimates_published(sent);
  spdlog::info("took over {} estimate(s) of {} tag(s) that a lost locator had not published", sent,
               tags.size());
}

void LocatorService::check_resumed() {
  // Only SIGCONT: a worker round that takes long (a big site) is no pause,
  // and subscribers drop a participant only when its DDS threads stop too.
  if (!g_continued.exchange(false)) return;
  auto step = swap::on_resumed(swap_, swap_config_);
  if (!step.effects.drop_writer && step.state.role == swap_.role) return;
  publisher_seen_.clear();
  held_.clear();
  apply(std::move(step));
}

LocatorService::~LocatorService() = default;

std::optional<ReferenceSet> reference_set_of(const Site& site, const bus::CalibrationSnapshot& s,
                                             std::string& error) {
  const auto& ids = s.reader_ids();
  bool readers_match = ids.size() == site.reader_count();
  for (std::size_t r = 0; readers_match && r < ids.size(); ++r)
    readers_match = ids[r].to_string() == site.readers[r].id;
  if (!readers_match) {
    error = fmt::format(
        "calibration epoch {} from {}: its readers differ from site '{}' (same site file on "
        "every service?)",
        s.epoch(), escape_for_log(s.aggregator_id().to_string()), site.name);
    return std::nullopt;
  }
  std::vector<std::pair<std::uint32_t, const bus::ReferenceVector*>> rows;
  for (const auto& ref : s.references()) {
    auto j = site.reference_index(ref.tag_id().to_string());
    if (!j || ref.theta().size() != site.reader_count()) {
      error = fmt::format("calibration epoch {}: reference tag '{}' unknown or of the wrong length",
                          s.epoch(), escape_for_log(ref.tag_id().to_string()));
      return std::nullopt;
    }
    rows.emplace_back(*j, &ref);
  }
  // Candidates in site order: ties between equal distances go to the earlier tag.
  std::sort(rows.begin(), rows.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  ReferenceSet refs;
  const auto m = static_cast<Eigen::Index>(rows.size());
  refs.signals.resize(m, static_cast<Eigen::Index>(site.reader_count()));
  refs.positions.resize(m, 3);
  for (Eigen::Index i = 0; i < m; ++i) {
    const auto& [j, ref] = rows[static_cast<std::size_t>(i)];
    refs.site_index.push_back(j);
    for (std::size_t r = 0; r < site.reader_count(); ++r)
      refs.signals(i, static_cast<Eigen::Index>(r)) = ref->theta()[r];
    refs.positions.row(i) = site.reference_tags[j].position->transpose();
  }
  return refs;
}

void LocatorService::on_snapshot(const bus::CalibrationSnapshot& s) {
  counters_.snapshots_in.fetch_add(1, std::memory_order_relaxed);
  std::optional<obs::StageTimer> calibrating(std::in_place, counters_.stage_calibrate, 1);
  std::string error;
  auto refs = reference_set_of(site_, s, error);
  if (!refs) {
    counters_.snapshots_rejected.fetch_add(1);
    spdlog::error("{}; ignored", error);
    return;
  }
  auto calibration = algorithm_->calibrate(std::move(*refs));
  const std::size_t bytes = calibration->memory_bytes();
  if (!calibrations_.has_run(s.incarnation()))
    spdlog::info("calibration from aggregator run {} ('{}'), epoch {}, {:.1f} MB", s.incarnation(),
                 escape_for_log(s.aggregator_id().to_string()), s.epoch(),
                 static_cast<double>(bytes) / 1e6);
  calibrations_.add(s.incarnation(), s.epoch(), std::move(calibration), bytes);
  calibrating.reset();
  // Windows that waited for this epoch can go now.
  drain_pending(false);
}

void LocatorService::drain_pending(bool force) {
  const bool was_paced = std::exchange(paced_, true);
  while (!pending_.empty() && try_locate(pending_.front().signals, force)) pop_pending();
  paced_ = was_paced;
}

void LocatorService::on_signals(const bus::TrackingSignals& s) {
  counters_.signals_in.fetch_add(1, std::memory_order_relaxed);
  counters_.vectors_in.fetch_add(s.tags().size(), std::memory_order_relaxed);
  if (!seen_.first_time(s.incarnation(), s.sequence_number())) {
    counters_.duplicate_samples.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  if (s.incarnation() != last_incarnation_ || s.sequence_number() > last_sequence_) {
    // Sliding samples are numbered one by one; tumbling ones by window and
    // chunk (a window without tracking tags has no sample at all).
    std::uint64_t missing = 0;
    if (s.incarnation() == last_incarnation_ && !s.tumbling())
      missing = s.sequence_number() - last_sequence_ - 1;
    else if (s.incarnation() == last_incarnation_)
      missing =
          s.window_index() == last_window_
              ? s.chunk() - std::min(s.chunk(), last_chunk_ + 1)
              : s.chunk() + (last_chunk_count_ - std::min(last_chunk_count_, last_chunk_ + 1));
    if (missing) {
      counters_.sequence_gaps.fetch_add(missing);
      spdlog::warn("{} signals samples before window {} chunk {} of aggregator {} never arrived",
                   missing, s.window_index(), s.chunk(),
                   escape_for_log(s.aggregator_id().to_string()));
    }
    previous_sequence_ = s.incarnation() == last_incarnation_ ? last_sequence_ : 0;
    last_incarnation_ = s.incarnation();
    last_sequence_ = s.sequence_number();
    last_window_ = s.window_index();
    last_chunk_ = s.chunk();
    last_chunk_count_ = s.chunk_count();
  }
  auto step = swap::on_sample(swap_, {s.incarnation(), s.sequence_number()});
  swap_ = std::move(step.state);
  if (step.use == swap::SampleUse::Hold) {
    // Bounded: the old instance answers within a handover timeout, and only
    // the samples from its boundary on are needed.
    held_.push_back(s);
    expect_tags_of(s);
    if (held_.size() > 1024) held_.pop_front();
    return;
  }
  if (step.use == swap::SampleUse::ExpectAndLocate) expect_tags_of(s);
  locate_when_calibrated(s);
}

void LocatorService::expect_tags_of(const bus::TrackingSignals& s) {
  for (const auto& t : s.tags())
    if (serves(t.tag_id())) expected_tags_.insert(t.tag_id().to_string());
}

void LocatorService::locate_when_calibrated(const bus::TrackingSignals& s) {
  // Keep window order: nothing overtakes a window that is still waiting.
  if (!pending_.empty() || !try_locate(s, false)) {
    pending_.push_back({s, std::chrono::steady_clock::now()});
    if (pending_.size() > 4096) {
      try_locate(pending_.front().signals, true);
      pop_pending();
    }
  }
}

bool LocatorService::try_locate(const bus::TrackingSignals& s, bool force) {
  if (calibrations_.empty()) {
    if (!force) return false;
    counters_.no_calibration.fetch_add(s.tags().size());
    return true;
  }
  // Tumbling: the exact epoch; sliding: the newest of the window's run.
  using History = decltype(calibrations_);
  const auto found =
      calibrations_.find(s.incarnation(), s.calibration_epoch(), s.tumbling(), force);
  switch (found.outcome) {
    case History::Outcome::Wait:
      return false;
    case History::Outcome::None:
      // Never another run's snapshot: its epochs are numbered independently.
      counters_.no_run_calibration.fetch_add(s.tags().size());
      spdlog::warn("window {}: no calibration of aggregator run {} arrived; dropped",
                   s.window_index(), s.incarnation());
      return true;
    case History::Outcome::Newer:
      // The exact epoch is no longer (or never will be) here: the newest of
      // the same run is the best available; counted so that an inexact
      // answer is visible.
      counters_.stale_calibration.fetch_add(s.tags().size());
      spdlog::warn("window {}: calibration epoch {} unavailable, using epoch {}", s.window_index(),
                   s.calibration_epoch(), found.epoch);
      break;
    case History::Outcome::Exact:
      break;
  }
  locate(s, **found.value);
  return true;
}

void LocatorService::locate(const bus::TrackingSignals& s,
                            const algorithms::Calibration& calibration) {
  const auto readers = static_cast<Eigen::Index>(site_.reader_count());
  std::vector<std::size_t> mine;
  mine.reserve(s.tags().size());
  for (std::size_t c = 0; c < s.tags().size(); ++c) {
    const auto& t = s.tags()[c];
    if (t.values().size() != site_.reader_count()) continue;
    if (!serves(t.tag_id())) {
      counters_.vectors_other_shard.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    mine.push_back(c);
  }
  if (mine.empty() || calibration.reference_count() == 0) return;
  if (!swap::may_publish(swap_, {s.incarnation(), s.sequence_number()})) {
    counters_.vectors_handed_over.fetch_add(mine.size(), std::memory_order_relaxed);
    return;
  }
  Eigen::MatrixXd vectors(readers, static_cast<Eigen::Index>(mine.size()));
  for (std::size_t i = 0; i < mine.size(); ++i)
    vectors.col(static_cast<Eigen::Index>(i)) =
        Eigen::Map<const Eigen::VectorXd>(s.tags()[mine[i]].values().data(), readers);
  std::vector<algorithms::TagTime> ids;
  ids.reserve(mine.size());
  for (std::size_t c : mine) {
    const auto& id = s.tags()[c].tag_id();
    ids.push_back({std::string_view(id.c_str(), id.size()), s.tags()[c].time_s()});
  }
  std::vector<algorithms::Fix> out(mine.size());
  {
    obs::StageTimer locating(counters_.stage_locate, mine.size());
    algorithm_->locate(calibration, vectors, ids, out);
  }
  obs::StageTimer publishing(counters_.stage_publish, mine.size());
  // landmarc/locations keeps one sample per tag: in a burst, this window's
  // estimates would replace the last window's before subscribers took them.
  // A window's chunks hold distinct tags, so only a new window waits.
  const std::optional<WindowId> window =
      s.tumbling() ? std::optional<WindowId>(WindowId{s.incarnation(), s.window_index()})
                   : std::nullopt;
  if (paced() && (!window || window != last_written_window_)) wait_for_subscribers_to_take();
  last_written_window_ = window;
  std::size_t written = 0;
  const auto kept_at = std::chrono::steady_clock::now();
  for (std::size_t i = 0; i < mine.size(); ++i) {
    const auto& t = s.tags()[mine[i]];
    const auto& loc = out[i].location;
    estimate_.tag_id(t.tag_id());
    estimate_.position().x(loc.position.x());
    estimate_.position().y(loc.position.y());
    estimate_.position().z(loc.position.z());
    estimate_.stamp_ns(dds::to_stamp_ns(t.time_s()));
    const double error_m = out[i].error_m;
    estimate_.error_m(std::isfinite(error_m) && error_m >= 0 ? error_m : -1.0);
    auto& nb = estimate_.neighbors();
    nb.clear();
    for (int n = 0; n < loc.count; ++n) nb.push_back(site_.reference_tags[loc.neighbors[n]].id);
    if (!locations_.write(estimate_)) {
      // Not published, so not counted as out (nor as expected-and-done).
      if (counters_.write_failures.fetch_add(1) == 0)
        spdlog::error("landmarc/locations: the writer refused the estimate of tag '{}'",
                      escape_for_log(t.tag_id().to_string()));
      continue;
    }
    ++written;
    ledger_.kept(t.tag_id().to_string(), estimate_.stamp_ns(),
                 {s.incarnation(), s.sequence_number()}, estimate_, kept_at);
    if (swap_.taking_over) expected_tags_.erase(t.tag_id().to_string());
  }
  counters_.estimates_out.fetch_add(written, std::memory_order_relaxed);
  // Our own estimates came back through observed_ during the writes: hand
  // them to the ledger now, so a locator behind by several windows holds one
  // window of them, not all (1 M records, 264 MB on the live warehouse).
  observe_taken();
  last_estimate_wall_ns_ = dds::wall_ns();
  host_->observer().metrics().estimates_published(written);
  if (!s.tumbling() && s.ingest_ns()) {
    const auto us = (dds::monotonic_ns() - s.ingest_ns()) / 1000;
    if (latency_samples_us_.size() < 4'000'000)
      latency_samples_us_.push_back(
          static_cast<std::uint32_t>(std::min<std::uint64_t>(us, UINT32_MAX)));
    host_->observer().metrics().estimate_latency().Observe(static_cast<double>(us) / 1e6);
  }
}

void LocatorService::pop_pending() {
  const auto& p = pending_.front();
  counters_.stage_queue_wait.add(std::chrono::steady_clock::now() - p.since,
                                 p.signals.tags().size());
  pending_.pop_front();
}

bool LocatorService::serves(const eprosima::fastrtps::fixed_string<64>& tag_id) const {
  return shard_count_ <= 1 ||
         shard_hash(std::string_view(tag_id.c_str(), tag_id.size())) % shard_count_ == shard_index_;
}

void LocatorService::send_handover(const swap::Outgoing& message) {
  const auto h = swap::to_message(swap_config_, swap_, message, locations_.matched());
  if (!handover_out_.write(h)) spdlog::error("handover message to '{}' not sent", message.to);
}

void LocatorService::apply(swap::Step step) {
  swap_ = std::move(step.state);
  auto& e = step.effects;
  for (const auto& n : e.notes) {
    const auto level = n.level == swap::Level::Info   ? spdlog::level::info
                       : n.level == swap::Level::Warn ? spdlog::level::warn
                                                      : spdlog::level::err;
    spdlog::log(level, "{}", n.text);
  }
  if (e.drop_writer) drop_locations_writer();
  if (e.create_writer) create_locations_writer(*e.create_writer);
  if (!swap_.taking_over) expected_tags_.clear();
  shared_role_.set(swap_.role);
  for (const auto& m : e.send) send_handover(m);
  if (e.activate) {
    auto held = std::move(held_);
    held_.clear();
    const bool was_paced = std::exchange(paced_, true);
    for (const auto& s : held) locate_when_calibrated(s);
    paced_ = was_paced;
  }
  if (e.exit_code) exit_code_ = *e.exit_code;
  if (e.stop && stop_) stop_->request_stop();
}

void LocatorService::wait_for_subscribers_to_take() {
  if (!locations_.exists()) return;
  // Bounded: a subscriber that stopped reading must not stall the locator.
  if (!locations_.wait_for_acknowledgments(eprosima::fastrtps::Duration_t(0, 500'000'000)))
    spdlog::debug("held windows: subscribers did not acknowledge within 0.5 s");
}

void LocatorService::on_handover(const bus::LocatorHandover& h) {
  std::vector<swap::SampleId> held;
  held.reserve(held_.size());
  for (const auto& s : held_) held.push_back({s.incarnation(), s.sequence_number()});
  apply(swap::on_message(swap_, swap_config_, h,
                         {std::chrono::steady_clock::now(),
                          {last_incarnation_, last_sequence_},
                          locations_.matched(),
                          held,
                          previous_sequence_}));
}

void LocatorService::handover_tick() {
  swap::TickContext c;
  c.now = std::chrono::steady_clock::now();
  c.new_session = dds::wall_ns();
  c.writer_matched = locations_.matched();
  c.expected_published = expected_tags_.empty();
  c.publisher_seen = publisher_seen_;
  c.calibrated = !calibrations_.empty();
  if (swap::wants_acknowledgment(swap_, swap_config_, c.now, c.expected_published))
    c.acknowledged =
        locations_.wait_for_acknowledgments(eprosima::fastrtps::Duration_t(0, 20'000'000));
  apply(swap::on_tick(swap_, swap_config_, c));
}

std::pair<double, double> LocatorService::latency_us() const {
  if (latency_samples_us_.empty()) return {0, 0};
  std::vector<double> v(latency_samples_us_.begin(), latency_samples_us_.end());
  return {percentile(v, 0.5), percentile(v, 0.99)};
}

void LocatorService::tick() {
  last_tick_ns_ = dds::monotonic_ns();
  check_resumed();
  if (locations_.exists()) locations_matched_ = locations_.matched();
  take_over_lost_owners();
  // MANUAL_BY_TOPIC liveliness: only a worker loop that runs keeps the
  // writers alive, so a subscriber that requests a lease sees a hung
  // process as not alive (DDS versions that move ownership on liveliness
  // then fail over from it).
  if (locations_.exists() && !locations_.assert_liveliness())
    spdlog::warn("landmarc/locations: liveliness not asserted; subscribers may drop this locator");
  handover_tick();
  host_->observer()
      .metrics()
      .queue_depth("pending_windows")
      .Set(static_cast<double>(pending_.size()));
  signals_unread_.store(signals_.get()->get_unread_count(), std::memory_order_relaxed);
  const auto now = std::chrono::steady_clock::now();
  const auto limit = std::chrono::duration<double>(options_.wait_calibration_s);
  if (!pending_.empty() && now - pending_.front().since > limit) {
    const bool was_paced = std::exchange(paced_, true);
    while (!pending_.empty() && now - pending_.front().since > limit) {
      spdlog::warn("window {} waited {} s for calibration epoch {}",
                   pending_.front().signals.window_index(), options_.wait_calibration_s,
                   pending_.front().signals.calibration_epoch());
      try_locate(pending_.front().signals, true);
      pop_pending();
    }
    paced_ = was_paced;
    drain_pending(false);  // windows behind it may have their epoch
  }
  host_->health().maybe_publish(
      counters_.estimates_out.load(),
      counters_.no_calibration.load() + counters_.no_run_calibration.load() +
          counters_.stale_calibration.load(),
      fmt::format("shard {}, strength {}: {} estimates, calibration epoch {}", options_.shard,
                  swap_.strength, counters_.estimates_out.load(), calibrations_.newest().second));
}

int LocatorService::run(dds::StopSource& stop) {
  // Snapshots first in every round, so a window never waits for an epoch
  // that is already in the reader's queue.
  stop_ = &stop;
  auto drain_all = [this] {
    check_resumed();
    observe_taken();
    snapshots_.drain([this](const bus::CalibrationSnapshot& s, const auto&) { on_snapshot(s); });
    signals_.drain([this](const bus::TrackingSignals& s, const auto&) { on_signals(s); });
    handover_in_.drain([this](const bus::LocatorHandover& h, const auto&) { on_handover(h); });
  };
  host_->on_data(snapshots_.get(), drain_all);
  host_->on_data(signals_.get(), drain_all);
  host_->on_data(handover_in_.get(), drain_all);
  spdlog::info(
      "locating site '{}' with {} k={} as '{}' (shard {}, strength {}, {} writer{}) on domain {}",
      site_.name, algorithm_->name(), k_, common_.id, options_.shard, options_.strength,
      writer_count_, writer_count_ == 1 ? "" : "s", common_.domain);
  host_->run(stop, std::chrono::milliseconds(50), [this] { tick(); });
  snapshots_.drain([this](const bus::CalibrationSnapshot& s, const auto&) { on_snapshot(s); });
  signals_.drain([this](const bus::TrackingSignals& s, const auto&) { on_signals(s); });
  drain_pending(true);
  if (!held_.empty())
    spdlog::warn("stopped while joining: {} held signals samples not published", held_.size());
  using eprosima::fastrtps::types::ReturnCode_t;
  if (locations_.exists() &&
      !locations_.wait_for_acknowledgments(eprosima::fastrtps::Duration_t(2, 0)))
    spdlog::warn("stopping: not every subscriber acknowledged the last estimates within 2 s");
  if (handover_out_.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(1, 0)) !=
      ReturnCode_t::RETCODE_OK)
    spdlog::warn("stopping: the last handover message was not acknowledged within 1 s");
  // Its own writers and those of the shard's other locators (a standby, a
  // swap peer): the failover reader hears no other shard.
  spdlog::info("failover reader: {} writer(s) of shard {} matched", observed_listener_.matched(),
               options_.shard);
  const auto [p50, p99] = latency_us();
  spdlog::info(
      "stopped: {} signal samples ({} vectors, {} missing samples, {} duplicates), {} estimates "
      "published "
      "({} of them a lost locator's), {} not written, {} left to a swap peer, {} without "
      "calibration, {} without one of their "
      "aggregator run, {} with a newer epoch; "
      "last estimate at "
      "wall {:.6f} s; sliding latency p50 "
      "{:.0f} us p99 {:.0f} us "
      "over {} samples; peak RSS {} KiB",
      counters_.signals_in.load(), counters_.vectors_in.load(), counters_.sequence_gaps.load(),
      counters_.duplicate_samples.load(), counters_.estimates_out.load(),
      counters_.taken_over.load(), counters_.write_failures.load(),
      counters_.vectors_handed_over.load(), counters_.no_calibration.load(),
      counters_.no_run_calibration.load(), counters_.stale_calibration.load(),
      static_cast<double>(last_estimate_wall_ns_) / 1e9, p50, p99, latency_samples_us_.size(),
      dds::peak_rss_kib());
  return exit_code_;
}

int locator_main(int argc, char** argv) {
  return dds::service_main<LocatorService, LocatorOptions>(
      argc, argv, "LANDMARC locator: publishes tag positions on landmarc/locations",
      "landmarc-locator", "locator", add_locator_options, dds::kLocatorTransport);
}

}  // namespace landmarc::locator_service
