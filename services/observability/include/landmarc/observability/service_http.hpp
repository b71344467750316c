#pragma once
// The --http-host / --http-port flags every LANDMARC service takes, and
// starting its HttpServer from them.

#include <string>

#include "landmarc/observability/http_server.hpp"

// Declared only: CLI11 is header-only and costs seconds per translation unit
// that includes it; the .cpp files that register options include it.
namespace CLI {
class App;
}  // namespace CLI

namespace landmarc::obs {

struct HttpOptions {
  std::string host = "127.0.0.1";  // containers pass 0.0.0.0
  int port = -1;                   // -1: off; 0: any free port
  bool port_given = false;         // set by the parser when --http-port was on the command line
  double unhealthy_after_s = 0;    // --unhealthy-after: /healthz fails when output stops (0: never)
};

// default_port: what --http-port is without the flag (-1 = no HTTP).
void add_http_options(CLI::App& app, HttpOptions& options, int default_port);

// Starts `server` as the options say; returns the port, or -1 when HTTP is
// off. A port given on the command line must be had (std::runtime_error
// naming host:port otherwise); the default port, when taken, is only warned
// about, so that several services on one machine still run.
int start_http(HttpServer& server, const HttpOptions& options);

}  // namespace landmarc::obs
