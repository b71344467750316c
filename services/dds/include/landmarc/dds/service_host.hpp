#pragma once
// What a service process owns besides its own logic, in one object whose
// construction and destruction orders are fixed: the DDS participant
// (with the endpoints created from it), the heartbeat publisher, the HTTP
// observer (/metrics, /healthz) and the WaitSet dispatcher.
//
// Start: participant, then (by the service) endpoints, heartbeat, observer,
// dispatcher; run() starts HTTP last. Stop, also when run() or the service
// throws: HTTP first (its handlers read the service's state), then the
// dispatcher's conditions, the heartbeat writer, and the participant with
// every endpoint. The stop callback is deregistered before run() returns.
//
// A service declares its ServiceHost as its LAST member, so that it is
// destroyed first, before anything its HTTP handlers may read.

#include <chrono>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "landmarc/dds/health.hpp"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/observability/service_observer.hpp"

namespace landmarc::dds {

struct HostOptions {
  NodeOptions node;
  std::string role;  // gateway, aggregator, locator, monitor
  std::string id;    // instance id
  obs::HttpOptions http;
};

class ServiceHost {
 public:
  // Creates the participant (throws ConfigError or DdsError).
  explicit ServiceHost(const HostOptions& options);
  ~ServiceHost();
  ServiceHost(const ServiceHost&) = delete;
  ServiceHost& operator=(const ServiceHost&) = delete;

  Node& node() { return *node_; }

  // The second step, once the service has created its endpoints: the
  // heartbeat and the observer with the service's health check (run on the
  // HTTP thread: read atomics only).
  void observe(obs::HealthCheck health);
  // The same for a service with an HTTP observer of its own (the monitor's
  // dashboard): the host starts it in run() and stops it first, as its own.
  struct ExternalObserver {
    std::function<int()> start;  // the port, or -1 when HTTP is off
    std::function<void()> stop;
  };
  void observe(ExternalObserver observer);
  HealthPublisher& health() { return *health_; }
  obs::ServiceObserver& observer() { return *observer_; }

  // Readers whose data wake the worker; `drain` runs on the worker thread.
  void on_data(eprosima::fastdds::dds::DataReader* reader, std::function<void()> drain);

  // Starts HTTP, runs the dispatcher until `stop` (calling `tick` at least
  // every `tick_period`), then stops HTTP, also when a handler throws.
  void run(StopSource& stop, std::chrono::milliseconds tick_period,
           const std::function<void()>& tick);
  // Stops the observer's HTTP server: no handler runs after this returns.
  void stop_observer();

 private:
  HostOptions options_;
  // Destroyed bottom-up: observer, dispatcher, heartbeat, then the node.
  std::unique_ptr<Node> node_;
  std::unique_ptr<HealthPublisher> health_;
  std::unique_ptr<Dispatcher> dispatcher_;
  std::unique_ptr<obs::ServiceObserver> observer_;
  std::optional<ExternalObserver> external_;
};

}  // namespace landmarc::dds
