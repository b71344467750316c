#include "landmarc/observability/service_observer.hpp"

#include <cmath>

namespace landmarc::obs {

void mirror(prometheus::Counter& counter, std::uint64_t total) {
  const double delta = static_cast<double>(total) - counter.Value();
  if (delta > 0) counter.Increment(delta);
}

ServiceObserver::ServiceObserver(std::string service, HttpOptions options, HealthCheck health)
    : metrics_(std::make_shared<ServiceMetrics>(std::move(service))),
      options_(std::move(options)),
      http_(std::make_unique<HttpServer>(metrics_, std::move(health))) {}

ServiceObserver::~ServiceObserver() { stop(); }

void ServiceObserver::on_scrape(std::function<void(ServiceMetrics&)> fill) {
  metrics_->on_scrape(std::move(fill));
}

void ServiceObserver::watch_output(std::string what, std::function<std::uint64_t()> output) {
  http_->watch_output(std::move(what), options_.unhealthy_after_s, std::move(output));
}

int ServiceObserver::start() { return start_http(*http_, options_); }

void ServiceObserver::stop() {
  if (http_) http_->stop();
}

}  // namespace landmarc::obs
