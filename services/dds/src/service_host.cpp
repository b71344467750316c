#include "landmarc/dds/service_host.hpp"

#include <stdexcept>

namespace landmarc::dds {

ServiceHost::ServiceHost(const HostOptions& options)
    : options_(options),
      node_(std::make_unique<Node>(options.node)),
      dispatcher_(std::make_unique<Dispatcher>()) {}

ServiceHost::~ServiceHost() {
  // The order is the point: nothing the HTTP handlers or the waitset may
  // touch goes before they are stopped.
  stop_observer();
  observer_.reset();
  dispatcher_.reset();
  health_.reset();
  node_.reset();
}

void ServiceHost::observe(obs::HealthCheck health) {
  health_ = std::make_unique<HealthPublisher>(*node_, options_.role, options_.id);
  observer_ =
      std::make_unique<obs::ServiceObserver>(options_.role, options_.http, std::move(health));
}

void ServiceHost::observe(ExternalObserver observer) {
  if (!observer.start || !observer.stop)
    throw std::logic_error("ServiceHost::observe: an external observer needs start and stop");
  health_ = std::make_unique<HealthPublisher>(*node_, options_.role, options_.id);
  external_ = std::move(observer);
}

void ServiceHost::on_data(eprosima::fastdds::dds::DataReader* reader, std::function<void()> drain) {
  dispatcher_->add(reader, std::move(drain));
}

void ServiceHost::stop_observer() {
  if (observer_) observer_->stop();
  if (external_) external_->stop();
}

void ServiceHost::run(StopSource& stop, std::chrono::milliseconds tick_period,
                      const std::function<void()>& tick) {
  if (!observer_ && !external_) throw std::logic_error("ServiceHost::run before observe()");
  // Stops HTTP on every way out of this function, exceptions included.
  struct ObserverGuard {
    ServiceHost& host;
    ~ObserverGuard() { host.stop_observer(); }
  } guard{*this};
  auto* dispatcher = dispatcher_.get();
  const auto registration = stop.on_stop([dispatcher] { dispatcher->stop(); });
  if (observer_) observer_->start();
  if (external_) external_->start();
  dispatcher_->run(tick_period, tick);
}

}  // namespace landmarc::dds
