#include "landmarc/hub_service/hub_service.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include <fastdds/dds/core/LoanableSequence.hpp>

#include <algorithm>
#include <cmath>

#include "landmarc/cli_checks.hpp"
#include "landmarc/dds/location_checks.hpp"
#include "landmarc/dds/service_main.hpp"
#include "landmarc/input_limits.hpp"

namespace landmarc::hub {

void add_hub_options(CLI::App& app, HubOptions& o) {
  auto& s = o.server;
  app.add_option("--http-host", s.host, "Address the API listens on (0.0.0.0 in containers)")
      ->capture_default_str();
  app.add_option("--http-port", s.port, "Port of the omlox API, /metrics and /healthz; 0: any")
      ->capture_default_str()
      ->each([&s](const std::string&) { s.port_given = true; })
      ->check(CLI::Range(0, 65535));
  app.add_option("--db", o.db,
                 "History store: an SQLite file (PATH or sqlite:PATH) or postgresql://... "
                 "(docs/hub.md)")
      ->capture_default_str();
  app.add_option("--token-file", o.token_file,
                 "Bearer tokens that may read and write, one per line; without it every write "
                 "is refused")
      ->check(CLI::ExistingFile);
  app.add_option("--read-token-file", o.read_token_file,
                 "Read-only bearer tokens, one per line; given, reads and the WebSocket need a "
                 "token too")
      ->check(CLI::ExistingFile);
  app.add_flag("--auth-reads", o.auth_reads, "Reads and the WebSocket need a bearer token too");
  app.add_option("--tls-cert", s.tls_cert, "PEM certificate chain: serve HTTPS and WSS")
      ->check(CLI::ExistingFile);
  app.add_option("--tls-key", s.tls_key, "PEM private key of --tls-cert")->check(CLI::ExistingFile);
  app.add_option("--cors-origin", s.cors_origins,
                 "Origin allowed to call the API from a browser (repeatable; * for any)");
  app.add_option("--max-body", s.max_body_bytes, "Largest request body in bytes (413 beyond)")
      ->capture_default_str()
      ->check(CLI::Range(std::size_t{1024}, std::size_t{64} << 20));
  app.add_option("--max-connections", s.max_connections,
                 "Open HTTP and WebSocket connections; further ones are closed at once")
      ->capture_default_str()
      ->check(CLI::Range(std::size_t{1}, std::size_t{100'000}));
  app.add_option("--idle-timeout", s.idle_timeout_s, "Seconds an idle HTTP connection is kept")
      ->capture_default_str()
      ->check(cli_checks::Positive);
  app.add_option("--provider-type", o.provider_type,
                 "omlox provider_type of the locations (default: rfid for power-level sites, "
                 "ibeacon for RSSI sites)")
      ->check(CLI::IsMember(
          {"rfid", "ibeacon", "wifi", "uwb", "ble-aoa", "ble-mesh", "virtual", "unknown"}));
  app.add_option("--floor", o.floor, "omlox floor of the locations")->capture_default_str();
  app.add_option("--batch-ms", o.batch_ms,
                 "Milliseconds a location may wait before its batch is stored")
      ->capture_default_str()
      ->check(cli_checks::Positive);
  app.add_option("--batch-max", o.batch_max, "Locations per stored batch at most")
      ->capture_default_str()
      ->check(CLI::Range(std::size_t{1}, std::size_t{1'000'000}));
  app.add_option("--max-pending", o.max_pending,
                 "Locations held while the store fails; beyond, the oldest are dropped (counted)")
      ->capture_default_str()
      ->check(CLI::Range(std::size_t{1}, std::size_t{100'000'000}));
  app.add_option("--mqtt-url", o.mqtt_url,
                 "Also publish locations and fence events as omlox JSON to this MQTT broker, "
                 "mqtt://HOST[:PORT], or mqtts://HOST[:PORT] for TLS (docs/hub.md)");
  app.add_option("--mqtt-ca", o.mqtt_ca,
                 "mqtts: PEM file of the CA the broker's certificate must chain to "
                 "(default: the system's CAs)")
      ->check(CLI::ExistingFile);
  app.add_option("--mqtt-cert", o.mqtt_cert, "mqtts: PEM client certificate, if the broker asks")
      ->check(CLI::ExistingFile);
  app.add_option("--mqtt-key", o.mqtt_key, "mqtts: PEM private key of --mqtt-cert")
      ->check(CLI::ExistingFile);
  app.add_option("--mqtt-username", o.mqtt_username, "MQTT user name at the broker, if it asks");
  app.add_option("--mqtt-password-file", o.mqtt_password_file,
                 "File whose first line is the MQTT password (needs --mqtt-username)")
      ->check(CLI::ExistingFile);
  app.add_option("--mqtt-prefix", o.mqtt_prefix,
                 "MQTT topic prefix: PREFIX/location_updates/TAG, PREFIX/fence_events/ZONE")
      ->capture_default_str();
  app.add_option("--retention-age", o.retention_age_s,
                 "Seconds of history kept (0: forever); applied every --retention-interval")
      ->capture_default_str()
      ->check(cli_checks::NonNegative);
  app.add_option("--retention-bytes", o.retention_bytes,
                 "Largest history store in bytes (0: no bound); the oldest go first")
      ->capture_default_str();
  app.add_option("--retention-interval", o.retention_interval_s,
                 "Seconds between two applications of the retention bounds")
      ->capture_default_str()
      ->check(cli_checks::Positive);
}

std::vector<Zone> site_zones(const Site& site) {
  std::vector<Zone> out;
  for (const auto& z : site.zones) {
    Zone zone;
    zone.id = z.id;
    zone.name = z.name;
    if (z.center) {
      zone.shape = Zone::Shape::Circle;
      zone.center = {z.center->x(), z.center->y()};
      zone.radius_m = z.radius_m;
    } else {
      zone.shape = Zone::Shape::Polygon;
      for (const auto& p : z.polygon) zone.polygon.push_back({p.x(), p.y()});
    }
    zone.z_min = z.z_min;
    zone.z_max = z.z_max;
    zone.floor = z.floor;
    zone.tolerance_m = z.tolerance_m;
    zone.exit_delay_s = z.exit_delay_s;
    zone.min_dwell_s = z.min_dwell_s;
    zone.timeout_s = z.timeout_s;
    out.push_back(std::move(zone));
  }
  return out;
}

namespace {

// An id as one MQTT topic level: no level separator or wildcard in it.
std::string mqtt_topic_part(std::string id) {
  for (char& c : id)
    if (c == '/' || c == '+' || c == '#') c = '_';
  return id;
}

}  // namespace

HubService::HubService(const dds::CommonOptions& common, const HubOptions& options, Site site)
    : common_(common), options_(options), site_(std::move(site)) {
  context_.provider_type = options_.provider_type.empty()
                               ? (site_.signal == SignalKind::PowerLevel ? "rfid" : "ibeacon")
                               : options_.provider_type;
  context_.floor = options_.floor;
  try {
    if (!options_.token_file.empty()) access_.tokens.load(options_.token_file, Grant::Write);
    if (!options_.read_token_file.empty())
      access_.tokens.load(options_.read_token_file, Grant::Read);
  } catch (const std::invalid_argument& e) {
    throw dds::ConfigError(e.what());
  }
  access_.reads_need_token = options_.auth_reads || !options_.read_token_file.empty();
  if (access_.reads_need_token && access_.tokens.empty())
    throw dds::ConfigError("--auth-reads: no token file gives a token (--token-file)");

  std::vector<std::string> known;
  for (const auto& t : site_.tracking_tags) known.push_back(t.id);
  try {
    state_ = std::make_unique<HubState>(open_history_store(options_.db), site_zones(site_),
                                        options_.floor, std::move(known));
  } catch (const StoreError& e) {
    throw dds::ConfigError(fmt::format("--db {}: {}", options_.db, e.what()));
  } catch (const std::invalid_argument& e) {
    throw dds::ConfigError(fmt::format("{}: {}", common_.site, e.what()));
  }
  for (const auto& r : state_->latest_all()) newest_[r.tag_id] = r.event_ns;

  api_ = std::make_unique<HubApi>(*state_, access_, context_,
                                  [this](const ApiRequest& r) { return service_route(r); });
  try {
    server_ = std::make_unique<HubServer>(options_.server, *api_, access_);
  } catch (const std::invalid_argument& e) {
    throw dds::ConfigError(e.what());
  }

  if (!options_.mqtt_url.empty()) {
    try {
      mqtt_ = std::make_unique<MqttOut>(
          MqttOutOptions{options_.mqtt_url, options_.mqtt_ca, options_.mqtt_cert, options_.mqtt_key,
                         options_.mqtt_username, options_.mqtt_password_file, options_.mqtt_prefix,
                         "landmarc-hub-" + common_.id});
    } catch (const std::invalid_argument& e) {
      throw dds::ConfigError(e.what());
    }
  }

  host_ = std::make_unique<dds::ServiceHost>(
      dds::HostOptions{{common_.domain, "landmarc-hub/" + common_.id, common_.transport},
                       "hub",
                       common_.id,
                       obs::HttpOptions{"127.0.0.1", -1, false, 0}});
  auto& node = host_->node();
  locations_ = node.reader<LocationEstimatePubSubType>(dds::kLocations);
  accuracy_ = node.reader<AccuracyReportPubSubType>(dds::kAccuracy);
  fence_writer_ = node.writer<FenceEventPubSubType>(dds::kFenceEvents);
  host_->observe([this] { return health(); });
  host_->observer().on_scrape([this](obs::ServiceMetrics& m) {
    obs::mirror(m.detections_in(), counters_.locations_in.load());
    obs::mirror(m.detections_out(), counters_.stored.load());
    obs::mirror(m.detections_rejected("stale"), counters_.stale.load());
    obs::mirror(m.detections_rejected("bad_value"), counters_.bad_values.load());
    obs::mirror(m.detections_rejected("dropped_store_failing"), counters_.dropped.load());
    obs::mirror(m.counter("landmarc_hub_store_failures_total", "Batches the store refused"),
                counters_.store_failures.load());
    obs::mirror(m.counter("landmarc_hub_batches_total", "Batches stored"),
                counters_.batches.load());
    obs::mirror(m.counter("landmarc_hub_fence_events_total", "Zone entries and exits decided"),
                counters_.fence_events.load());
    const auto& a = api_->counters();
    obs::mirror(m.counter("landmarc_hub_requests_total", "API requests"), a.requests.load());
    obs::mirror(m.counter("landmarc_hub_bad_requests_total", "API requests answered 400"),
                a.bad_requests.load());
    obs::mirror(m.connections_rejected("unauthenticated"), a.unauthenticated.load());
    obs::mirror(m.connections_rejected("forbidden"), a.forbidden.load());
    const auto& s = server_->counters();
    obs::mirror(m.connections_rejected("too_many_connections"), s.connections_refused.load());
    obs::mirror(m.connections_rejected("body_too_large"), s.bodies_too_large.load());
    obs::mirror(m.connections_rejected("tls_failed"), s.tls_failed.load());
    obs::mirror(m.connections_rejected("ws_not_authorized"), s.ws_refused.load());
    obs::mirror(m.connections_rejected("origin_not_allowed"), s.ws_origin_refused.load());
    obs::mirror(m.counter("landmarc_hub_ws_messages_total", "WebSocket messages sent"),
                s.ws_messages_out.load());
    obs::mirror(
        m.counter("landmarc_hub_ws_dropped_total", "WebSocket messages dropped for slow clients"),
        s.ws_messages_dropped.load());
    if (mqtt_) {
      obs::mirror(m.counter("landmarc_hub_mqtt_published_total", "MQTT messages queued"),
                  mqtt_->published());
      obs::mirror(m.counter("landmarc_hub_mqtt_failed_total", "MQTT messages not queued"),
                  mqtt_->failed());
    }
    m.queue_depth("ws_clients").Set(static_cast<double>(s.ws_clients.load()));
    m.queue_depth("pending_locations").Set(static_cast<double>(pending_depth_.load()));
    m.set_matched(std::string(dds::kLocations.topic), "reader", locations_.matched());
    m.set_matched(std::string(dds::kAccuracy.topic), "reader", accuracy_.matched());
    m.set_matched(std::string(dds::kFenceEvents.topic), "writer", fence_writer_.matched());
  });
}

HubService::~HubService() {
  if (server_) server_->stop();
}

ApiResponse HubService::service_route(const ApiRequest& r) {
  if (r.target == "/metrics") {
    auto& m = host_->observer().metrics();
    m.set_healthy(health().ok);
    return {200, m.scrape(), "text/plain; version=0.0.4"};
  }
  if (r.target == "/healthz") {
    const auto h = health();
    return {h.ok ? 200 : 503, h.detail + "\n", "text/plain"};
  }
  return {0, "", ""};
}

obs::Health HubService::health() const {
  const auto tick = last_tick_ns_.load();
  if (tick == 0 || dds::monotonic_ns() - tick > 5'000'000'000ull)
    return {false, "worker loop not running"};
  if (store_failing_) return {false, fmt::format("history store ({}) failing", options_.db)};
  return {true,
          fmt::format("{} locations stored, {} fence events, store {}", counters_.stored.load(),
                      counters_.fence_events.load(), state_->store_kind())};
}

void HubService::on_location(const LocationEstimate& e) {
  counters_.locations_in.fetch_add(1, std::memory_order_relaxed);
  const std::string tag = e.tag_id().to_string();
  if (!dds::usable_location(e)) {
    if (counters_.bad_values.fetch_add(1, std::memory_order_relaxed) == 0)
      spdlog::warn(
          "tag '{}': location without an id or with a non-finite coordinate; not stored "
          "(counted as bad_value)",
          escape_for_log(tag));
    return;
  }
  const auto stamp = static_cast<std::int64_t>(e.stamp_ns());
  // Redelivered (a restart of ours or of a locator) or out of order.
  auto& newest = newest_[tag];
  if (newest != 0 && stamp <= newest) {
    counters_.stale.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  newest = stamp;
  LocationRecord r;
  r.tag_id = tag;
  r.x = e.position().x();
  r.y = e.position().y();
  r.z = e.position().z();
  r.event_ns = stamp;
  r.received_ns = static_cast<std::int64_t>(dds::wall_ns());
  r.accuracy_m = state_->accuracy_for(tag);
  r.provider_id = e.locator_id().to_string();
  r.algorithm = e.algorithm().to_string();
  if (pending_.empty()) {
    oldest_pending_ = std::chrono::steady_clock::now();
    oldest_pending_event_ns_ = stamp;
  }
  oldest_pending_event_ns_ = std::min(oldest_pending_event_ns_, stamp);
  pending_.push_back(std::move(r));
  if (stamp > newest_event_ns_) {
    newest_event_ns_ = stamp;
    newest_event_at_ = std::chrono::steady_clock::now();
  }
  // While the store fails, the tick retries (every --batch-ms): retrying on
  // every arrival would redo the whole held batch per location.
  if (pending_.size() >= options_.batch_max && !store_failing_) flush();
}

// While samples keep coming the drain does not return to the tick, so a
// batch that is due is stored here (otherwise, at high rates, locations
// waited for whole 5,000-location batches, seconds unacknowledged).
void HubService::drain_locations() {
  locations_.drain([this](const LocationEstimate& e, const auto&) {
    on_location(e);
    if (!pending_.empty() && !store_failing_ &&
        std::chrono::steady_clock::now() - oldest_pending_ >=
            std::chrono::duration<double, std::milli>(options_.batch_ms))
      flush();
  });
}

void HubService::flush() {
  if (pending_.empty()) return;
  std::vector<FenceEventRecord> events;
  try {
    events = state_->store_batch(pending_);
  } catch (const StoreError& e) {
    counters_.store_failures.fetch_add(1);
    if (!store_failing_.exchange(true))
      spdlog::error("history store: {}; {} locations held, retried every {} ms", e.what(),
                    pending_.size(), options_.batch_ms);
    if (pending_.size() > options_.max_pending) {
      const auto drop = pending_.size() - options_.max_pending;
      pending_.erase(pending_.begin(), pending_.begin() + static_cast<std::ptrdiff_t>(drop));
      counters_.dropped.fetch_add(drop);
    }
    pending_depth_ = pending_.size();
    return;
  }
  if (store_failing_.exchange(false)) spdlog::info("history store works again");
  counters_.stored.fetch_add(pending_.size(), std::memory_order_relaxed);
  counters_.batches.fetch_add(1, std::memory_order_relaxed);
  const std::int64_t sent = static_cast<std::int64_t>(dds::wall_ns());
  std::vector<nlohmann::json> items;
  items.reserve(pending_.size());
  for (const auto& r : pending_) {
    items.push_back(location_json(r, context_, sent));
    if (mqtt_)
      mqtt_->publish("location_updates/" + mqtt_topic_part(r.tag_id), items.back().dump(), 0);
  }
  server_->publish(kTopicLocations, std::move(items));
  pending_.clear();
  pending_depth_ = 0;
  publish_events(events);
}

void HubService::publish_events(const std::vector<FenceEventRecord>& events) {
  if (events.empty()) return;
  counters_.fence_events.fetch_add(events.size(), std::memory_order_relaxed);
  std::vector<nlohmann::json> items;
  FenceEvent sample;
  sample.hub_id(common_.id.substr(0, 64));
  for (const auto& e : events) {
    items.push_back(fence_event_json(e));
    if (mqtt_) mqtt_->publish("fence_events/" + mqtt_topic_part(e.zone_id), items.back().dump(), 1);
    sample.zone_id(e.zone_id.substr(0, 64));
    sample.tag_id(e.tag_id.substr(0, 64));
    sample.event_type(event_type_name(e.kind));
    sample.position().x(e.x);
    sample.position().y(e.y);
    sample.position().z(e.z);
    sample.stamp_ns(static_cast<std::uint64_t>(e.event_ns));
    if (!fence_writer_.write(sample))
      spdlog::warn("could not publish the {} of tag {} in zone {}", event_type_name(e.kind),
                   escape_for_log(e.tag_id), escape_for_log(e.zone_id));
    spdlog::info("{} {} zone {} at ({:.2f}, {:.2f})", escape_for_log(e.tag_id),
                 e.kind == FenceEventRecord::Kind::Entry ? "entered" : "left",
                 escape_for_log(e.zone_id), e.x, e.y);
  }
  server_->publish(kTopicFenceEvents, std::move(items));
}

void HubService::tick() {
  last_tick_ns_ = dds::monotonic_ns();
  const auto now = std::chrono::steady_clock::now();
  if (!pending_.empty() &&
      now - oldest_pending_ >= std::chrono::duration<double, std::milli>(options_.batch_ms))
    flush();
  if (newest_event_ns_ != 0 && !store_failing_) {
    // Event time goes on between fixes at the rate of the wall clock.
    const auto since = std::chrono::duration_cast<std::chrono::nanoseconds>(now - newest_event_at_);
    // Not past a fix still waiting in the batch: it may bring the tag back
    // (or keep it inside) before the exit the engine would otherwise decide.
    std::int64_t clock = newest_event_ns_ + since.count();
    if (!pending_.empty()) clock = std::min(clock, oldest_pending_event_ns_ - 1);
    try {
      publish_events(state_->expire(clock));
    } catch (const StoreError& e) {
      counters_.store_failures.fetch_add(1);
      spdlog::error("history store: {} (storing exits)", e.what());
    }
  }
  if ((options_.retention_age_s > 0 || options_.retention_bytes > 0) &&
      now - last_retention_ >= std::chrono::duration<double>(options_.retention_interval_s)) {
    last_retention_ = now;
    try {
      const auto removed =
          state_->apply_retention({options_.retention_age_s, options_.retention_bytes},
                                  static_cast<std::int64_t>(dds::wall_ns()));
      if (removed) spdlog::info("retention: {} rows removed", removed);
    } catch (const StoreError& e) {
      spdlog::error("history store: {} (retention)", e.what());
    }
  }
  host_->health().maybe_publish(
      counters_.locations_in.load(), counters_.stale.load() + counters_.dropped.load(),
      fmt::format("{} locations in, {} stored, {} fence events", counters_.locations_in.load(),
                  counters_.stored.load(), counters_.fence_events.load()));
}

int HubService::run(dds::StopSource& stop) {
  auto drain = [this] {
    accuracy_.drain([this](const AccuracyReport& a, const auto&) {
      counters_.accuracy_in.fetch_add(1, std::memory_order_relaxed);
      // Published as a location's `accuracy`, which JSON cannot hold otherwise.
      if (!std::isfinite(a.p90_m()) || a.p90_m() < 0) {
        if (counters_.bad_accuracy.fetch_add(1, std::memory_order_relaxed) == 0)
          spdlog::warn("accuracy report of scope '{}': p90 {} is not a finite number >= 0; ignored",
                       escape_for_log(a.scope().to_string()), a.p90_m());
        return;
      }
      state_->set_accuracy(a.scope().to_string(), a.p90_m());
    });
    drain_locations();
  };
  host_->on_data(locations_.get(), drain);
  host_->on_data(accuracy_.get(), drain);
  const int port = server_->start();
  spdlog::info(
      "omlox hub API on {}://{}:{}/v2 (WebSocket /v2/ws/socket), history in {} ({}), "
      "{} zones, domain {}",
      options_.server.tls_cert.empty() ? "http" : "https", options_.server.host, port, options_.db,
      state_->store_kind(), state_->zones().size(), common_.domain);
  host_->run(stop, std::chrono::milliseconds(20), [this] { tick(); });
  drain();
  flush();
  server_->stop();
  fence_writer_.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(2, 0));
  spdlog::info(
      "stopped: {} locations in, {} stored in {} batches ({} stale, {} dropped, {} bad), {} "
      "fence events, {} accuracy reports ignored; peak RSS {} KiB",
      counters_.locations_in.load(), counters_.stored.load(), counters_.batches.load(),
      counters_.stale.load(), counters_.dropped.load(), counters_.bad_values.load(),
      counters_.fence_events.load(), counters_.bad_accuracy.load(), dds::peak_rss_kib());
  return dds::kExitOk;
}

int hub_main(int argc, char** argv) {
  return dds::service_main<HubService, HubOptions>(
      argc, argv,
      "LANDMARC location hub: history, zones and fence events, the omlox hub API v2 "
      "(README, \"Location hub\"; docs/hub.md)",
      "landmarc-hub", "hub", add_hub_options);
}

}  // namespace landmarc::hub
