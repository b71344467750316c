#pragma once
// The HTTP side of a LANDMARC service: /metrics (Prometheus text format) and
// /healthz (200 only while the service says it is connected and processing,
// 503 with the reason otherwise), on a background thread. The accuracy
// monitor adds the dashboard routes (dashboard.hpp) to the same server.

#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "landmarc/observability/metrics.hpp"

#include "landmarc/observability/output_watch.hpp"

namespace httplib {
class Server;
}

namespace landmarc::obs {

struct Health {
  bool ok = false;
  std::string detail;  // why not, or what it is doing; shown in the /healthz body
};
using HealthCheck = std::function<Health()>;

class HttpServer {
 public:
  HttpServer(std::shared_ptr<ServiceMetrics> metrics, HealthCheck health);
  ~HttpServer();
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Binds host:port (port 0 picks a free one) and serves in the background.
  // Returns the bound port; throws std::runtime_error naming host:port when
  // it cannot listen.
  int start(const std::string& host, int port);
  // Ends every open connection (live streams included) and joins the thread.
  void stop();
  int port() const { return port_; }
  bool running() const;

  // Routes of other components, added before start().
  httplib::Server& native() { return *server_; }
  // Called first thing in stop(), so that long-lived handlers can end.
  void on_stop(std::function<void()> hook);
  // /healthz also fails once `output` (a running total, read on the HTTP
  // threads: atomics only) has not grown for `timeout_s` (0: never). Call
  // before start().
  void watch_output(std::string what, double timeout_s, std::function<std::uint64_t()> output);

 private:
  std::shared_ptr<ServiceMetrics> metrics_;
  HealthCheck health_;
  std::unique_ptr<httplib::Server> server_;
  std::thread thread_;
  std::vector<std::function<void()>> stop_hooks_;
  std::unique_ptr<OutputWatch> output_watch_;
  std::function<std::uint64_t()> output_;
  int port_ = 0;
};

}  // namespace landmarc::obs
