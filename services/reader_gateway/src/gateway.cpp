#include "landmarc/gateway/gateway.hpp"
#include "landmarc/dds/service_main.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include <chrono>
#include <map>
#include <thread>

#include "batcher.hpp"
#include "landmarc/cli_checks.hpp"
#include "landmarc/csv.hpp"

namespace landmarc::gateway {

using Clock = std::chrono::steady_clock;

std::string_view cause_label(Refusal r) {
  switch (r) {
    case Refusal::NotAllowed:
      return "not_allowed";
    case Refusal::AddressLimit:
      return "address_limit";
    case Refusal::ConnectionLimit:
      return "connection_limit";
    case Refusal::Unauthenticated:
      return "unauthenticated";
    case Refusal::TlsFailed:
      return "tls_failed";
    case Refusal::Idle:
      return "idle";
    case Refusal::Evicted:
      return "evicted";
    case Refusal::kCount:
      break;
  }
  return "?";
}

void add_gateway_options(CLI::App& app, GatewayOptions& o) {
  obs::add_http_options(app, o.http, -1);
  std::vector<std::string> names;
  std::string help = "Where detections come from:";
  for (const auto& k : source_kinds()) {
    names.emplace_back(k.name);
    help += fmt::format(" {} ({});", k.name, k.summary);
  }
  help.back() = ' ';
  app.add_option("--source", o.source, help)->capture_default_str()->check(CLI::IsMember(names));
  app.add_option("--readings", o.readings, "replay: readings CSV (time_s,reader_id,tag_id,value)");
  app.add_option("--speed", o.speed,
                 "replay/sim: multiple of real time (e.g. 1, 20), or max for as fast as possible")
      ->capture_default_str();
  app.add_option("--rate", o.rate,
                 "replay: pace at this many detections per second instead of by time_s")
      ->check(cli_checks::NonNegative);
  app.add_option("--clock-origin", o.clock_origin_s,
                 "sim: Unix time (s) at which site time 0 was, so that a restarted gateway goes "
                 "on with the site clock instead of starting again at 0 (default: at start)")
      ->check(cli_checks::NonNegative);
  app.add_option("--max-clock-skew", o.max_clock_skew_s,
                 "network sources: a detection whose time_s is further than this many seconds "
                 "from its receive time is rejected (clock_skew)")
      ->capture_default_str()
      ->check(cli_checks::Positive);
  app.add_option("--idle-timeout", o.idle_timeout_s,
                 "tcp: seconds a connection may go without a complete line or frame")
      ->capture_default_str()
      ->check(cli_checks::Positive);
  app.add_option(
      "--listen", o.listen,
      "tcp: HOST:PORT for the text line protocol (repeatable); http: HOST:PORT to serve");
  app.add_option("--listen-proto", o.listen_proto,
                 "tcp: HOST:PORT for length-delimited Protobuf ReaderReport frames (repeatable)");
  app.add_option("--max-frame-bytes", o.max_frame_bytes, "tcp: larger frames close the connection")
      ->capture_default_str()
      ->check(CLI::Range(16, 16 * 1024 * 1024));
  app.add_option("--max-line-bytes", o.max_line_bytes, "tcp: longer lines close the connection")
      ->capture_default_str()
      ->check(CLI::Range(16, 1024 * 1024));
  app.add_option("--stall-timeout", o.stall_timeout_s,
                 "tcp: seconds a frame or line may take from its first byte to its last, and a "
                 "new connection for its TLS handshake and its authentication")
      ->capture_default_str()
      ->check(cli_checks::Positive);
  app.add_option("--max-connections", o.max_connections, "tcp/http: concurrent connections")
      ->capture_default_str()
      ->check(CLI::Range(1, 65536));
  app.add_option("--max-connections-per-address", o.max_connections_per_address,
                 "tcp: concurrent connections from one peer address")
      ->capture_default_str()
      ->check(CLI::Range(1, 65536));
  app.add_option("--http-threads", o.http_threads, "http: threads serving requests")
      ->capture_default_str()
      ->check(CLI::Range(1, 256));
  app.add_option("--max-body-bytes", o.max_body_bytes, "http: larger request bodies get 413")
      ->capture_default_str()
      ->check(CLI::Range(64, 64 * 1024 * 1024));
  app.add_option(
      "--allow", o.allow,
      "tcp/http: accept connections only from this CIDR range, e.g. 10.0.0.0/8 or ::1/128 "
      "(repeatable; default: any address)");
  app.add_option("--tokens", o.tokens,
                 "tcp/http: file of reader_id,token lines; connections must authenticate first "
                 "(http: Authorization: Bearer TOKEN)");
  app.add_option(
      "--tls-cert", o.tls_cert,
      "tcp/http: PEM certificate (chain) of the gateway; turns on TLS for every listener");
  app.add_option("--tls-key", o.tls_key, "tcp/http: PEM private key of --tls-cert (unencrypted)");
  app.add_option(
      "--tls-client-ca", o.tls_client_ca,
      "tcp/http: PEM CA file; readers must present a certificate it signed (mutual TLS)");
  app.add_option("--mqtt-url", o.mqtt_url, "mqtt: the broker, mqtt://HOST[:PORT] or mqtts://...")
      ->capture_default_str();
  app.add_option("--mqtt-subscribe", o.mqtt_subscribe,
                 "mqtt: FILTER=FORMAT, e.g. 'espresense/devices/#=espresense' (repeatable; "
                 "formats espresense, ruuvi, landmarc)");
  app.add_option("--mqtt-client-id", o.mqtt_client_id,
                 "mqtt: fixed client id of the persistent session")
      ->capture_default_str();
  app.add_option("--mqtt-username", o.mqtt_username, "mqtt: user name at the broker");
  app.add_option("--mqtt-password-file", o.mqtt_password_file,
                 "mqtt: file whose first line is the password");
  app.add_option("--mqtt-ca", o.mqtt_ca, "mqtts: PEM CA the broker's certificate must chain to");
  app.add_option("--mqtt-cert", o.mqtt_cert, "mqtts: PEM client certificate");
  app.add_option("--mqtt-key", o.mqtt_key, "mqtts: PEM key of --mqtt-cert");
  app.add_option("--mqtt-max-payload", o.mqtt_max_payload,
                 "mqtt: larger messages are rejected (oversized)")
      ->capture_default_str()
      ->check(CLI::Range(64, 16 * 1024 * 1024));
  app.add_option("--id-map", o.id_map,
                 "mqtt/http: file of external_id,site_id lines mapping MACs and node names to the "
                 "site's reader and tag ids");
  app.add_option(
         "--event-time", o.event_time,
         "mqtt/http: payload (the payload's time when it has one, else the receive time) or "
         "receive")
      ->capture_default_str()
      ->check(CLI::IsMember({"payload", "receive"}));
  app.add_option("--batch-size", o.batch_size, "Detections per published sample (at most 4096)")
      ->capture_default_str()
      ->check(CLI::Range(1, 4096));
  app.add_option("--flush-ms", o.flush_ms,
                 "Publish a partial batch once its first detection is this old")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 10000.0));
  app.add_option("--duration", o.duration_s, "sim: stop after this much site time (0: never)")
      ->check(cli_checks::NonNegative);
  app.add_option("--seed", o.seed, "sim: random seed")->capture_default_str();
  app.add_option("--truth-period", o.truth_period_s,
                 "sim: site seconds between ground-truth samples")
      ->capture_default_str()
      ->check(cli_checks::Positive);
  app.add_flag("!--no-wait", o.wait_for_subscriber,
               "replay/sim: start at once instead of waiting for an aggregator");
  // Readings are VOLATILE: a subscriber that is not matched yet misses them.
  // The monitor reads them too, so one match may not be the aggregator's.
  app.add_option("--wait-readers", o.wait_readers,
                 "replay/sim: readings subscribers (aggregator, monitor) to wait for")
      ->capture_default_str()
      ->check(cli_checks::Positive);
}

