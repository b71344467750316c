#include "landmarc/aggregator/aggregator.hpp"
#include "landmarc/cli_checks.hpp"
#include "landmarc/dds/service_main.hpp"
#include "landmarc/input_limits.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>
#include <fastdds/dds/publisher/qos/DataWriterQos.hpp>

#include <algorithm>
#include <cmath>

namespace landmarc::aggregator {

namespace fdds = eprosima::fastdds::dds;

void add_aggregator_options(CLI::App& app, AggregatorOptions& o) {
  obs::add_http_options(app, o.http, -1);
  app.add_option("--window-mode", o.mode,
                 "tumbling: the exact windows of README \"The method, exactly\"; sliding: updated "
                 "as readings arrive")
      ->capture_default_str()
      ->check(CLI::IsMember({"tumbling", "sliding"}));
  app.add_option("--window", o.window_s,
                 "Window length W in seconds (event time; default: one scan cycle, range dwell x "
                 "ranges, for power-level sites, else 60)")
      ->check(cli_checks::Positive);
  app.add_option("--grace", o.grace_s,
                 "tumbling: seconds of event time a window stays open after its end, for late "
                 "readings")
      ->capture_default_str()
      ->check(cli_checks::NonNegative);
  app.add_option("--calibration-period-ms", o.calibration_period_ms,
                 "sliding: minimum wall time between calibration snapshots")
      ->capture_default_str()
      ->check(cli_checks::NonNegative);
  app.add_option("--tags-per-sample", o.tags_per_sample,
                 "Tracking-tag vectors per signals sample; a larger window is split into chunks")
      ->capture_default_str()
      ->check(CLI::Range(1, 65536));
  app.add_option("--run-id", o.run_id,
                 "Hot standby (tumbling): aggregators started with the same run id publish the "
                 "same windows under the same numbers, and a locator uses each once, from "
                 "whichever comes first (default: a new run per start)");
  app.add_option("--lease", o.lease_s,
                 "Participant lease in seconds: how long a crashed aggregator holds up the "
                 "gateways before they drop it")
      ->capture_default_str()
      ->check(CLI::Range(0.2, 300.0));
}

double default_window_s(const Site& site) {
  if (site.signal != SignalKind::PowerLevel) return 60;
  const double dwell = site.simulation.has_range_dwell_s() ? site.simulation.range_dwell_s() : 30.0;
  const int ranges =
      site.simulation.range_thresholds_dbm_size() ? site.simulation.range_thresholds_dbm_size() : 8;
  return dwell * ranges;
}

Aggregator::Aggregator(const dds::CommonOptions& common, const AggregatorOptions& options,
                       Site site)
    : common_(common),
      options_(options),
      site_(std::move(site)),
      tags_(site_),
      calibration_(site_) {
  if (options_.window_s == 0) options_.window_s = default_window_s(site_);
  if (!std::isfinite(options_.window_s) || options_.window_s <= 0)
    throw dds::ConfigError("--window: must be a positive number of seconds");
  if (site_.reader_count() > 1024)
    throw dds::ConfigError(fmt::format("site '{}': {} readers, at most 1024 supported", site_.name,
                                       site_.reader_count()));
  if (options_.mode == "tumbling")
    tumbling_.emplace(site_.reader_count(), site_.missing_value, options_.window_s,
                      options_.grace_s);
  else
    sliding_.emplace(site_.reader_count(), site_.missing_value, options_.window_s);
  if (options_.run_id && !tumbling_)
    throw dds::ConfigError(
        "--run-id: a hot standby needs tumbling windows (sliding ones depend on arrival times)");
  host_ = std::make_unique<dds::ServiceHost>(dds::HostOptions{
      {common_.domain, "landmarc-aggregator/" + common_.id, common_.transport, options_.lease_s},
      "aggregator",
      common_.id,
      options_.http});
  auto& node = host_->node();
  readings_ = node.reader<bus::ReadingBatchPubSubType>(dds::kReadings);
  // A snapshot holds every reference tag's vector (and its id): keep as
  // many as fit the calibration memory budget.
  const std::size_t snapshot_bytes =
      site_.reference_tags.size() * (site_.reader_count() * sizeof(double) + 32);
  const int depth = dds::calibration_history_depth(snapshot_bytes);
  calibration_writer_ = node.writer<bus::CalibrationSnapshotPubSubType>(
      dds::kCalibration, [depth](fdds::DataWriterQos& q) { q.history().depth = depth; });
  spdlog::info("calibration history: {} snapshots of up to {} bytes", depth, snapshot_bytes);
  signals_writer_ = node.writer<bus::TrackingSignalsPubSubType>(dds::kSignals);
  host_->observe([this] {
    const auto tick = last_tick_ns_.load();
    if (tick == 0 || dds::monotonic_ns() - tick > 5'000'000'000ull)
      return obs::Health{false, "worker loop not running"};
    if (readings_.matched() == 0)
      return obs::Health{false, fmt::format("no gateway matched on {}", dds::kReadings.topic)};
    return obs::Health{true, fmt::format("{} detections", counters_.detections_in.load())};
  });
  host_->observer().watch_output("signals samples out",
                                 [this] { return counters_.signals_out.load(); });
  stages_ = std::make_unique<obs::StageMetrics>(host_->observer().metrics());
  host_->observer().on_scrape([this](obs::ServiceMetrics& m) {
    obs::mirror(m.detections_in(), counters_.detections_in.load());
    obs::mirror(m.detections_out(), counters_.detections_used.load());
    obs::mirror(m.detections_rejected("late"), counters_.late.load());
    obs::mirror(m.detections_rejected("unknown_reader"), counters_.unknown_reader.load());
    obs::mirror(m.detections_rejected("time_out_of_range"), counters_.time_out_of_range.load());
    obs::mirror(m.detections_rejected("missing_batch"), counters_.sequence_gaps.load());
    obs::mirror(m.counter("landmarc_tag_vectors_refused_total",
                          "Tag vectors not published: the signals writer refused their sample "
                          "after its blocking time (locators not keeping up)"),
                counters_.tag_vectors_refused.load());
    m.set_matched(std::string(dds::kReadings.topic), "reader", readings_.matched());
    m.set_matched(std::string(dds::kCalibration.topic), "writer", calibration_writer_.matched());
    m.set_matched(std::string(dds::kSignals.topic), "writer", signals_writer_.matched());
    stages_->mirror("receive", counters_.stage_receive);
    stages_->mirror("accumulate", counters_.stage_accumulate);
    stages_->mirror("window_close", counters_.stage_window_close);
    stages_->mirror("calibration_publish", counters_.stage_calibration_publish);
    stages_->mirror("signals_publish", counters_.stage_signals_publish);
    m.queue_depth("open_windows").Set(static_cast<double>(open_windows_.load()));
    m.queue_depth("readings_unread").Set(static_cast<double>(readings_unread_.load()));
  });
  snapshot_.aggregator_id(common_.id);
  for (const auto& r : site_.readers) snapshot_.reader_ids().push_back(r.id);
  signals_.aggregator_id(common_.id);
  signals_.incarnation(options_.run_id.value_or(dds::wall_ns()));
  // Sliding epochs count from 1 in every run: a locator tells runs apart
  // by this. Tumbling ones are numbered by window (window_epoch).
  snapshot_.incarnation(signals_.incarnation());
  signals_.tumbling(tumbling_.has_value());
}

Aggregator::~Aggregator() = default;

void Aggregator::on_batch(const bus::ReadingBatch& batch) {
  if (counters_.batches_in.fetch_add(1, std::memory_order_relaxed) == 0)
    first_batch_wall_ns_ = dds::wall_ns();
  auto& gw = gateways_[batch.gateway_id().to_string()];
  if (gw.last_sequence && batch.sequence_number() > gw.last_sequence + 1) {
    counters_.sequence_gaps.fetch_add(batch.sequence_number() - gw.last_sequence - 1);
    spdlog::warn("gateway {}: batches {}..{} never arrived", batch.gateway_id().to_string(),
                 gw.last_sequence + 1, batch.sequence_number() - 1);
  }
  if (batch.sequence_number() <= gw.last_sequence) {
    spdlog::info("gateway {} restarted its stream", batch.gateway_id().to_string());
  }
  // A first batch numbered above 1: this aggregator joined a running stream.
  const bool missed = gw.last_sequence ? batch.sequence_number() > gw.last_sequence + 1
                                       : batch.sequence_number() > 1;
  if (missed && tumbling_)
    spdlog::info("gateway {}: batches before {} not seen; windows they reach are withheld",
                 batch.gateway_id().to_string(), batch.sequence_number());
  gw.last_sequence = batch.sequence_number();
  gw.ended = batch.end_of_stream();

  const auto& ds = batch.detections();
  if (tumbling_) {
    std::optional<std::int64_t> newest;
    for (const auto& d : ds)
      if (const auto j = window_index(d.time_s(), options_.window_s);
          j && (!newest || *j > *newest))
        newest = j;
    trust_.on_batch(missed, newest);
  }
  counters_.detections_in.fetch_add(ds.size(), std::memory_order_relaxed);
  std::uint64_t used = 0;
  std::optional<obs::StageTimer> accumulating(std::in_place, counters_.stage_accumulate, ds.size());
  // A reader's detections of one beacon come together: most detections are
  // of the previous one's tag, which then needs no hash lookup.
  std::string_view last_tag_id;
  std::uint32_t last_tag = 0;
  for (const auto& d : ds) {
    const auto reader =
        site_.reader_index(std::string_view(d.reader_id().c_str(), d.reader_id().size()));
    if (!reader) {
      counters_.unknown_reader.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    if (!window_index(d.time_s(), options_.window_s)) {  // e.g. 1e308: no window holds it
      if (counters_.time_out_of_range.fetch_add(1, std::memory_order_relaxed) == 0)
        spdlog::warn("tag {}: time_s {} has no window of {} s; rejected (time_out_of_range)",
                     escape_for_log(std::string_view(d.tag_id().c_str(), d.tag_id().size())),
                     d.time_s(), options_.window_s);
      continue;
    }
    const std::string_view tag_id(d.tag_id().c_str(), d.tag_id().size());
    if (last_tag_id.data() == nullptr || tag_id != last_tag_id) {
      last_tag = tags_.intern(tag_id);
      last_tag_id = tag_id;
    }
    const auto tag = last_tag;
    if (tumbling_) {
      if (tumbling_->add(tag, *reader, d.value(), d.time_s()))
        ++used;
      else
        counters_.late.fetch_add(1, std::memory_order_relaxed);
    } else {
      sliding_->add(tag, *reader, d.value(), d.time_s());
      ++used;
      if (tags_.is_reference(tag)) {
        calibration_dirty_ = true;
      } else {
        if (touched_flag_.size() <= tag) touched_flag_.resize(tag + 1, false);
        if (!touched_flag_[tag]) {
          touched_flag_[tag] = true;
          touched_.push_back(tag);
        }
      }
    }
  }
  counters_.detections_used.fetch_add(used, std::memory_order_relaxed);
  accumulating.reset();
  if (tumbling_) {
    if (counters_.late.load() && counters_.late.load() == used + counters_.late.load())
      spdlog::debug("batch entirely late");
    bool all_ended = true;
    for (const auto& [_, g] : gateways_) all_ended = all_ended && g.ended;
    if (batch.end_of_stream()) {
      counters_.ends_of_stream.fetch_add(1);
      spdlog::info("end of stream from gateway {}{}", batch.gateway_id().to_string(),
                   all_ended ? ": closing every open window" : "");
    }
    close_windows(all_ended);
  } else {
    if (!pending_ingest_ns_ && !ds.empty()) pending_ingest_ns_ = batch.ingest_ns();
    publish_sliding(pending_ingest_ns_);
  }
}

void Aggregator::close_windows(bool everything) {
  std::optional<obs::StageTimer> closing(std::in_place, counters_.stage_window_close);
  auto closed = tumbling_->close(everything);
  closing->set_items(closed.size());
  closing.reset();
  open_windows_.store(tumbling_->open_windows(), std::memory_order_relaxed);
  for (auto& w : closed) {
    counters_.windows_closed.fetch_add(1, std::memory_order_relaxed);
    // Only a window seen whole is published; its readings still update the
    // table, as they would in a peer that saw them all.
    const bool whole = trust_.whole(w.index);
    if (!whole) counters_.windows_withheld.fetch_add(1, std::memory_order_relaxed);
    // CONTRACT 5.3: the window's reference tags update the calibration first.
    std::size_t changed = 0;
    {
      obs::StageTimer updating(counters_.stage_window_close);
      changed = calibration_.update(w);
    }
    if (changed > 0) {
      epoch_ = window_epoch(w.index);
      if (whole) publish_snapshot(w.start_s);
    }
    std::size_t first = 0;
    while (first < w.tags.size() && tags_.is_reference(w.tags[first])) ++first;
    if (whole && calibration_.heard_count() > 0 && first < w.tags.size()) {
      const std::size_t tracking = w.tags.size() - first;
      obs::StageTimer publishing(counters_.stage_signals_publish, tracking);
      const std::size_t per = tags_per_chunk(tracking, options_.tags_per_sample);
      const std::size_t chunks = (tracking + per - 1) / per;
      signals_.window_index(w.index);
      signals_.calibration_epoch(epoch_);
      signals_.ingest_ns(0);
      signals_.chunk_count(static_cast<std::uint32_t>(chunks));
      // Once a chunk is refused, the locators are behind: the rest of the
      // window is given up at once, not after another second each, which
      // would only hold the readings (and the gateways) up.
      std::size_t given_up = 0;
      for (std::size_t k = 0; k < chunks; ++k) {
        auto& out = signals_.tags();
        out.clear();
        const std::size_t from = first + k * per;
        const std::size_t to = std::min(w.tags.size(), from + per);
        if (given_up > 0) {
          ++given_up;
          count_refused(to - from);
          continue;
        }
        for (std::size_t c = from; c < to; ++c) {
          out.emplace_back();
          auto& s = out.back();
          s.tag_id(tags_.id(w.tags[c]));
          s.time_s(w.start_s);
          const auto col = w.vectors.col(static_cast<Eigen::Index>(c));
          s.values().assign(col.data(), col.data() + col.size());
        }
        signals_.chunk(static_cast<std::uint32_t>(k));
        signals_.sequence_number(window_sequence(w.index, static_cast<std::uint32_t>(k)));
        if (!write_signals(fmt::format("window {} chunk {}/{}", w.index, k + 1, chunks)))
          given_up = 1;
      }
      if (given_up > 1)
        spdlog::error("window {}: its last {} chunks not published either", w.index, given_up - 1);
    }
  }
}

// Sliding samples are numbered in order within the run; tumbling ones by
// window (window_sequence). A number written but not delivered tells a
// locator that something was lost.
void Aggregator::count_refused(std::size_t tag_vectors) {
  counters_.signals_refused.fetch_add(1, std::memory_order_relaxed);
  counters_.tag_vectors_refused.fetch_add(tag_vectors, std::memory_order_relaxed);
}

bool Aggregator::write_signals(const std::string& what) {
  // Stopping with locators that refused the last sample: what is left is
  // counted as refused without a second's wait each, so that the stop stays
  // within its time limit.
  const bool stopping = stop_ && stop_->stop_requested();
  if ((stopping && behind_) || !signals_writer_.write(signals_)) {
    count_refused(signals_.tags().size());
    if (!(stopping && behind_))
      spdlog::error("{}: tracking signals not published (locators not keeping up)", what);
    behind_ = true;
    return false;
  }
  behind_ = false;
  counters_.signals_out.fetch_add(1, std::memory_order_relaxed);
  counters_.tag_vectors_out.fetch_add(signals_.tags().size(), std::memory_order_relaxed);
  return true;
}

void Aggregator::publish_snapshot(double time_s) {
  obs::StageTimer publishing(counters_.stage_calibration_publish, 1);
  snapshot_.epoch(epoch_);
  snapshot_.time_s(time_s);
  auto& refs = snapshot_.references();
  refs.clear();
  const auto& v = calibration_.vectors();
  for (std::uint32_t j = 0; j < site_.reference_tags.size(); ++j) {
    if (!calibration_.heard(j)) continue;
    refs.emplace_back();
    refs.back().tag_id(site_.reference_tags[j].id);
    const auto col = v.col(j);
    refs.back().theta().assign(col.data(), col.data() + col.size());
  }
  if (!calibration_writer_.write(snapshot_)) {
    spdlog::error("calibration epoch {} not published", epoch_);
    return;
  }
  counters_.snapshots_out.fetch_add(1, std::memory_order_relaxed);
  last_snapshot_ = std::chrono::steady_clock::now();
}

void Aggregator::publish_sliding(std::uint64_t ingest_ns) {
  const auto now = std::chrono::steady_clock::now();
  Eigen::VectorXd vec(static_cast<Eigen::Index>(site_.reader_count()));
  if (calibration_dirty_ &&
      (epoch_ == 0 || now - last_snapshot_ >= std::chrono::duration<double, std::milli>(
                                                  options_.calibration_period_ms))) {
    for (std::uint32_t j = 0; j < site_.reference_tags.size(); ++j)
      if (sliding_->vector(j, vec)) calibration_.set(j, vec);  // else carried forward
    ++epoch_;
    publish_snapshot(sliding_->now());
    calibration_dirty_ = false;
  }
  if (touched_.empty() || calibration_.heard_count() == 0) return;
  signals_.window_index(0);
  signals_.calibration_epoch(epoch_);
  signals_.ingest_ns(ingest_ns);
  signals_.chunk(0);
  signals_.chunk_count(1);
  pending_ingest_ns_ = 0;
  auto write = [this](std::size_t n) {
    signals_.sequence_number(++signals_sequence_);
    write_signals(fmt::format("sliding update of {} tags", n));
  };
  auto& out = signals_.tags();
  out.clear();
  for (auto tag : touched_) {
    touched_flag_[tag] = false;
    double newest = 0;
    if (!sliding_->vector(tag, vec, &newest)) continue;
    out.emplace_back();
    auto& s = out.back();
    s.tag_id(tags_.id(tag));
    s.time_s(newest);
    s.values().assign(vec.data(), vec.data() + vec.size());
    if (out.size() >= options_.tags_per_sample) {
      write(out.size());
      out.clear();
    }
  }
  touched_.clear();
  if (!out.empty()) write(out.size());
}

void Aggregator::tick() {
  last_tick_ns_ = dds::monotonic_ns();
  readings_unread_.store(readings_.get()->get_unread_count(), std::memory_order_relaxed);
  // A snapshot held back by the sliding rate limit goes out when due.
  if (sliding_ && calibration_dirty_) publish_sliding(pending_ingest_ns_);
  host_->health().maybe_publish(
      counters_.detections_in.load(), counters_.late.load() + counters_.unknown_reader.load(),
      fmt::format("{} {} s: {} detections in {} batches, {} windows ({} withheld), epoch {}, {} "
                  "late, {} missing batches",
                  options_.mode, options_.window_s, counters_.detections_in.load(),
                  counters_.batches_in.load(), counters_.windows_closed.load(),
                  counters_.windows_withheld.load(), epoch_, counters_.late.load(),
                  counters_.sequence_gaps.load()));
}

int Aggregator::run(dds::StopSource& stop) {
  stop_ = &stop;
  host_->on_data(readings_.get(), [this] {
    // receive: the time in the reader between two batches handled.
    auto mark = std::chrono::steady_clock::now();
    readings_.drain([this, &mark](const bus::ReadingBatch& b, const auto&) {
      counters_.stage_receive.add(std::chrono::steady_clock::now() - mark, b.detections().size());
      on_batch(b);
      mark = std::chrono::steady_clock::now();
    });
  });
  spdlog::info("aggregating site '{}' in {} windows of {} s (grace {} s) on domain {}, run {}{}",
               site_.name, options_.mode, options_.window_s, options_.grace_s, common_.domain,
               signals_.incarnation(), options_.run_id ? " (hot-standby group)" : "");
  host_->run(stop, std::chrono::milliseconds(50), [this] { tick(); });
  // In-flight work: whatever already arrived is processed before leaving.
  readings_.drain([this](const bus::ReadingBatch& b, const auto&) { on_batch(b); });
  if (signals_writer_.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(2, 0)) !=
      eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK)
    spdlog::warn("stopping: not every locator acknowledged the last signals within 2 s");
  spdlog::info(
      "stopped: {} detections in {} batches ({} used, {} late, {} unknown reader, {} "
      "missing batches), {} windows ({} withheld), {} snapshots, {} tag "
      "vectors out in {} samples ({} refused in {} samples); first "
      "batch at wall {:.6f} s; peak RSS {} KiB",
      counters_.detections_in.load(), counters_.batches_in.load(), counters_.detections_used.load(),
      counters_.late.load(), counters_.unknown_reader.load(), counters_.sequence_gaps.load(),
      counters_.windows_closed.load(), counters_.windows_withheld.load(),
      counters_.snapshots_out.load(), counters_.tag_vectors_out.load(),
      counters_.signals_out.load(), counters_.tag_vectors_refused.load(),
      counters_.signals_refused.load(), static_cast<double>(first_batch_wall_ns_) / 1e9,
      dds::peak_rss_kib());
  return dds::kExitOk;
}

int aggregator_main(int argc, char** argv) {
  return dds::service_main<Aggregator, AggregatorOptions>(
      argc, argv, "LANDMARC calibration aggregator: windows detections into signal vectors",
      "landmarc-aggregator", "aggregator", add_aggregator_options);
}

}  // namespace landmarc::aggregator
