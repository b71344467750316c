#pragma once
// Prometheus metrics of one LANDMARC service. Every service owns one
// ServiceMetrics and registers what it measures through the named helpers, so
// that metric names and labels are the same across services (listed in
// docs/observability.md). Every series carries the label service="<name>".
// Hot paths should keep the returned references: lookups take a lock.

#include <prometheus/counter.h>
#include <prometheus/family.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

#include <array>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace landmarc::obs {

class ServiceMetrics {
 public:
  explicit ServiceMetrics(std::string service);

  const std::string& service() const { return service_; }
  prometheus::Registry& registry() { return *registry_; }

  // Detections (readings) taken in, passed on, and rejected by cause
  // ("unknown_reader", "bad_value", "late", "queue_full", ...).
  prometheus::Counter& detections_in();
  prometheus::Counter& detections_out();
  prometheus::Counter& detections_rejected(const std::string& cause);
  // Connections refused or closed before they could deliver data, by cause
  // ("not_allowed", "unauthenticated", "tls_failed", ...).
  prometheus::Counter& connections_rejected(const std::string& cause);
  // Items waiting in a named queue.
  prometheus::Gauge& queue_depth(const std::string& queue);

  // Location estimates written; also feeds landmarc_estimates_per_second,
  // the rate over the last kRateWindow seconds.
  void estimates_published(std::uint64_t n = 1);
  // Seconds from the newest detection used to the estimate being written.
  prometheus::Histogram& estimate_latency();

  // Accuracy figures of a scope ("all", a tag id, "reference-loo").
  void set_accuracy(const std::string& scope, double p50_m, double p90_m, std::uint64_t count);
  // 1 while the alarm (kind, subject) is raised, 0 once cleared.
  void set_alarm(const std::string& kind, const std::string& subject, bool active);
  // Alarms of a kind raised now.
  void set_alarms_active(const std::string& kind, std::size_t count);
  // Remote endpoints matched on a topic; role is "writer" or "reader" (ours).
  void set_matched(const std::string& topic, const std::string& role, int count);
  // 1 when the health check last passed.
  void set_healthy(bool healthy);

  // Called at the start of every scrape, e.g. to copy a service's own
  // counters into these metrics.
  void on_scrape(std::function<void(ServiceMetrics&)> hook);

  // A service-specific counter, labelled like the rest.
  prometheus::Counter& counter(const std::string& name, const std::string& help);

  // Everything in the Prometheus text exposition format (version 0.0.4).
  std::string scrape();

  static constexpr int kRateWindow = 10;

 private:
  std::string service_;
  std::shared_ptr<prometheus::Registry> registry_;
  prometheus::Family<prometheus::Counter>& detections_in_;
  prometheus::Family<prometheus::Counter>& detections_out_;
  prometheus::Family<prometheus::Counter>& rejected_;
  prometheus::Family<prometheus::Counter>& connections_rejected_;
  prometheus::Family<prometheus::Gauge>& queue_depth_;
  prometheus::Family<prometheus::Counter>& estimates_;
  prometheus::Family<prometheus::Gauge>& estimates_rate_;
  prometheus::Family<prometheus::Histogram>& latency_;
  prometheus::Family<prometheus::Gauge>& accuracy_p50_;
  prometheus::Family<prometheus::Gauge>& accuracy_p90_;
  prometheus::Family<prometheus::Gauge>& accuracy_count_;
  prometheus::Family<prometheus::Gauge>& alarm_active_;
  prometheus::Family<prometheus::Gauge>& alarms_active_;
  prometheus::Family<prometheus::Gauge>& matched_;
  prometheus::Family<prometheus::Gauge>& healthy_;
  prometheus::Family<prometheus::Gauge>& info_;
  prometheus::Counter* estimates_total_;
  prometheus::Gauge* estimates_per_second_;
  prometheus::Histogram* latency_histogram_;

  std::mutex hooks_mutex_;
  std::vector<std::function<void(ServiceMetrics&)>> scrape_hooks_;

  // Estimates counted per wall-clock second, for the rate.
  std::mutex rate_mutex_;
  std::array<std::uint64_t, kRateWindow + 1> per_second_{};
  std::int64_t current_second_ = 0;
  std::chrono::steady_clock::time_point started_;
  void roll_to(std::int64_t second);  // rate_mutex_ held
};

}  // namespace landmarc::obs
