#pragma once
// /metrics and /healthz for a LANDMARC service with little wiring: the
// service keeps counting in its own atomic counters, and a scrape hook
// copies them into the standard metrics (metrics.hpp) when Prometheus asks.

#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "landmarc/observability/http_server.hpp"
#include "landmarc/observability/metrics.hpp"
#include "landmarc/observability/service_http.hpp"

namespace landmarc::obs {

// Raises a counter to `total` (a running total kept elsewhere).
void mirror(prometheus::Counter& counter, std::uint64_t total);

class ServiceObserver {
 public:
  ServiceObserver(std::string service, HttpOptions options, HealthCheck health);
  ~ServiceObserver();

  ServiceMetrics& metrics() { return *metrics_; }
  // Runs before every scrape (on the HTTP thread: read atomics only).
  void on_scrape(std::function<void(ServiceMetrics&)> fill);

  // /healthz also fails once `output` (a running total; atomics only) has
  // not grown for --unhealthy-after seconds. Before start().
  void watch_output(std::string what, std::function<std::uint64_t()> output);

  int start();  // the port, or -1 when HTTP is off
  void stop();

 private:
  std::shared_ptr<ServiceMetrics> metrics_;
  HttpOptions options_;
  std::unique_ptr<HttpServer> http_;
};

}  // namespace landmarc::obs
