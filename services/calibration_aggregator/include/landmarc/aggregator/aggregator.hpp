#pragma once
// The calibration aggregator: turns batched detections into per-window signal
// vectors. Reference-tag vectors become the calibration snapshot (with an
// epoch), tracking-tag vectors go to the locators.

#include <atomic>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <unordered_map>

#include "landmarc/aggregator/standby.hpp"
#include "landmarc/aggregator/windows.hpp"
#include "landmarc/dds/health.hpp"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/dds/service_host.hpp"
#include "landmarc/observability/service_observer.hpp"
#include "landmarc/observability/stage_metrics.hpp"
#include "landmarc/site.hpp"
#include "landmarc/tag_table.hpp"
#include "landmarc_internalPubSubTypes.h"

namespace landmarc::aggregator {

struct AggregatorOptions {
  obs::HttpOptions http;          // /metrics and /healthz (docs/observability.md)
  std::string mode = "tumbling";  // tumbling | sliding
  double window_s = 0;            // 0: default_window_s(site)
  double grace_s = 0;
  double calibration_period_ms = 100;  // sliding: at most one snapshot per period
  std::size_t tags_per_sample = 512;   // tracking-tag vectors per signals sample (chunking)
  // Hot standby (docs/services.md): aggregators given the same run id are
  // one run to the locators, which take each sample once, from either.
  std::optional<std::uint64_t> run_id;
  // Participant lease: how long a dead aggregator holds up the gateways'
  // reliable writers before they drop it. Not shorter: a gateway paused
  // for longer than this drops every aggregator when it resumes, and
  // batches it sends before it finds them again are lost to both.
  double lease_s = 5;
};

void add_aggregator_options(CLI::App& app, AggregatorOptions& options);

// The window when --window is not given: one scan cycle (range dwell x
// ranges) for power-level sites, whose readers step through every range
// once per cycle; 60 s for RSSI sites.
double default_window_s(const Site& site);

struct AggregatorCounters {
  std::atomic<std::uint64_t> batches_in{0};
  std::atomic<std::uint64_t> detections_in{0};
  std::atomic<std::uint64_t> detections_used{0};
  std::atomic<std::uint64_t> late{0};
  std::atomic<std::uint64_t> time_out_of_range{0};
  std::atomic<std::uint64_t> unknown_reader{0};
  std::atomic<std::uint64_t> sequence_gaps{0};  // batches missing between two received ones
  std::atomic<std::uint64_t> windows_closed{0};
  std::atomic<std::uint64_t> snapshots_out{0};
  std::atomic<std::uint64_t> signals_out{0};
  std::atomic<std::uint64_t> tag_vectors_out{0};
  // Signals samples (and their tag vectors) the writer refused after its
  // blocking time: the locators did not keep up.
  std::atomic<std::uint64_t> signals_refused{0};
  std::atomic<std::uint64_t> tag_vectors_refused{0};
  std::atomic<std::uint64_t> ends_of_stream{0};
  std::atomic<std::uint64_t> windows_withheld{0};  // not seen whole (joined late, batches lost)
  // Stages (landmarc_stage_*_total, docs/observability.md): receive = taking
  // a batch from DDS (deserialising, copying); accumulate = adding its
  // detections to their windows; window_close = closing windows into mean
  // vectors and updating the calibration table; calibration_publish and
  // signals_publish = building and writing those samples.
  obs::StageCounter stage_receive, stage_accumulate, stage_window_close, stage_calibration_publish,
      stage_signals_publish;
};

class Aggregator {
 public:
  Aggregator(const dds::CommonOptions& common, const AggregatorOptions& options, Site site);
  ~Aggregator();
  // Runs until `stop`. Returns the exit code.
  int run(dds::StopSource& stop);
  const AggregatorCounters& counters() const { return counters_; }

 private:
  void on_batch(const bus::ReadingBatch& batch);
  void close_windows(bool everything);
  void publish_snapshot(double time_s);
  void publish_sliding(std::uint64_t ingest_ns);
  bool write_signals(const std::string& what);
  // One signals sample of `tag_vectors` not published (counters).
  void count_refused(std::size_t tag_vectors);
  void tick();

  dds::CommonOptions common_;
  AggregatorOptions options_;
  Site site_;
  TagTable tags_;
  CalibrationTable calibration_;
  std::uint64_t epoch_ = 0;
  std::optional<TumblingWindows> tumbling_;
  std::optional<SlidingWindows> sliding_;
  std::vector<std::uint32_t> touched_;  // sliding: tags changed by the current batch
  std::vector<bool> touched_flag_;
  bool calibration_dirty_ = false;
  std::chrono::steady_clock::time_point last_snapshot_{};
  std::uint64_t pending_ingest_ns_ = 0;
  struct GatewayState {
    std::uint64_t last_sequence = 0;
    bool ended = false;
  };
  std::unordered_map<std::string, GatewayState> gateways_;

  dds::Reader<bus::ReadingBatch> readings_;
  dds::Writer<bus::CalibrationSnapshot> calibration_writer_;
  dds::Writer<bus::TrackingSignals> signals_writer_;
  std::atomic<std::uint64_t> last_tick_ns_{0};
  bus::CalibrationSnapshot snapshot_;
  bus::TrackingSignals signals_;
  std::uint64_t signals_sequence_ = 0;  // sliding: per run, one per sample
  WindowTrust trust_;
  std::atomic<std::uint64_t> open_windows_{0};     // queue depths for /metrics
  std::atomic<std::uint64_t> readings_unread_{0};  // batches waiting in the reader
  std::uint64_t first_batch_wall_ns_ = 0;          // for throughput figures (stop line)
  AggregatorCounters counters_;
  const dds::StopSource* stop_ = nullptr;      // run()'s, to give up waiting on a stop
  bool behind_ = false;                        // the last signals sample was refused
  std::unique_ptr<obs::StageMetrics> stages_;  // families in host_'s registry
  // Last: destroyed first, so HTTP stops before anything it reads goes.
  std::unique_ptr<dds::ServiceHost> host_;
};

int aggregator_main(int argc, char** argv);

}  // namespace landmarc::aggregator