Gateway::Gateway(const dds::CommonOptions& common, const GatewayOptions& options, Site site)
    : common_(common), options_(options), site_(std::move(site)) {
  if (options_.speed == "max") {
    speed_ = 0;
  } else {
    auto s = parse_finite(options_.speed);
    if (!s || *s <= 0)
      throw dds::ConfigError(
          fmt::format("--speed: '{}' is not a positive number or max", options_.speed));
    speed_ = *s;
  }
  kind_ = find_source(options_.source);
  if (!kind_) throw dds::ConfigError(fmt::format("--source: unknown source '{}'", options_.source));
  if (options_.source != "replay" && !options_.readings.empty())
    throw dds::ConfigError("--readings is only used with --source replay");
  if (options_.source != "sim" && options_.clock_origin_s > 0)
    throw dds::ConfigError("--clock-origin is only used with --source sim");
  const bool tls = !options_.tls_cert.empty() || !options_.tls_key.empty();
  if (!kind_->network && (tls || !options_.tls_client_ca.empty() || !options_.allow.empty() ||
                          !options_.tokens.empty()))
    throw dds::ConfigError(
        fmt::format("--allow, --tokens and --tls-* are not used with --source {}", kind_->name));
  if (tls && (options_.tls_cert.empty() || options_.tls_key.empty()))
    throw dds::ConfigError("--tls-cert and --tls-key are given together");
  if (!options_.tls_client_ca.empty() && !tls)
    throw dds::ConfigError("--tls-client-ca needs --tls-cert and --tls-key");
  ingest_ = std::make_unique<LiveIngest>(site_, counters_, options_.max_clock_skew_s);
  // Before DDS: a bad tokens file, certificate or address fails fast.
  source_ = kind_->make(SourceContext{options_, site_, counters_, *ingest_, speed_});
  host_ = std::make_unique<dds::ServiceHost>(
      dds::HostOptions{{common_.domain, "landmarc-gateway/" + common_.id, common_.transport},
                       "gateway",
                       common_.id,
                       options_.http});
  batcher_ = std::make_unique<Batcher>(host_->node(), common_.id, counters_, options_.batch_size,
                                       options_.flush_ms, site_);
  truth_writer_ = host_->node().writer<bus::TruthPositionPubSubType>(dds::kTruth);
  host_->observe([this] {
    if (!running_) return obs::Health{false, "not running"};
    if (batcher_->writer().matched() == 0)
      return obs::Health{false, fmt::format("no aggregator matched on {}", dds::kReadings.topic)};
    return obs::Health{true, fmt::format("{} detections out", counters_.detections_out.load())};
  });
  auto& observer = host_->observer();
  stages_ = std::make_unique<obs::StageMetrics>(observer.metrics());
  observer.watch_output("detections out", [this] { return counters_.detections_out.load(); });
  observer.on_scrape([this](obs::ServiceMetrics& m) {
    obs::mirror(m.detections_in(), counters_.detections_in.load());
    obs::mirror(m.detections_out(), counters_.detections_out.load());
    // One series per cause label; causes without a label of their own add
    // up to bad_input.
    std::map<std::string_view, std::uint64_t> by_label;
    for (std::size_t i = 1; i < counters_.rejected_by.size(); ++i)
      by_label[metric_label(static_cast<Reject>(i))] += counters_.rejected_by[i].load();
    for (const auto& [label, n] : by_label)
      obs::mirror(m.detections_rejected(std::string(label)), n);
    if (kind_->network)
      for (std::size_t i = 0; i < counters_.refused.size(); ++i)
        obs::mirror(m.connections_rejected(std::string(cause_label(static_cast<Refusal>(i)))),
                    counters_.refused[i].load());
    obs::mirror(m.detections_rejected("write_failed"), counters_.write_failures.load());
    // connections_open already goes down on close.
    m.queue_depth("connections").Set(static_cast<double>(counters_.connections_open.load()));
    m.set_matched(std::string(dds::kReadings.topic), "writer", batcher_->writer().matched());
    stages_->mirror("decode", counters_.stage_decode);
    stages_->mirror("batch", counters_.stage_batch);
    stages_->mirror("publish", counters_.stage_publish);
  });
}

