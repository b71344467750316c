#include "landmarc/locator_service/locator_service.hpp"
#include "landmarc/dds/service_main.hpp"
#include "landmarc/dds/topics.hpp"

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
  app.add_option("--algorithm", o.algorithm,
                 "Locator algorithm (default: the site's locator.algorithm, else landmarc): " +
                     algorithms::algorithm_names())
      ->check([](const std::string& name) {
        return algorithms::find_algorithm(name) ? std::string()
                                                : "unknown algorithm '" + name + "'";
      });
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
  app.add_option("--lease", o.lease_s,
                 "Participant lease in seconds: how soon subscribers drop a crashed locator and "
                 "follow the standby")
      ->capture_default_str()
      ->check(CLI::Range(0.2, 300.0));
  app.add_option("--replace", o.replace,
                 "Planned swap: take over from the running locator with this --id without a gap "
                 "or a duplicate; it exits once this instance publishes (docs/services.md)");
  app.add_option("--handover-timeout", o.handover_timeout_s,
                 "Seconds a swap step may wait for the other locator before it is given up")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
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
  algorithm_ = algorithms::make_locator(
      options_.algorithm.empty() ? site_.algorithm : options_.algorithm, {k_, &site_});
  std::tie(shard_index_, shard_count_) = parse_shard(options_.shard);
  // Fast DDS 2.9 hands a tag to the standby only once the owner's writer is
  // gone (not when its liveliness lapses), so a crashed locator must be
  // dropped fast: its participant lease is short.
  node_ = std::make_unique<dds::Node>(dds::NodeOptions{
      common_.domain, "landmarc-locator/" + common_.id, common_.transport, options_.lease_s});
  snapshots_ = node_->reader<bus::CalibrationSnapshotPubSubType>(dds::kCalibration);
  signals_ = node_->reader<bus::TrackingSignalsPubSubType>(dds::kSignals);
  if (options_.replace == common_.id)
    throw dds::ConfigError(fmt::format("--replace: '{}' is this instance's own --id", common_.id));
  handover_in_ = node_->reader<bus::LocatorHandoverPubSubType>(dds::kHandover);
  handover_out_ = node_->writer<bus::LocatorHandoverPubSubType>(dds::kHandover);
  // Joining a swap, the writer waits for the old instance's strength.
  if (options_.replace.empty())
    create_locations_writer(options_.strength);
  else
    role_ = Role::Joining;
  health_ = std::make_unique<dds::HealthPublisher>(*node_, "locator", common_.id);
  observer_ = std::make_unique<obs::ServiceObserver>("locator", options_.http, [this] {
    const auto tick = last_tick_ns_.load();
    if (tick == 0 || dds::monotonic_ns() - tick > 5'000'000'000ull)
      return obs::Health{false, "worker loop not running"};
    if (signals_.matched() == 0)
      return obs::Health{false, fmt::format("no aggregator matched on {}", dds::kSignals.topic)};
    if (role_ == Role::Joining)
      return obs::Health{true, fmt::format("joining: taking over from '{}'", options_.replace)};
    return obs::Health{true, fmt::format("{} estimates", counters_.estimates_out.load())};
  });
  observer_->on_scrape([this](obs::ServiceMetrics& m) {
    obs::mirror(m.detections_in(), counters_.vectors_in.load());
    obs::mirror(m.detections_rejected("no_calibration"), counters_.no_calibration.load());
    obs::mirror(m.detections_rejected("other_shard"), counters_.vectors_other_shard.load());
    obs::mirror(m.detections_rejected("snapshot_rejected"), counters_.snapshots_rejected.load());
    m.set_matched(std::string(dds::kSignals.topic), "reader", signals_.matched());
    m.set_matched(std::string(dds::kCalibration.topic), "reader", snapshots_.matched());
    m.set_matched(std::string(dds::kLocations.topic), "writer",
                  locations_.get() ? locations_.matched() : 0);
  });
  estimate_.locator_id(common_.id);
  estimate_.algorithm(std::string(algorithm_->name()));
}

