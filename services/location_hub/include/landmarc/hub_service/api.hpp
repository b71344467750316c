#pragma once
// The hub's REST API (omlox hub API v2 subset, docs/hub.md) as a function
// from a request to a response, with no sockets: the HTTP server (server.hpp)
// parses and writes, this decides. Access control is decided here too, so
// that every route is checked the same way.

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <string>

#include "landmarc/hub_service/access.hpp"
#include "landmarc/hub_service/hub_state.hpp"
#include "landmarc/hub_service/omlox.hpp"

namespace landmarc::hub {

struct ApiRequest {
  std::string method;  // GET, POST, PUT, DELETE, OPTIONS
  std::string target;  // path and query, as sent
  std::string body;
  std::string authorization;  // the Authorization header, if any
  std::string peer;           // for log lines
};

struct ApiResponse {
  int status = 200;
  std::string body;
  std::string content_type = "application/json";
};

struct ApiCounters {
  std::atomic<std::uint64_t> requests{0};
  std::atomic<std::uint64_t> unauthenticated{0};  // 401
  std::atomic<std::uint64_t> forbidden{0};        // 403
  std::atomic<std::uint64_t> bad_requests{0};     // 400
  std::atomic<std::uint64_t> store_errors{0};     // 503 from the store
};

struct AccessPolicy {
  BearerTokens tokens;
  bool reads_need_token = false;  // --auth-reads, or read-only tokens configured
};

class HubApi {
 public:
  HubApi(HubState& state, const AccessPolicy& access, LocationContext context,
         std::function<ApiResponse(const ApiRequest&)> service_routes);

  ApiResponse handle(const ApiRequest& request);
  // The grant of a request's Authorization header, or the refusal (401/403)
  // for a read (`write` false) or write; counted and logged.
  std::optional<ApiResponse> refuse(const ApiRequest& request, bool write);
  const ApiCounters& counters() const { return counters_; }
  // Called with a zone after it was created, changed or deleted.
  std::function<void(const std::string& what, const Zone&)> on_zone_change;

 private:
  ApiResponse route(const ApiRequest& request, const std::string& path,
                    const std::map<std::string, std::string>& query);
  ApiResponse zones_collection(const ApiRequest& request);
  ApiResponse zone_item(const ApiRequest& request, const std::string& id);
  ApiResponse history(const std::string& tag, const std::map<std::string, std::string>& query);
  ApiResponse fence_events(const std::string& id, const std::map<std::string, std::string>& query);

  HubState& state_;
  const AccessPolicy& access_;
  LocationContext context_;
  std::function<ApiResponse(const ApiRequest&)> service_routes_;
  ApiCounters counters_;
};

ApiResponse json_error(int status, const std::string& message);
// Splits "path?a=1&b=2" and percent-decodes; false when the encoding is bad.
bool split_target(const std::string& target, std::string& path,
                  std::map<std::string, std::string>& query);

}  // namespace landmarc::hub
