#pragma once
// The locator service: CONTRACT 5 LANDMARC on the aggregator's tracking-tag
// vectors against the calibration snapshot they were computed with;
// publishes landmarc/locations. Its only state is the latest calibration
// (plus a few recent epochs), so instances can come and go at any time.

#include <atomic>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>

#include "landmarc.h"
#include "landmarc/algorithms/locator_algorithm.hpp"
#include "landmarc/dds/health.hpp"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/dds/service_host.hpp"
#include "landmarc/dds/topics.hpp"
#include "landmarc/locator.hpp"
#include "landmarc/locator_service/calibration_history.hpp"
#include "landmarc/locator_service/failover_ledger.hpp"
#include "landmarc/locator_service/locations_writers.hpp"
#include "landmarc/locator_service/seen_samples.hpp"
#include "landmarc/locator_service/swap_protocol.hpp"
#include "landmarc/observability/service_observer.hpp"
#include "landmarc/observability/stage_metrics.hpp"
#include "landmarc/site.hpp"
#include "landmarc/worker_pool.hpp"
#include "landmarcPubSubTypes.h"
#include "landmarc_internalPubSubTypes.h"

namespace landmarc::locator_service {

struct LocatorOptions {
  int k = 0;                  // 0: the site's k
  std::string algorithm;      // empty: the site's locator.algorithm
  int strength = 0;           // ownership strength of landmarc/locations
  std::string shard = "0/1";  // i/N: this instance serves tags with hash(tag_id) % N == i
  double wait_calibration_s = 5;
  double lease_s = 0.5;            // participant lease: a killed owner is dropped after this
  std::string replace;             // planned swap: the locator id this instance takes over from
  double handover_timeout_s = 10;  // a handover step not answered by then is given up
  obs::HttpOptions http;           // /metrics and /healthz (docs/observability.md)
  unsigned threads = 0;            // locator threads per window; 0: the machine's cores
  int writers = 0;                 // landmarc/locations writers; 0: one per 12,500 tags served
};

void add_locator_options(CLI::App& app, LocatorOptions& options);

// Stable across processes, builds and machines: FNV-1a 64 of the id bytes.
std::uint64_t shard_hash(std::string_view tag_id);
// "i/N" with 0 <= i < N; throws dds::ConfigError.
std::pair<std::uint32_t, std::uint32_t> parse_shard(const std::string& text);

struct LocatorCounters {
  std::atomic<std::uint64_t> snapshots_in{0};
  std::atomic<std::uint64_t> snapshots_rejected{0};
  std::atomic<std::uint64_t> signals_in{0};
  std::atomic<std::uint64_t> vectors_in{0};
  std::atomic<std::uint64_t> vectors_other_shard{0};
  std::atomic<std::uint64_t> estimates_out{0};
  std::atomic<std::uint64_t> no_calibration{0};       // vectors dropped: no calibration at all
  std::atomic<std::uint64_t> stale_calibration{0};    // exact epoch gone, newest used instead
  std::atomic<std::uint64_t> no_run_calibration{0};   // dropped: no snapshot of the window's run
  std::atomic<std::uint64_t> vectors_handed_over{0};  // published by the other side of a swap
  std::atomic<std::uint64_t> sequence_gaps{0};        // signals samples that never arrived
  std::atomic<std::uint64_t> duplicate_samples{0};    // already used (hot-standby aggregators)
  std::atomic<std::uint64_t> write_failures{0};  // estimates the writer refused (not counted out)
  std::atomic<std::uint64_t> taken_over{0};      // a lost owner's estimates sent by this one
  // Stages (landmarc_stage_*_total, docs/observability.md): queue_wait = a
  // window waiting for its calibration epoch; calibrate = building the
  // reference set of a snapshot; locate = the estimates; publish = writing them.
  obs::StageCounter stage_queue_wait, stage_calibrate, stage_locate, stage_publish;
};

// The reference set a snapshot describes, in site order (ties go to the
// earlier tag); nullopt with `error` set when it does not fit `site`.
std::optional<ReferenceSet> reference_set_of(const Site& site, const bus::CalibrationSnapshot& s,
                                             std::string& error);

class LocatorService {
 public:
  LocatorService(const dds::CommonOptions& common, const LocatorOptions& options, Site site);
  ~LocatorService();
  int run(dds::StopSource& stop);
  const LocatorCounters& counters() const { return counters_; }