Gateway::~Gateway() {
  // HTTP first, then the source (its threads write to the batcher), then
  // the participant with every endpoint.
  if (host_) host_->stop_observer();
  source_.reset();
  host_.reset();
}

std::vector<int> Gateway::bound_ports() const { return source_->ports(); }

void Gateway::heartbeat(bool force) {
  host_->health().maybe_publish(
      counters_.detections_out.load(), counters_.rejected.load(),
      fmt::format("{}: {} in, {} published in {} batches, {} rejected", options_.source,
                  counters_.detections_in.load(), counters_.detections_out.load(),
                  counters_.batches_out.load(), counters_.rejected.load()),
      force);
}

void Gateway::wait_for_subscriber(dds::StopSource& stop) {
  if (!options_.wait_for_subscriber) return;
  auto last_log = std::chrono::steady_clock::now();
  while (!stop.stop_requested() && batcher_->writer().matched() < options_.wait_readers) {
    if (std::chrono::steady_clock::now() - last_log > std::chrono::seconds(5)) {
      spdlog::info("waiting for an aggregator on domain {}", common_.domain);
      last_log = std::chrono::steady_clock::now();
    }
    heartbeat();
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

namespace {

void wait_acknowledged(dds::Writer<bus::ReadingBatch>& writer, int seconds) {
  const auto rc =
      writer.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(seconds, 0));
  if (rc != eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK)
    spdlog::warn("readings not acknowledged by every subscriber within {} s", seconds);
}

}  // namespace

void Gateway::finish_stream() {
  batcher_->flush(nullptr);
  batcher_->flush(nullptr, /*end_of_stream=*/true);
  // Give reliable delivery time to complete before the participant goes.
  wait_acknowledged(batcher_->writer(), 10);
  spdlog::info("end of stream announced after {} detections in {} batches",
               counters_.detections_out.load(), counters_.batches_out.load());
}

void Gateway::drain() {
  batcher_->flush(nullptr);
  wait_acknowledged(batcher_->writer(), 2);
}

int Gateway::run(dds::StopSource& stop) {
  // The source runs its own loop on this thread (the host's dispatcher has
  // no readers to wait on); the host owns the participant, heartbeat and
  // HTTP, and their order.
  host_->observer().start();
  running_ = true;
  struct Stopped {
    Gateway& g;
    ~Stopped() {
      g.running_ = false;
      g.host_->stop_observer();
    }
  } stopped{*this};
  return source_->run(*this, stop);
}

int gateway_main(int argc, char** argv) {
  return dds::service_main<Gateway, GatewayOptions>(
      argc, argv, "LANDMARC reader gateway: publishes reader detections on DDS", "landmarc-gateway",
      "gateway", add_gateway_options);
}

}  // namespace landmarc::gateway
