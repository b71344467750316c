#include "landmarc/observability/service_http.hpp"

#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

namespace landmarc::obs {

void add_http_options(CLI::App& app, HttpOptions& o, int default_port) {
  o.port = default_port;
  app.add_option("--http-host", o.host, "Address for /metrics, /healthz (and the dashboard)")
      ->capture_default_str();
  app.add_option("--http-port", o.port,
                 "Port for /metrics, /healthz (and the dashboard); 0 = any free port, -1 = off")
      ->capture_default_str()
      ->check(CLI::Range(-1, 65535))
      ->each([&o](const std::string&) { o.port_given = true; });
  app.add_option("--unhealthy-after", o.unhealthy_after_s,
                 "Seconds without new output after which /healthz answers 503 (a service that "
                 "is up but produces nothing is not healthy); 0 = never")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 86400.0));
}

int start_http(HttpServer& server, const HttpOptions& o) {
  if (o.port < 0) return -1;
  try {
    return server.start(o.host, o.port);
  } catch (const std::runtime_error& e) {
    if (o.port_given) throw;
    spdlog::warn("{} (the default port is taken; pass --http-port to choose another)", e.what());
    return -1;
  }
}

}  // namespace landmarc::obs