  // Detection-to-estimate latency of sliding estimates, in microseconds:
  // p50 and p99 over everything published so far (0 when none).
  std::pair<double, double> latency_us() const;

 private:
  struct Calibration {
    std::uint64_t epoch;
    std::shared_ptr<const LandmarcLocator> locator;
  };
  void create_locations_writer(int strength);
  void on_snapshot(const bus::CalibrationSnapshot& s);
  void on_signals(const bus::TrackingSignals& s);
  void locate_when_calibrated(const bus::TrackingSignals& s);
  void expect_tags_of(const bus::TrackingSignals& s);  // adds its tags to expected_tags_
  void on_handover(const bus::LocatorHandover& h);
  // Carries out what a swap transition asks for, then publishes the new role.
  void apply(swap::Step step);
  void send_handover(const swap::Outgoing& message);
  void handover_tick();
  bool serves(const eprosima::fastrtps::fixed_string<64>& tag_id) const;
  void pop_pending();  // the front of pending_, its wait counted
  // Locates the waiting windows the calibration allows (all of them when
  // `force`), oldest first, one window at a time (see paced_).
  void drain_pending(bool force);
  // Locates now if the calibration is at hand; false to retry later.
  bool try_locate(const bus::TrackingSignals& s, bool force);
  void locate(const bus::TrackingSignals& s, const algorithms::Calibration& calibration);
  void tick();
  // Failover (failover_ledger.hpp): what subscribers took, the writers
  // they lost, and a resumed pause.
  struct Observed;
  void on_observed(const Observed& o);
  // Everything the listener took since the last call, to the ledger.
  void observe_taken();
  void take_over_lost_owners();
  void check_resumed();
  void drop_locations_writer();
  // Waits (bounded) until every matched subscriber acknowledged what was
  // written, so the next write of a tag does not replace it untaken.
  void wait_for_subscribers_to_take();
  // Whether each window must wait for the one before to be taken: during a
  // burst (held windows, windows that waited for calibration) and while
  // taking over, when a subscriber may not have matched the new writer yet.
  bool paced() const { return paced_ || swap_.taking_over; }

  dds::CommonOptions common_;
  LocatorOptions options_;
  Site site_;
  std::unique_ptr<WorkerPool> pool_;  // spreads one window's tags over the cores
  int k_;
  std::uint32_t shard_index_ = 0, shard_count_ = 1;
  std::unique_ptr<algorithms::Locator> algorithm_;  // per-tag state lives here
  CalibrationHistory<std::shared_ptr<const algorithms::Calibration>> calibrations_{
      dds::kCalibrationEpochs, dds::kCalibrationHistoryBytes};
  struct Pending {
    bus::TrackingSignals signals;
    std::chrono::steady_clock::time_point since;
  };
  std::deque<Pending> pending_;
  bool paced_ = false;  // a burst is being published (drain_pending, activation)
  // The tumbling window of the last estimates written, if nothing else was
  // written since: its other chunks need not wait for subscribers (their
  // tags are other tags).
  struct WindowId {
    std::uint64_t incarnation = 0;
    std::int64_t index = 0;
    bool operator==(const WindowId&) const = default;
  };
  std::optional<WindowId> last_written_window_;

