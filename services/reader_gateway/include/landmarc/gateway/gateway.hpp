#pragma once
// The reader gateway: takes detections from a source (the simulator, a
// replayed readings file, or a TCP ingest server for real readers) and
// publishes them in batches on landmarc/internal/readings.

#include <array>
#include <atomic>
#include <memory>
#include <string>
#include <vector>

#include "landmarc/dds/health.hpp"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/gateway/ingest.hpp"
#include "landmarc/observability/service_observer.hpp"
#include "landmarc/site.hpp"
#include "landmarc_internalPubSubTypes.h"

namespace landmarc::gateway {

struct GatewayOptions {
  std::string source = "sim";       // sim | replay | tcp
  std::string readings;             // replay
  std::string speed = "1";          // replay and sim: factor of real time, or "max"
  double rate = 0;                  // replay: detections per second instead of file time (0 = off)
  std::vector<std::string> listen;  // tcp text line protocol, HOST:PORT
  std::vector<std::string> listen_proto;  // tcp Protobuf ReaderReport frames, HOST:PORT
  std::size_t max_frame_bytes = 65536;
  std::size_t max_line_bytes = 1024;
  double stall_timeout_s = 5.0;
  std::size_t max_connections = 256;
  std::size_t max_connections_per_address = 16;
  std::vector<std::string> allow;  // tcp: CIDR ranges readers may connect from (empty: any)
  std::string tokens;              // tcp: file of reader_id,token lines (empty: no auth)
  std::string tls_cert, tls_key;   // tcp: TLS on every ingest listener when set
  std::string tls_client_ca;       // tcp: require client certificates from this CA
  std::size_t batch_size = 1000;
  double flush_ms = 1.0;
  double duration_s = 0;      // sim: stop after this much site time (0 = run until stopped)
  std::uint64_t seed = 1;     // sim
  double truth_period_s = 1;  // sim: ground truth published every this much site time
  bool wait_for_subscriber = true;
  int wait_readers = 1;   // readings readers that must be matched before a replay/sim starts
  obs::HttpOptions http;  // /metrics and /healthz (docs/observability.md)
};

void add_gateway_options(CLI::App& app, GatewayOptions& options);

// Why a TCP connection was closed before it could deliver detections.
enum class Refusal {
  NotAllowed,       // peer address not in --allow
  AddressLimit,     // --max-connections-per-address reached
  ConnectionLimit,  // --max-connections reached
  Unauthenticated,  // no, malformed or wrong AUTH / auth_token in time
  TlsFailed,        // TLS handshake failed or did not finish in time
  kCount
};
// The Prometheus cause label: not_allowed, address_limit, ...
std::string_view cause_label(Refusal r);

// Counters, readable from any thread (for heartbeats and a metrics endpoint).
struct GatewayCounters {
  std::atomic<std::uint64_t> detections_in{0};   // accepted from the source
  std::atomic<std::uint64_t> detections_out{0};  // published
  std::atomic<std::uint64_t> batches_out{0};
  std::atomic<std::uint64_t> rejected{0};
  std::atomic<std::uint64_t> unknown_reader{0};
  std::atomic<std::uint64_t> wrong_reader{0};  // part of `rejected`
  std::atomic<std::uint64_t> write_failures{0};
  std::atomic<std::uint64_t> connections_open{0};
  std::atomic<std::uint64_t> connections_closed{0};
  std::array<std::atomic<std::uint64_t>, static_cast<std::size_t>(Refusal::kCount)> refused{};
  void refuse(Refusal r) { refused[static_cast<std::size_t>(r)].fetch_add(1); }
};

class Gateway {
 public:
  // Validates options against the site; throws dds::ConfigError.
  Gateway(const dds::CommonOptions& common, const GatewayOptions& options, Site site);
  ~Gateway();
  // Runs the source until it ends or stop() is called. Returns the exit code.
  int run(dds::StopSource& stop);
  const GatewayCounters& counters() const { return counters_; }
  // Bound TCP ports, after run() started listening (for tests using port 0).
  std::vector<int> bound_ports() const;

 private:
  class Batcher;
  class TcpServer;
  int run_replay(dds::StopSource& stop);
  int run_sim(dds::StopSource& stop);
  int run_tcp(dds::StopSource& stop);
  void wait_for_subscriber(dds::StopSource& stop);
  void finish_stream();
  void heartbeat(bool force = false);

  dds::CommonOptions common_;
  GatewayOptions options_;
  Site site_;
  std::unique_ptr<dds::Node> node_;
  std::unique_ptr<Batcher> batcher_;
  dds::Writer<bus::TruthPosition> truth_writer_;
  std::unique_ptr<dds::HealthPublisher> health_;
  std::unique_ptr<TcpServer> tcp_;
  GatewayCounters counters_;
  double speed_ = 1;  // 0 = as fast as possible
  std::unique_ptr<obs::ServiceObserver> observer_;
  std::atomic<bool> running_{false};
};

int gateway_main(int argc, char** argv);

}  // namespace landmarc::gateway
