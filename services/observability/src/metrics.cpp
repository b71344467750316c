#include "landmarc/observability/metrics.hpp"

#include <prometheus/text_serializer.h>

#include <algorithm>

namespace landmarc::obs {

namespace {

using prometheus::BuildCounter;
using prometheus::BuildGauge;
using prometheus::BuildHistogram;

prometheus::Labels service_label(const std::string& service) { return {{"service", service}}; }

// Latency buckets from a millisecond to a minute: tumbling windows of the
// paper's power-level readers make latencies of tens of seconds normal.
const prometheus::Histogram::BucketBoundaries& latency_buckets() {
  static const prometheus::Histogram::BucketBoundaries b = {
      0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60};
  return b;
}

}  // namespace

ServiceMetrics::ServiceMetrics(std::string service)
    : service_(std::move(service)),
      registry_(std::make_shared<prometheus::Registry>()),
      detections_in_(BuildCounter()
                         .Name("landmarc_detections_in_total")
                         .Help("Detections received")
                         .Labels(service_label(service_))
                         .Register(*registry_)),
      detections_out_(BuildCounter()
                          .Name("landmarc_detections_out_total")
                          .Help("Detections passed on downstream")
                          .Labels(service_label(service_))
                          .Register(*registry_)),
      rejected_(BuildCounter()
                    .Name("landmarc_detections_rejected_total")
                    .Help("Detections rejected, by cause")
                    .Labels(service_label(service_))
                    .Register(*registry_)),
      connections_rejected_(BuildCounter()
                                .Name("landmarc_connections_rejected_total")
                                .Help("Connections closed before they could deliver data, by cause")
                                .Labels(service_label(service_))
                                .Register(*registry_)),
      queue_depth_(BuildGauge()
                       .Name("landmarc_queue_depth")
                       .Help("Items waiting in a queue")
                       .Labels(service_label(service_))
                       .Register(*registry_)),
      estimates_(BuildCounter()
                     .Name("landmarc_estimates_total")
                     .Help("Location estimates written")
                     .Labels(service_label(service_))
                     .Register(*registry_)),
      estimates_rate_(BuildGauge()
                          .Name("landmarc_estimates_per_second")
                          .Help("Location estimates written per second, over the last 10 s")
                          .Labels(service_label(service_))
                          .Register(*registry_)),
      latency_(BuildHistogram()
                   .Name("landmarc_estimate_latency_seconds")
                   .Help("Newest detection used to estimate written, seconds")
                   .Labels(service_label(service_))
                   .Register(*registry_)),
      accuracy_p50_(BuildGauge()
                        .Name("landmarc_accuracy_p50_meters")
                        .Help("Median location error of a scope, metres")
                        .Labels(service_label(service_))
                        .Register(*registry_)),
      accuracy_p90_(BuildGauge()
                        .Name("landmarc_accuracy_p90_meters")
                        .Help("90th percentile location error of a scope, metres")
                        .Labels(service_label(service_))
                        .Register(*registry_)),
      accuracy_count_(BuildGauge()
                          .Name("landmarc_accuracy_errors")
                          .Help("Errors behind the accuracy figures of a scope")
                          .Labels(service_label(service_))
                          .Register(*registry_)),
      alarm_active_(BuildGauge()
                        .Name("landmarc_alarm_active")
                        .Help("1 while an alarm is raised, 0 once cleared")
                        .Labels(service_label(service_))
                        .Register(*registry_)),
      alarms_active_(BuildGauge()
                         .Name("landmarc_alarms_active")
                         .Help("Alarms of a kind raised now")
                         .Labels(service_label(service_))
                         .Register(*registry_)),
      matched_(BuildGauge()
                   .Name("landmarc_dds_matched_endpoints")
                   .Help("Remote DDS endpoints matched with ours, by topic and our role")
                   .Labels(service_label(service_))
                   .Register(*registry_)),
      healthy_(BuildGauge()
                   .Name("landmarc_healthy")
                   .Help("1 when the service last reported itself connected and processing")
                   .Labels(service_label(service_))
                   .Register(*registry_)),
      info_(BuildGauge()
                .Name("landmarc_up")
                .Help("Always 1: the service is running")
                .Labels(service_label(service_))
                .Register(*registry_)),
      estimates_total_(&estimates_.Add({})),
      estimates_per_second_(&estimates_rate_.Add({})),
      latency_histogram_(&latency_.Add({}, latency_buckets())),
      started_(std::chrono::steady_clock::now()) {
  info_.Add({}).Set(1);
  healthy_.Add({}).Set(0);
  detections_in_.Add({});
  detections_out_.Add({});
}

prometheus::Counter& ServiceMetrics::detections_in() { return detections_in_.Add({}); }
prometheus::Counter& ServiceMetrics::detections_out() { return detections_out_.Add({}); }
prometheus::Counter& ServiceMetrics::detections_rejected(const std::string& cause) {
  return rejected_.Add({{"cause", cause}});
}
prometheus::Counter& ServiceMetrics::connections_rejected(const std::string& cause) {
  return connections_rejected_.Add({{"cause", cause}});
}
prometheus::Gauge& ServiceMetrics::queue_depth(const std::string& queue) {
  return queue_depth_.Add({{"queue", queue}});
}
prometheus::Histogram& ServiceMetrics::estimate_latency() { return *latency_histogram_; }

void ServiceMetrics::roll_to(std::int64_t second) {
  if (second <= current_second_) return;
  const auto slots = static_cast<std::int64_t>(per_second_.size());
  for (std::int64_t s = current_second_ + 1; s <= std::min(second, current_second_ + slots); ++s)
    per_second_[static_cast<std::size_t>(s % slots)] = 0;
  current_second_ = second;
}

void ServiceMetrics::estimates_published(std::uint64_t n) {
  estimates_total_->Increment(static_cast<double>(n));
  const auto second =
      std::chrono::duration_cast<std::chrono::seconds>(std::chrono::steady_clock::now() - started_)
          .count();
  std::lock_guard lock(rate_mutex_);
  roll_to(second);
  per_second_[static_cast<std::size_t>(second % static_cast<std::int64_t>(per_second_.size()))] +=
      n;
}

void ServiceMetrics::set_accuracy(const std::string& scope, double p50_m, double p90_m,
                                  std::uint64_t count) {
  accuracy_p50_.Add({{"scope", scope}}).Set(p50_m);
  accuracy_p90_.Add({{"scope", scope}}).Set(p90_m);
  accuracy_count_.Add({{"scope", scope}}).Set(static_cast<double>(count));
}

void ServiceMetrics::set_alarm(const std::string& kind, const std::string& subject, bool active) {
  alarm_active_.Add({{"kind", kind}, {"subject", subject}}).Set(active ? 1 : 0);
}

void ServiceMetrics::set_alarms_active(const std::string& kind, std::size_t count) {
  alarms_active_.Add({{"kind", kind}}).Set(static_cast<double>(count));
}

void ServiceMetrics::set_matched(const std::string& topic, const std::string& role, int count) {
  matched_.Add({{"topic", topic}, {"role", role}}).Set(count);
}

void ServiceMetrics::set_healthy(bool healthy) { healthy_.Add({}).Set(healthy ? 1 : 0); }

prometheus::Counter& ServiceMetrics::counter(const std::string& name, const std::string& help) {
  return BuildCounter()
      .Name(name)
      .Help(help)
      .Labels(service_label(service_))
      .Register(*registry_)
      .Add({});
}

void ServiceMetrics::on_scrape(std::function<void(ServiceMetrics&)> hook) {
  std::lock_guard lock(hooks_mutex_);
  scrape_hooks_.push_back(std::move(hook));
}

std::string ServiceMetrics::scrape() {
  {
    std::lock_guard lock(hooks_mutex_);
    for (auto& hook : scrape_hooks_) hook(*this);
  }
  {
    const auto second = std::chrono::duration_cast<std::chrono::seconds>(
                            std::chrono::steady_clock::now() - started_)
                            .count();
    std::lock_guard lock(rate_mutex_);
    roll_to(second);
    // Completed seconds only: the current one is still filling.
    const std::int64_t span = std::clamp<std::int64_t>(second, 1, kRateWindow);
    const auto slots = static_cast<std::int64_t>(per_second_.size());
    std::uint64_t sum = 0;
    for (std::int64_t s = second - span; s < second; ++s)
      if (s >= 0) sum += per_second_[static_cast<std::size_t>(s % slots)];
    estimates_per_second_->Set(static_cast<double>(sum) / static_cast<double>(span));
  }
  return prometheus::TextSerializer().Serialize(registry_->Collect());
}

}  // namespace landmarc::obs
