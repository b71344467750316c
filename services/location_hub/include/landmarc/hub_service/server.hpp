#pragma once
// The hub's HTTP and WebSocket server (Boost.Beast on one Asio thread): the
// REST routes of api.hpp, the omlox WebSocket at /v2/ws/socket with the
// location_updates and fence_events topics, optional TLS, CORS, and limits
// on request bodies, connections and idle time.

#include <nlohmann/json.hpp>

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "landmarc/hub_service/api.hpp"

namespace landmarc::hub {

struct ServerOptions {
  std::string host = "127.0.0.1";
  int port = 8081;                // 0: any free port
  bool port_given = false;        // a taken default port falls back to a free one, with a warning
  std::string tls_cert, tls_key;  // PEM files; both or neither
  std::vector<std::string> cors_origins;  // allowed Origin values; "*" for any
  std::size_t max_body_bytes = 1 << 20;
  std::size_t max_connections = 256;
  double idle_timeout_s = 30;
  std::size_t ws_queue_messages = 1024;  // per client; the oldest are dropped beyond
};

struct ServerCounters {
  std::atomic<std::uint64_t> connections{0};          // accepted
  std::atomic<std::uint64_t> connections_refused{0};  // over --max-connections
  std::atomic<std::uint64_t> bodies_too_large{0};     // 413
  std::atomic<std::uint64_t> tls_failed{0};
  std::atomic<std::uint64_t> ws_clients{0};  // open now
  std::atomic<std::uint64_t> ws_messages_out{0};
  std::atomic<std::uint64_t> ws_messages_dropped{0};  // a slow client's queue was full
  std::atomic<std::uint64_t> ws_refused{0};           // unauthorised subscriptions
  std::atomic<std::uint64_t> ws_origin_refused{0};    // upgrades from a foreign page
};

inline constexpr const char* kTopicLocations = "location_updates";
inline constexpr const char* kTopicFenceEvents = "fence_events";

class HubServer {
 public:
  // Throws std::invalid_argument for unusable TLS files.
  HubServer(ServerOptions options, HubApi& api, const AccessPolicy& access);
  ~HubServer();
  HubServer(const HubServer&) = delete;
  HubServer& operator=(const HubServer&) = delete;

  // Binds and serves on a background thread; returns the bound port. Throws
  // std::runtime_error naming host:port when it cannot listen.
  int start();
  // Closes every connection and joins the thread.
  void stop();

  // From any thread: sends `items` (omlox objects) to every subscription of
  // `topic` whose params match them.
  void publish(const std::string& topic, std::vector<nlohmann::json> items);
  const ServerCounters& counters() const { return counters_; }

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
  ServerCounters counters_;
};

// Whether a subscription's params select `item`: every param but "token"
// must equal the item's field of that name (trackable_id matches any of a
// Location's trackables).
bool params_match(const nlohmann::json& params, const nlohmann::json& item);

}  // namespace landmarc::hub
