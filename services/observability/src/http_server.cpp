#include "landmarc/observability/http_server.hpp"

#include <fmt/format.h>
#include <httplib.h>
#include <sys/socket.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <stdexcept>

namespace landmarc::obs {

namespace {
// Each open live stream holds a worker; the pool leaves room for scrapes.
constexpr std::size_t kWorkerThreads = 16;

std::int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}
}  // namespace

HttpServer::HttpServer(std::shared_ptr<ServiceMetrics> metrics, HealthCheck health)
    : metrics_(std::move(metrics)),
      health_(std::move(health)),
      server_(std::make_unique<httplib::Server>()) {
  server_->new_task_queue = [] { return new httplib::ThreadPool(kWorkerThreads); };
  // SO_REUSEADDR only: httplib's default also sets SO_REUSEPORT, which lets a
  // second service bind a port in use and silently share its traffic.
  server_->set_socket_options([](int sock) {
    int yes = 1;
    ::setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
  });
  server_->set_keep_alive_timeout(2);
  server_->set_read_timeout(5);
  server_->set_write_timeout(5);

  server_->Get("/metrics", [this](const httplib::Request&, httplib::Response& res) {
    res.set_content(metrics_->scrape(), "text/plain; version=0.0.4; charset=utf-8");
  });
  server_->Get("/healthz", [this](const httplib::Request&, httplib::Response& res) {
    Health h;
    try {
      h = health_ ? health_() : Health{true, "running"};
      // A service that says it is fine but has stopped producing is not.
      if (h.ok && output_watch_)
        if (auto stalled = output_watch_->check(output_(), steady_ns())) h = {false, *stalled};
    } catch (const std::exception& e) {
      h = {false, fmt::format("health check failed: {}", e.what())};
    }
    metrics_->set_healthy(h.ok);
    res.status = h.ok ? 200 : 503;
    res.set_content(fmt::format("{}: {}\n", h.ok ? "ok" : "unhealthy", h.detail), "text/plain");
  });
  server_->set_exception_handler(
      [](const httplib::Request& req, httplib::Response& res, std::exception_ptr ep) {
        std::string what = "unknown error";
        try {
          if (ep) std::rethrow_exception(ep);
        } catch (const std::exception& e) {
          what = e.what();
        } catch (...) {
        }
        spdlog::warn("http: {} {} failed: {}", req.method, req.path, what);
        res.status = 500;
        res.set_content(fmt::format("{{\"error\": \"internal error\"}}\n"), "application/json");
      });
}

HttpServer::~HttpServer() { stop(); }

void HttpServer::watch_output(std::string what, double timeout_s,
                              std::function<std::uint64_t()> output) {
  if (thread_.joinable()) throw std::logic_error("watch_output after start");
  output_watch_ = std::make_unique<OutputWatch>(std::move(what), timeout_s, steady_ns());
  output_ = std::move(output);
}

int HttpServer::start(const std::string& host, int port) {
  if (thread_.joinable()) throw std::runtime_error("http server already started");
  const int bound = port == 0 ? server_->bind_to_any_port(host) : server_->bind_to_port(host, port)
                                                                       ? port
                                                                       : -1;
  if (bound <= 0)
    throw std::runtime_error(fmt::format("http: cannot listen on {}:{}", host, port));
  port_ = bound;
  thread_ = std::thread([this] { server_->listen_after_bind(); });
  // stop() is a no-op until the loop runs, so wait for it to avoid a lost stop.
  for (int i = 0; i < 5000 && !server_->is_running(); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  spdlog::info("http: serving /metrics and /healthz on {}:{}", host, port_);
  return port_;
}

void HttpServer::stop() {
  for (auto& hook : stop_hooks_) hook();
  if (thread_.joinable()) {
    server_->stop();
    thread_.join();
  }
}

bool HttpServer::running() const { return server_->is_running(); }

void HttpServer::on_stop(std::function<void()> hook) { stop_hooks_.push_back(std::move(hook)); }

}  // namespace landmarc::obs