void LocatorService::create_locations_writer(int strength) {
  strength_ = strength;
  locations_ = node_->writer<LocationEstimatePubSubType>(
      dds::kLocations, [strength](fdds::DataWriterQos& q) {
        q.ownership_strength().value = static_cast<std::uint32_t>(strength);
      });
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
  calibrations_[s.epoch()] = algorithm_->calibrate(std::move(refs));
  while (calibrations_.size() > 64) calibrations_.erase(calibrations_.begin());
  // Windows that waited for this epoch can go now.
  while (!pending_.empty() && try_locate(pending_.front().signals, false)) pending_.pop_front();
}

void LocatorService::on_signals(const bus::TrackingSignals& s) {
  counters_.signals_in.fetch_add(1, std::memory_order_relaxed);
  counters_.vectors_in.fetch_add(s.tags().size(), std::memory_order_relaxed);
  if (s.incarnation() == last_incarnation_ && s.sequence_number() > last_sequence_ + 1) {
    counters_.sequence_gaps.fetch_add(s.sequence_number() - last_sequence_ - 1);
    spdlog::warn("signals samples {}..{} of aggregator {} never arrived", last_sequence_ + 1,
                 s.sequence_number() - 1, s.aggregator_id().to_string());
  }
  last_incarnation_ = s.incarnation();
  last_sequence_ = s.sequence_number();
  if (role_ == Role::Joining) {
    // Bounded: the old instance answers within a handover timeout, and only
    // the samples from its boundary on are needed.
    held_.push_back(s);
    expect_tags_of(s);
    if (held_.size() > 1024) held_.pop_front();
    return;
  }
  if (awaiting_own_sample_ && may_publish(s)) {
    // Taking over with nothing held: the first sample that is ours names
    // the tags every subscriber must have from us before the old one goes.
    expect_tags_of(s);
    awaiting_own_sample_ = false;
  }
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
  if (!may_publish(s)) {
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
  algorithm_->locate(calibration, vectors, ids, out);
  for (std::size_t i = 0; i < mine.size(); ++i) {
    const auto& t = s.tags()[mine[i]];
    const auto& loc = out[i].location;
    estimate_.tag_id(t.tag_id());
    estimate_.position().x(loc.position.x());
    estimate_.position().y(loc.position.y());
    estimate_.position().z(loc.position.z());
    estimate_.stamp_ns(dds::to_stamp_ns(t.time_s()));
    auto& nb = estimate_.neighbors();
    nb.clear();
    for (int n = 0; n < loc.count; ++n) nb.push_back(site_.reference_tags[loc.neighbors[n]].id);
    locations_.write(estimate_);
    if (taking_over_) expected_tags_.erase(t.tag_id().to_string());
  }
  counters_.estimates_out.fetch_add(mine.size(), std::memory_order_relaxed);
  last_estimate_wall_ns_ = dds::wall_ns();
  observer_->metrics().estimates_published(mine.size());
  if (!s.tumbling() && s.ingest_ns()) {
    const auto us = (dds::monotonic_ns() - s.ingest_ns()) / 1000;
    if (latency_samples_us_.size() < 4'000'000)
      latency_samples_us_.push_back(
          static_cast<std::uint32_t>(std::min<std::uint64_t>(us, UINT32_MAX)));
    observer_->metrics().estimate_latency().Observe(static_cast<double>(us) / 1e6);
  }
}

bool LocatorService::serves(const eprosima::fastrtps::fixed_string<64>& tag_id) const {
  return shard_count_ <= 1 ||
         shard_hash(std::string_view(tag_id.c_str(), tag_id.size())) % shard_count_ == shard_index_;
}

bool LocatorService::may_publish(const bus::TrackingSignals& s) const {
  if (!has_boundary_) return true;
  const bool theirs_or_mine = boundary_.belongs_to_new(s.incarnation(), s.sequence_number());
  return role_ == Role::Yielding ? !theirs_or_mine : theirs_or_mine;
}

void LocatorService::send_handover(const std::string& to, bus::HandoverState state,
                                   std::uint64_t session, const std::string& reason) {
  bus::LocatorHandover h;
  h.sender(common_.id);
  h.receiver(to);
  h.state(state);
  h.session(session);
  h.shard(options_.shard);
  h.strength(static_cast<std::uint32_t>(std::max(strength_, options_.strength)));
  h.matched_readers(locations_.get() ? static_cast<std::uint32_t>(locations_.matched()) : 0);
  h.incarnation(boundary_.incarnation);
  h.from_sequence(boundary_.sequence);
  h.reason(reason.substr(0, 128));
  if (!handover_out_.write(h)) spdlog::error("handover message to '{}' not sent", to);
}

// Publishes everything from now on (and what was held while joining).
void LocatorService::become_active(const char* why) {
  if (!locations_.get()) create_locations_writer(options_.strength);
  role_ = Role::Active;
  spdlog::info("publishing landmarc/locations: {}", why);
  auto held = std::move(held_);
  held_.clear();
  for (const auto& s : held) locate_when_calibrated(s);
}

void LocatorService::on_handover(const bus::LocatorHandover& h) {
  if (h.receiver().to_string() != common_.id) return;
  const std::string from = h.sender().to_string();
  const auto now = std::chrono::steady_clock::now();
  switch (h.state()) {
    case bus::HANDOVER_REQUEST: {  // we are the old instance
      if (role_ != Role::Active || (!peer_.empty() && peer_ != from)) {
        if (h.session() != session_)
          spdlog::warn("swap request from '{}' ignored: this locator is in another swap", from);
        return;
      }
      if (h.session() == session_ && peer_ == from) return;  // repeated
      session_ = h.session();
      if (h.shard().to_string() != options_.shard) {
        spdlog::error("swap request from '{}' refused: it serves shard {}, this one {}", from,
                      h.shard().to_string(), options_.shard);
        send_handover(from, bus::HANDOVER_REFUSED, session_,
                      fmt::format("shard {} differs from '{}''s shard {}", h.shard().to_string(),
                                  common_.id, options_.shard));
        return;
      }
      peer_ = from;
      offered_ = true;
      step_since_ = now;
      spdlog::info("swap requested by '{}': offering strength {}, {} subscriber(s)", from,
                   strength_, locations_.matched());
      send_handover(from, bus::HANDOVER_OFFER, session_);
      return;
    }
    case bus::HANDOVER_READY: {  // old instance: go silent from the sample after next
      if (from != peer_ || h.session() != session_ || role_ != Role::Active) return;
      // One sample of lead: the old one still publishes the next sample, so
      // YIELDED has a whole update interval to reach the new one before the
      // first sample that is its own arrives.
      boundary_ = {last_incarnation_, last_sequence_ + 2};
      has_boundary_ = true;
      role_ = Role::Yielding;
      offered_ = false;
      step_since_ = now;
      spdlog::info("yielding to '{}' from signals sample {} of aggregator run {}", from,
                   boundary_.sequence, boundary_.incarnation);
      send_handover(from, bus::HANDOVER_YIELDED, session_);
      return;
    }
    case bus::HANDOVER_TAKEN: {
      if (from != peer_ || h.session() != session_ || role_ != Role::Yielding) return;
      spdlog::info("'{}' publishes from sample {} on: handed over, stopping", from,
                   boundary_.sequence);
      if (stop_) stop_->request_stop();
      return;
    }
    case bus::HANDOVER_OFFER: {  // we are the new instance
      if (role_ != Role::Joining || from != options_.replace || h.session() != session_ ||
          locations_.get())
        return;
      int strength = options_.strength;
      if (strength <= static_cast<int>(h.strength())) {
        strength = static_cast<int>(h.strength()) + 1;
        spdlog::info("strength {} raised to {} to outrank '{}'", options_.strength, strength, from);
      }
      create_locations_writer(strength);
      peer_matched_readers_ = static_cast<int>(h.matched_readers());
      step_since_ = now;
      spdlog::info("'{}' offers the handover; waiting for {} subscriber(s) to match", from,
                   peer_matched_readers_);
      return;
    }
    case bus::HANDOVER_YIELDED: {
      if (role_ != Role::Joining || from != options_.replace || h.session() != session_ ||
          !ready_sent_)
        return;
      boundary_ = {h.incarnation(), h.from_sequence()};
      has_boundary_ = true;
      std::size_t earlier = 0;
      for (const auto& s : held_)
        if (!boundary_.belongs_to_new(s.incarnation(), s.sequence_number())) ++earlier;
      awaiting_own_sample_ = earlier == held_.size();
      if (!held_.empty() && held_.front().incarnation() == boundary_.incarnation &&
          held_.front().sequence_number() > boundary_.sequence)
        spdlog::error("samples {}..{} were dropped while joining: their estimates are lost",
                      boundary_.sequence, held_.front().sequence_number() - 1);
      spdlog::info("'{}' yielded from sample {} ({} held samples were its to publish)", from,
                   boundary_.sequence, earlier);
      // Every tag seen while joining (expected_tags_) must come from us
      // before the old one may go: until then it stays matched (silent), so
      // no weaker standby takes a tag over for a window we publish too.
      taking_over_ = true;
      step_since_ = now;
      become_active("took over in a planned swap");
      return;
    }
    case bus::HANDOVER_REFUSED: {
      if (from != options_.replace || h.session() != session_) return;
      spdlog::error("'{}' refused the swap: {}", from, h.reason().to_string());
      exit_code_ = dds::kExitUsage;
      if (stop_) stop_->request_stop();
      return;
    }
  }
}

void LocatorService::handover_tick() {
  const auto now = std::chrono::steady_clock::now();
  const auto timeout = std::chrono::duration<double>(options_.handover_timeout_s);
  if (role_ == Role::Joining) {
    if (session_ == 0) {
      session_ = dds::wall_ns();
      step_since_ = now;
      spdlog::info("asking '{}' to hand shard {} over", options_.replace, options_.shard);
      send_handover(options_.replace, bus::HANDOVER_REQUEST, session_);
    }
    if (locations_.get() && !ready_sent_) {
      // The subscribers the old one has must know our writer before it stops.
      const bool matched = locations_.matched() >= peer_matched_readers_;
      if (matched && prepared_at_ == std::chrono::steady_clock::time_point{}) prepared_at_ = now;
      if ((matched && now - prepared_at_ > std::chrono::milliseconds(200)) ||
          now - step_since_ > timeout / 2) {
        if (!matched)
          spdlog::warn("only {} of {} subscribers matched; handing over anyway",
                       locations_.matched(), peer_matched_readers_);
        ready_sent_ = true;
        step_since_ = now;
        send_handover(options_.replace, bus::HANDOVER_READY, session_);
      }
    }
    if (now - step_since_ > timeout) {
      spdlog::warn("'{}' did not complete the handover within {} s (gone already?)",
                   options_.replace, options_.handover_timeout_s);
      become_active("no answer from the instance it replaces");
    }
  } else if (role_ == Role::Active && taking_over_) {
    const bool late = now - step_since_ > timeout / 2;
    const bool published_all = expected_tags_.empty() && !awaiting_own_sample_;
    if (!published_all && !late) return;
    // Every subscriber must hold our estimates before the old one unmatches;
    // one that has not matched our writer yet cannot acknowledge them, so
    // until it does the old one stays matched and keeps ownership.
    const bool acknowledged =
        locations_.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(0, 20'000'000)) ==
        eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK;
    if (!acknowledged && !late) return;
    if (!published_all)
      spdlog::warn("{} tag(s) of '{}' not estimated since the handover (e.g. {}); releasing it",
                   expected_tags_.size(), options_.replace,
                   expected_tags_.empty() ? "the next window's" : *expected_tags_.begin());
    else if (!acknowledged)
      spdlog::warn("not every subscriber acknowledged the estimates within {} s; releasing '{}'",
                   options_.handover_timeout_s / 2, options_.replace);
    taking_over_ = false;
    awaiting_own_sample_ = false;
    expected_tags_.clear();
    send_handover(options_.replace, bus::HANDOVER_TAKEN, session_);
  } else if (role_ == Role::Yielding && now - step_since_ > timeout) {
    spdlog::warn("'{}' did not take over within {} s: publishing again", peer_,
                 options_.handover_timeout_s);
    role_ = Role::Active;
    has_boundary_ = false;
    peer_.clear();
  } else if (role_ == Role::Active && offered_ && now - step_since_ > timeout) {
    offered_ = false;
    peer_.clear();  // an offer that was never taken up
  }
}

