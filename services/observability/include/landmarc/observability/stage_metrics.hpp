#pragma once
// Where a service's time goes, per stage of its pipeline (docs/observability.md,
// "Stage counters"): landmarc_stage_seconds_total{stage} is the wall time spent
// in the stage, landmarc_stage_items_total{stage} what it handled (detections,
// windows, tag vectors, estimates). The worker counts in atomics, reading the
// clock once per batch, window or sample and never per detection; a scrape
// copies the totals into Prometheus.

#include <atomic>
#include <chrono>
#include <cstdint>
#include <string>

#include "landmarc/observability/metrics.hpp"

namespace landmarc::obs {

struct StageCounter {
  std::atomic<std::uint64_t> ns{0};
  std::atomic<std::uint64_t> items{0};

  void add(std::chrono::steady_clock::duration spent, std::uint64_t n) {
    const auto d = std::chrono::duration_cast<std::chrono::nanoseconds>(spent).count();
    ns.fetch_add(d > 0 ? static_cast<std::uint64_t>(d) : 0, std::memory_order_relaxed);
    items.fetch_add(n, std::memory_order_relaxed);
  }
  double seconds() const { return static_cast<double>(ns.load(std::memory_order_relaxed)) / 1e9; }
};

// Adds the time from construction to destruction, and `items`, to a stage.
class StageTimer {
 public:
  explicit StageTimer(StageCounter& stage, std::uint64_t items = 0)
      : stage_(stage), items_(items), start_(std::chrono::steady_clock::now()) {}
  ~StageTimer() { stage_.add(std::chrono::steady_clock::now() - start_, items_); }
  StageTimer(const StageTimer&) = delete;
  StageTimer& operator=(const StageTimer&) = delete;
  void set_items(std::uint64_t n) { items_ = n; }

 private:
  StageCounter& stage_;
  std::uint64_t items_;
  std::chrono::steady_clock::time_point start_;
};

// The two Prometheus families; one per service, mirrored from a scrape hook.
class StageMetrics {
 public:
  explicit StageMetrics(ServiceMetrics& m)
      : seconds_(prometheus::BuildCounter()
                     .Name("landmarc_stage_seconds_total")
                     .Help("Wall time spent in each stage of the service's pipeline")
                     .Labels({{"service", m.service()}})
                     .Register(m.registry())),
        items_(prometheus::BuildCounter()
                   .Name("landmarc_stage_items_total")
                   .Help("Items handled by each stage (detections, windows, vectors, estimates)")
                   .Labels({{"service", m.service()}})
                   .Register(m.registry())) {}

  // On the HTTP thread: reads atomics only.
  void mirror(const std::string& stage, const StageCounter& c) {
    auto& s = seconds_.Add({{"stage", stage}});
    if (const double t = c.seconds(); t > s.Value()) s.Increment(t - s.Value());
    auto& n = items_.Add({{"stage", stage}});
    if (const auto v = static_cast<double>(c.items.load(std::memory_order_relaxed)); v > n.Value())
      n.Increment(v - n.Value());
  }

 private:
  prometheus::Family<prometheus::Counter>& seconds_;
  prometheus::Family<prometheus::Counter>& items_;
};

}  // namespace landmarc::obs
