#pragma once
// landmarc-hub: a DDS client of landmarc/locations and landmarc/accuracy that
// keeps every location in a history store, decides zone entries and exits,
// publishes them on landmarc/fence_events, and serves the omlox hub API v2
// (REST and WebSocket) to applications (docs/hub.md).

#include <atomic>
#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "landmarc.h"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/dds/service_host.hpp"
#include "landmarc/hub/model.hpp"
#include "landmarc/hub_service/api.hpp"
#include "landmarc/hub_service/hub_state.hpp"
#include "landmarc/hub_service/mqtt_out.hpp"
#include "landmarc/hub_service/server.hpp"
#include "landmarc/site.hpp"
#include "landmarcPubSubTypes.h"

namespace landmarc::hub {

struct HubOptions {
  ServerOptions server;
  std::string db = "landmarc-hub.sqlite";  // sqlite:PATH, a plain path, or postgresql://...
  std::string token_file, read_token_file;
  bool auth_reads = false;
  std::string provider_type;  // default: rfid for power-level sites, ibeacon for RSSI
  int floor = 0;
  double batch_ms = 100;
  std::size_t batch_max = 5000;
  std::size_t max_pending = 1'000'000;       // held while the store fails; the oldest go beyond
  std::string mqtt_url;                      // mqtt[s]://HOST[:PORT]: omlox JSON over MQTT too
  std::string mqtt_ca, mqtt_cert, mqtt_key;  // mqtts: broker CA, optional client certificate
  std::string mqtt_username, mqtt_password_file;
  std::string mqtt_prefix = "landmarc/hub";
  double retention_age_s = 0;
  std::uint64_t retention_bytes = 0;
  double retention_interval_s = 60;  // how often retention runs
};

void add_hub_options(CLI::App& app, HubOptions& options);

// The site's zones in the hub's model.
std::vector<Zone> site_zones(const Site& site);

struct HubCounters {
  std::atomic<std::uint64_t> locations_in{0};
  std::atomic<std::uint64_t> stale{0};         // not newer than the tag's stored newest
  std::atomic<std::uint64_t> bad_values{0};    // no tag id, or a non-finite coordinate
  std::atomic<std::uint64_t> bad_accuracy{0};  // a p90 that is not a finite number >= 0
  std::atomic<std::uint64_t> stored{0};
  std::atomic<std::uint64_t> batches{0};
  std::atomic<std::uint64_t> store_failures{0};
  std::atomic<std::uint64_t> dropped{0};  // pending beyond --max-pending while the store failed
  std::atomic<std::uint64_t> fence_events{0};
  std::atomic<std::uint64_t> accuracy_in{0};
};

class HubService {
 public:
  HubService(const dds::CommonOptions& common, const HubOptions& options, Site site);
  ~HubService();
  int run(dds::StopSource& stop);

 private:
  void on_location(const LocationEstimate& e);
  void drain_locations();
  void flush();
  void publish_events(const std::vector<FenceEventRecord>& events);
  void tick();
  obs::Health health() const;
  ApiResponse service_route(const ApiRequest& request);

  dds::CommonOptions common_;
  HubOptions options_;
  Site site_;
  LocationContext context_;
  AccessPolicy access_;
  HubCounters counters_;
  std::unique_ptr<HubState> state_;
  std::unique_ptr<HubApi> api_;
  std::unique_ptr<HubServer> server_;
  std::unique_ptr<MqttOut> mqtt_;

  std::vector<LocationRecord> pending_;
  std::chrono::steady_clock::time_point oldest_pending_{};
  // The oldest event time in pending_: the fence engine has not seen it yet,
  // so the clock that decides exits without a new fix stops short of it.
  std::int64_t oldest_pending_event_ns_ = 0;
  std::map<std::string, std::int64_t> newest_;  // tag -> newest event_ns taken
  std::int64_t newest_event_ns_ = 0;
  std::chrono::steady_clock::time_point newest_event_at_{};
  std::chrono::steady_clock::time_point last_retention_{};
  std::atomic<bool> store_failing_{false};
  std::atomic<std::size_t> pending_depth_{0};
  std::atomic<std::uint64_t> last_tick_ns_{0};

  dds::Reader<LocationEstimate> locations_;
  dds::Reader<AccuracyReport> accuracy_;
  dds::Writer<FenceEvent> fence_writer_;
  // Last: destroyed first, so DDS and the observer stop before the rest.
  std::unique_ptr<dds::ServiceHost> host_;
};

int hub_main(int argc, char** argv);

}  // namespace landmarc::hub
