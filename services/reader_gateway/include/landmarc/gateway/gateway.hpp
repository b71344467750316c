#pragma once
// The reader gateway: takes detections from a source (see source.hpp: the
// simulator, a replayed readings file, readers over TCP, ...) and publishes
// them in batches on landmarc/internal/readings.

#include <atomic>
#include <memory>
#include <string>
#include <vector>

#include "landmarc/dds/health.hpp"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/dds/service_host.hpp"
#include "landmarc/gateway/counters.hpp"
#include "landmarc/gateway/ingest.hpp"
#include "landmarc/gateway/live_ingest.hpp"
#include "landmarc/gateway/source.hpp"
#include "landmarc/observability/service_observer.hpp"
#include "landmarc/site.hpp"
#include "landmarc_internalPubSubTypes.h"

namespace landmarc::gateway {

struct GatewayOptions {
  std::string source = "sim";       // a name from source_kinds()
  std::string readings;             // replay
  std::string speed = "1";          // replay and sim: factor of real time, or "max"
  double rate = 0;                  // replay: detections per second instead of file time (0 = off)
  double clock_origin_s = 0;        // sim: Unix time at which site time 0 was (0 = at start)
  std::vector<std::string> listen;  // tcp text line protocol, HOST:PORT
  std::vector<std::string> listen_proto;  // tcp Protobuf ReaderReport frames, HOST:PORT
  std::size_t max_frame_bytes = 65536;
  std::size_t max_line_bytes = 1024;
  double stall_timeout_s = 5.0;
  double idle_timeout_s = 120.0;
  double max_clock_skew_s = 10.0;        // network sources: |time_s - receive time| bound
  std::size_t max_connections = 256;     // tcp and http
  std::size_t http_threads = 8;          // http: request workers
  std::size_t max_body_bytes = 1 << 20;  // http: larger bodies get 413
  std::size_t max_connections_per_address = 16;
  std::vector<std::string> allow;  // network: CIDR ranges readers may connect from (empty: any)
  std::string tokens;              // network: file of reader_id,token lines (empty: no auth)
  std::string tls_cert, tls_key;   // network: TLS on every ingest listener when set
  std::string tls_client_ca;       // network: require client certificates from this CA
  std::string mqtt_url = "mqtt://127.0.0.1:1883";
  std::vector<std::string> mqtt_subscribe;  // FILTER=FORMAT
  std::string mqtt_client_id = "landmarc-gateway";
  std::string mqtt_username, mqtt_password_file;
  std::string mqtt_ca, mqtt_cert, mqtt_key;
  std::size_t mqtt_max_payload = 262144;
  std::string id_map;                  // mqtt: external_id,site_id lines
  std::string event_time = "payload";  // mqtt: payload (when it has one) or receive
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

class Gateway final : private SourceHost {
 public:
  // Validates options against the site; throws dds::ConfigError.
  Gateway(const dds::CommonOptions& common, const GatewayOptions& options, Site site);
  ~Gateway() override;
  // Runs the source until it ends or stop() is called. Returns the exit code.
  int run(dds::StopSource& stop);
  const GatewayCounters& counters() const { return counters_; }
  // Bound TCP ports, after run() started listening (for tests using port 0).
  std::vector<int> bound_ports() const;

 private:
  Batcher& batcher() override { return *batcher_; }
  dds::Writer<bus::TruthPosition>& truth_writer() override { return truth_writer_; }
  void heartbeat(bool force = false) override;
  void wait_for_subscriber(dds::StopSource& stop) override;
  void finish_stream() override;
  void drain() override;

  dds::CommonOptions common_;
  GatewayOptions options_;
  Site site_;
  const SourceKind* kind_ = nullptr;
  GatewayCounters counters_;
  std::unique_ptr<LiveIngest> ingest_;
  std::unique_ptr<Source> source_;
  std::unique_ptr<Batcher> batcher_;
  dds::Writer<bus::TruthPosition> truth_writer_;
  double speed_ = 1;  // 0 = as fast as possible
  std::atomic<bool> running_{false};
  std::unique_ptr<obs::StageMetrics> stages_;  // families in host_'s registry
  // Last, so destroyed first: HTTP stopped before anything it reads goes.
  std::unique_ptr<dds::ServiceHost> host_;
};

int gateway_main(int argc, char** argv);

}  // namespace landmarc::gateway