std::pair<double, double> LocatorService::latency_us() const {
  if (latency_samples_us_.empty()) return {0, 0};
  std::vector<double> v(latency_samples_us_.begin(), latency_samples_us_.end());
  return {percentile(v, 0.5), percentile(v, 0.99)};
}

void LocatorService::tick() {
  last_tick_ns_ = dds::monotonic_ns();
  // MANUAL_BY_TOPIC liveliness: only a worker loop that runs keeps this
  // instance the owner of its tags (a hung process loses them).
  if (locations_.get()) locations_.get()->assert_liveliness();
  handover_tick();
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
  health_->maybe_publish(counters_.estimates_out.load(),
                         counters_.no_calibration.load() + counters_.stale_calibration.load(),
                         fmt::format("shard {}, strength {}: {} estimates, calibration epoch {}",
                                     options_.shard, strength_, counters_.estimates_out.load(),
                                     calibrations_.empty() ? 0 : calibrations_.rbegin()->first));
}

int LocatorService::run(dds::StopSource& stop) {
  dds::Dispatcher dispatcher;
  stop.on_stop([&dispatcher] { dispatcher.stop(); });
  // Snapshots first in every round, so a window never waits for an epoch
  // that is already in the reader's queue.
  stop_ = &stop;
  auto drain_all = [this] {
    snapshots_.drain([this](const bus::CalibrationSnapshot& s, const auto&) { on_snapshot(s); });
    signals_.drain([this](const bus::TrackingSignals& s, const auto&) { on_signals(s); });
    handover_in_.drain([this](const bus::LocatorHandover& h, const auto&) { on_handover(h); });
  };
  dispatcher.add(snapshots_.get(), drain_all);
  dispatcher.add(signals_.get(), drain_all);
  dispatcher.add(handover_in_.get(), drain_all);
  spdlog::info("locating site '{}' with {} k={} as '{}' (shard {}, strength {}) on domain {}",
               site_.name, algorithm_->name(), k_, common_.id, options_.shard, options_.strength,
               common_.domain);
  observer_->start();
  dispatcher.run(std::chrono::milliseconds(50), [this] { tick(); });
  observer_->stop();
  snapshots_.drain([this](const bus::CalibrationSnapshot& s, const auto&) { on_snapshot(s); });
  signals_.drain([this](const bus::TrackingSignals& s, const auto&) { on_signals(s); });
  while (!pending_.empty()) {
    try_locate(pending_.front().signals, true);
    pending_.pop_front();
  }
  if (!held_.empty())
    spdlog::warn("stopped while joining: {} held signals samples not published", held_.size());
  if (locations_.get())
    locations_.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(2, 0));
  handover_out_.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(1, 0));
  const auto [p50, p99] = latency_us();
  spdlog::info(
      "stopped: {} signal samples ({} vectors, {} missing samples), {} estimates published, "
      "{} left to a swap peer, {} without calibration, {} with a newer epoch; last estimate at "
      "wall {:.6f} s; sliding latency p50 "
      "{:.0f} us p99 {:.0f} us "
      "over {} samples; peak RSS {} KiB",
      counters_.signals_in.load(), counters_.vectors_in.load(), counters_.sequence_gaps.load(),
      counters_.estimates_out.load(), counters_.vectors_handed_over.load(),
      counters_.no_calibration.load(), counters_.stale_calibration.load(),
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