  swap::Config swap_config_;
  swap::State swap_;                       // worker thread only
  swap::SharedRole shared_role_;           // the role as /healthz reads it
  std::set<std::string> expected_tags_;    // tags still to publish before releasing the old one
  std::deque<bus::TrackingSignals> held_;  // Joining: samples not published yet
  std::uint64_t last_incarnation_ = 0, last_sequence_ = 0;
  std::uint64_t previous_sequence_ = 0;  // the sample before last_sequence_, same run
  std::uint32_t last_chunk_ = 0, last_chunk_count_ = 0;  // tumbling: of the newest sample
  std::int64_t last_window_ = 0;
  SeenSamples seen_;
  dds::StopSource* stop_ = nullptr;
  int exit_code_ = dds::kExitOk;
  std::uint64_t last_estimate_wall_ns_ = 0;  // for throughput figures (stop line)

  dds::Reader<bus::CalibrationSnapshot> snapshots_;
  dds::Reader<bus::TrackingSignals> signals_;
  LocationsWriters locations_;             // created late when joining a swap
  int writer_count_ = 1;                   // of locations_, fixed at start
  std::atomic<int> locations_matched_{0};  // its subscribers, for the HTTP thread
  // landmarc/locations as a subscriber sees it (EXCLUSIVE ownership).
  dds::Reader<LocationEstimate> observed_;
  // What the ledger needs of one estimate observed_ took.
  struct Observed {
    eprosima::fastrtps::fixed_string<64> tag_id;
    std::string other_locator;  // the writing locator's id, empty if it is this one
    std::uint64_t stamp_ns = 0;
    failover::WriterKey writer{};
  };
  // Takes observed_'s samples as they arrive (on the DDS thread, or inside
  // this locator's own write) and hands them, with the writers observed_
  // lost, to the worker. Taken at once, never left to pile up: Fast DDS 2.9
  // finds each taken sample by a linear search of the reader's history, so
  // a worker busy for a window (100,000 of its own estimates arriving
  // meanwhile) would spend minutes taking them, deaf to a stop.
  class ObservedListener : public eprosima::fastdds::dds::DataReaderListener {
   public:
    void on_subscription_matched(
        eprosima::fastdds::dds::DataReader*,
        const eprosima::fastdds::dds::SubscriptionMatchedStatus& s) override;
    void on_data_available(eprosima::fastdds::dds::DataReader* reader) override;
    std::vector<failover::WriterKey> take_lost();
    std::vector<Observed> take_observed();
    // Before the listener is attached: this locator's own estimates carry no
    // locator id (most of what is observed; no string to allocate).
    void set_own_id(std::string id) { own_id_ = std::move(id); }
    // Writers matched, as the last matched event said. Read from here, not
    // by get_subscription_matched_status(): that resets the count change
    // this listener tells a lost writer by, and may run on another thread.
    int matched() const { return matched_.load(std::memory_order_relaxed); }

   private:
    std::atomic<int> matched_{0};
    std::string own_id_;
    std::mutex mutex_;
    std::vector<failover::WriterKey> lost_;
    std::vector<Observed> observed_;
  };
  ObservedListener observed_listener_;
  failover::Ledger<LocationEstimate> ledger_;
  std::set<failover::WriterKey> own_writers_;  // every locations writer this process had
  std::string publisher_seen_;                 // discovering: a locator publishing our shard
  dds::Reader<bus::LocatorHandover> handover_in_;
  dds::Writer<bus::LocatorHandover> handover_out_;
  LocatorCounters counters_;
  LocationEstimate estimate_;
  std::vector<std::uint32_t> latency_samples_us_;
  std::atomic<std::uint64_t> last_tick_ns_{0};
  std::atomic<std::uint64_t> signals_unread_{0};  // samples waiting in the signals reader
  std::unique_ptr<obs::StageMetrics> stages_;     // families in host_'s registry
  // Last: destroyed first, so HTTP stops before anything it reads goes.
  std::unique_ptr<dds::ServiceHost> host_;
};

int locator_main(int argc, char** argv);

}  // namespace landmarc::locator_service
