#include "landmarc/hub_service/api.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <charconv>
#include <chrono>
#include <cmath>
#include <mutex>
#include <random>

#include "landmarc/input_limits.hpp"

namespace landmarc::hub {

using nlohmann::json;

namespace {

constexpr std::size_t kDefaultLimit = 1000;
constexpr std::size_t kMaxLimit = 100'000;

std::int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

ApiResponse ok(const json& j, int status = 200) { return {status, j.dump(), "application/json"}; }

std::vector<std::string> split_path(const std::string& path) {
  std::vector<std::string> parts;
  std::size_t i = 0;
  while (i < path.size()) {
    while (i < path.size() && path[i] == '/') ++i;
    const auto j = path.find('/', i);
    if (i < path.size()) parts.push_back(path.substr(i, j == std::string::npos ? j : j - i));
    i = j == std::string::npos ? path.size() : j;
  }
  return parts;
}

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

bool decode(std::string_view in, std::string& out, bool plus_is_space) {
  out.clear();
  for (std::size_t i = 0; i < in.size(); ++i) {
    if (in[i] == '%') {
      if (i + 2 >= in.size()) return false;
      const int hi = hex_value(in[i + 1]), lo = hex_value(in[i + 2]);
      if (hi < 0 || lo < 0) return false;
      out += static_cast<char>(hi * 16 + lo);
      i += 2;
    } else if (in[i] == '+' && plus_is_space) {
      out += ' ';
    } else {
      out += in[i];
    }
  }
  return true;
}

// from/to/limit of a history query, or the reason they are bad.
struct Range {
  std::int64_t from_ns = 0;
  std::int64_t to_ns = 0;
  std::size_t limit = kDefaultLimit;
};
std::string parse_range(const std::map<std::string, std::string>& q, Range& r) {
  r.from_ns = 0;
  r.to_ns = now_ns() + 86'400'000'000'000;  // a simulated clock may run ahead
  if (auto it = q.find("from"); it != q.end()) {
    auto t = parse_time(it->second);
    if (!t) return "from: not an RFC 3339 time or Unix seconds";
    r.from_ns = *t;
  }
  if (auto it = q.find("to"); it != q.end()) {
    auto t = parse_time(it->second);
    if (!t) return "to: not an RFC 3339 time or Unix seconds";
    r.to_ns = *t;
  }
  if (r.to_ns < r.from_ns) return "to: before from";
  if (auto it = q.find("limit"); it != q.end()) {
    std::size_t n = 0;
    const auto& s = it->second;
    auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), n);
    if (ec != std::errc() || p != s.data() + s.size() || n == 0 || n > kMaxLimit)
      return fmt::format("limit: must be 1..{}", kMaxLimit);
    r.limit = n;
  }
  return {};
}

std::string new_zone_id() {
  static std::mt19937_64 random{std::random_device{}()};
  static std::mutex mutex;
  std::lock_guard lock(mutex);
  return fmt::format("{:016x}", random());
}

}  // namespace

ApiResponse json_error(int status, const std::string& message) {
  return {status, json{{"code", status}, {"message", message}}.dump(), "application/json"};
}

bool split_target(const std::string& target, std::string& path,
                  std::map<std::string, std::string>& query) {
  const auto q = target.find('?');
  if (!decode(std::string_view(target).substr(0, q), path, false)) return false;
  if (q == std::string::npos) return true;
  std::string_view rest = std::string_view(target).substr(q + 1);
  while (!rest.empty()) {
    const auto amp = rest.find('&');
    const auto pair = rest.substr(0, amp);
    rest = amp == std::string_view::npos ? std::string_view{} : rest.substr(amp + 1);
    if (pair.empty()) continue;
    const auto eq = pair.find('=');
    std::string key, value;
    if (!decode(pair.substr(0, eq), key, true)) return false;
    if (eq != std::string_view::npos && !decode(pair.substr(eq + 1), value, true)) return false;
    query[key] = value;
  }
  return true;
}

HubApi::HubApi(HubState& state, const AccessPolicy& access, LocationContext context,
               std::function<ApiResponse(const ApiRequest&)> service_routes)
    : state_(state),
      access_(access),
      context_(std::move(context)),
      service_routes_(std::move(service_routes)) {}

std::optional<ApiResponse> HubApi::refuse(const ApiRequest& r, bool write) {
  if (!write && !access_.reads_need_token) return std::nullopt;
  const Grant grant = access_.tokens.check(r.authorization);
  if (grant == Grant::Write || (!write && grant == Grant::Read)) return std::nullopt;
  if (grant == Grant::Read) {
    counters_.forbidden.fetch_add(1);
    spdlog::warn("refused {} {} from {}: read-only token (403)", r.method,
                 escape_for_log(r.target, 128), r.peer);
    return json_error(403, "this token may only read");
  }
  counters_.unauthenticated.fetch_add(1);
  spdlog::warn("refused {} {} from {}: {} (401)", r.method, escape_for_log(r.target, 128), r.peer,
               r.authorization.empty() ? "no bearer token" : "unknown bearer token");
  if (access_.tokens.empty())
    return json_error(401, "writes need a bearer token and none is configured (--token-file)");
  return json_error(401, r.authorization.empty() ? "missing bearer token" : "bad bearer token");
}

ApiResponse HubApi::handle(const ApiRequest& request) {
  counters_.requests.fetch_add(1, std::memory_order_relaxed);
  std::string path;
  std::map<std::string, std::string> query;
  if (!split_target(request.target, path, query)) {
    counters_.bad_requests.fetch_add(1);
    return json_error(400, "bad percent-encoding in the request target");
  }
  if (service_routes_) {
    ApiRequest copy = request;
    copy.target = path;
    if (auto r = service_routes_(copy); r.status != 0) return r;
  }
  const bool write = request.method != "GET" && request.method != "HEAD";
  if (auto refusal = refuse(request, write)) return *refusal;
  try {
    auto response = route(request, path, query);
    if (response.status == 400) counters_.bad_requests.fetch_add(1);
    return response;
  } catch (const StoreError& e) {
    counters_.store_errors.fetch_add(1);
    spdlog::error("{} {}: {}", request.method, escape_for_log(path, 128), e.what());
    return json_error(503, fmt::format("history store: {}", e.what()));
  }
}

ApiResponse HubApi::route(const ApiRequest& r, const std::string& path,
                          const std::map<std::string, std::string>& query) {
  const auto parts = split_path(path);
  const auto n = parts.size();
  if (n == 0 || parts[0] != "v2") return json_error(404, "no such resource");
  const bool get = r.method == "GET" || r.method == "HEAD";
  const auto only_get = [&]() {
    return json_error(405, fmt::format("{} not allowed here", r.method));
  };
  const std::int64_t sent = now_ns();

  if (n >= 2 && (parts[1] == "trackables" || parts[1] == "providers")) {
    const bool trackables = parts[1] == "trackables";
    if (!get) return only_get();
    if (n == 2) {
      json list = json::array();
      for (const auto& tag : state_.tags()) {
        if (trackables)
          list.push_back(
              {{"id", tag}, {"type", "omlox"}, {"name", tag}, {"location_providers", {tag}}});
        else
          list.push_back({{"id", tag}, {"type", context_.provider_type}, {"name", tag}});
      }
      return ok(list);
    }
    const std::string& id = parts[2];
    if (!state_.known_tag(id))
      return json_error(404, fmt::format("no {} '{}'", trackables ? "trackable" : "provider",
                                         escape_for_log(id)));
    if (n == 3) {
      if (trackables)
        return ok({{"id", id}, {"type", "omlox"}, {"name", id}, {"location_providers", {id}}});
      return ok({{"id", id}, {"type", context_.provider_type}, {"name", id}});
    }
    if (n == 4 && parts[3] == "location") {
      auto latest = state_.latest(id);
      if (!latest)
        return json_error(404, fmt::format("no location of '{}' yet", escape_for_log(id)));
      return ok(location_json(*latest, context_, sent));
    }
    if (n == 4 && parts[3] == "locations" && trackables) return history(id, query);
    if (n == 4 && parts[3] == "fences" && trackables) {
      json list = json::array();
      for (const auto& zid : state_.inside(id))
        if (auto z = state_.zone(zid)) list.push_back(fence_json(*z));
      return ok(list);
    }
    return json_error(404, "no such resource");
  }
  if (n == 2 && parts[1] == "locations") {
    // All tags at an instant (playback): ?at=TIME&max_age=SECONDS.
    if (!get) return only_get();
    std::int64_t at = sent;
    if (auto it = query.find("at"); it != query.end()) {
      auto t = parse_time(it->second);
      if (!t) return json_error(400, "at: not an RFC 3339 time or Unix seconds");
      at = *t;
    }
    double max_age_s = 60;
    if (auto it = query.find("max_age"); it != query.end()) {
      char* end = nullptr;
      max_age_s = std::strtod(it->second.c_str(), &end);
      if (!end || *end || !std::isfinite(max_age_s) || max_age_s < 0 || max_age_s > 1e7)
        return json_error(400, "max_age: seconds, 0..1e7");
    }
    json list = json::array();
    for (auto& rec : state_.at_instant(at, static_cast<std::int64_t>(max_age_s * 1e9)))
      list.push_back(location_json(rec, context_, sent));
    return ok(list);
  }
  if (n >= 2 && (parts[1] == "zones" || parts[1] == "fences")) {
    if (n == 2) return zones_collection(r);
    if (n == 3) return zone_item(r, parts[2]);
    if (n == 4 && parts[3] == "events") {
      if (!get) return only_get();
      return fence_events(parts[2], query);
    }
  }
  return json_error(404, "no such resource");
}

ApiResponse HubApi::history(const std::string& tag,
                            const std::map<std::string, std::string>& query) {
  Range range;
  if (auto why = parse_range(query, range); !why.empty()) return json_error(400, why);
  json list = json::array();
  const std::int64_t sent = now_ns();
  for (auto& rec : state_.track(tag, range.from_ns, range.to_ns, range.limit))
    list.push_back(location_json(rec, context_, sent));
  return ok(list);
}

ApiResponse HubApi::fence_events(const std::string& id,
                                 const std::map<std::string, std::string>& query) {
  if (!state_.zone(id)) return json_error(404, fmt::format("no fence '{}'", escape_for_log(id)));
  Range range;
  if (auto why = parse_range(query, range); !why.empty()) return json_error(400, why);
  json list = json::array();
  for (auto& e : state_.events(id, range.from_ns, range.to_ns, range.limit))
    list.push_back(fence_event_json(e));
  return ok(list);
}

namespace {

// The request body as JSON, or why it is not, with where (a NaN or an
// Infinity, which JSON has no numbers for, ends up here).
std::string parse_body(const std::string& text, json& out) {
  try {
    out = json::parse(text);
    return {};
  } catch (const json::parse_error& e) {
    return fmt::format("body: not valid JSON at byte {}", e.byte);
  } catch (const json::exception&) {  // a number beyond a double's range
    return "body: not valid JSON (a number out of range)";
  }
}

}  // namespace

ApiResponse HubApi::zones_collection(const ApiRequest& r) {
  if (r.method == "GET" || r.method == "HEAD") {
    json list = json::array();
    for (const auto& z : state_.zones()) list.push_back(fence_json(z));
    return ok(list);
  }
  if (r.method != "POST") return json_error(405, fmt::format("{} not allowed here", r.method));
  json body;
  if (auto why = parse_body(r.body, body); !why.empty()) return json_error(400, why);
  Zone zone;
  if (auto why = parse_fence(body, zone); !why.empty()) return json_error(400, why);
  if (zone.id.empty()) zone.id = new_zone_id();
  if (state_.zone(zone.id))
    return json_error(409,
                      fmt::format("fence '{}' exists; PUT changes it", escape_for_log(zone.id)));
  bool created = false;
  if (auto why = state_.put_zone(zone, created); !why.empty()) return json_error(400, why);
  auto stored = state_.zone(zone.id);
  if (on_zone_change && stored) on_zone_change("created", *stored);
  spdlog::info("fence '{}' created by {}", escape_for_log(zone.id), r.peer);
  return ok(fence_json(*stored), 201);
}

ApiResponse HubApi::zone_item(const ApiRequest& r, const std::string& id) {
  if (r.method == "GET" || r.method == "HEAD") {
    auto z = state_.zone(id);
    if (!z) return json_error(404, fmt::format("no fence '{}'", escape_for_log(id)));
    return ok(fence_json(*z));
  }
  if (r.method == "DELETE") {
    auto z = state_.zone(id);
    if (!z || !state_.delete_zone(id))
      return json_error(404, fmt::format("no fence '{}'", escape_for_log(id)));
    if (on_zone_change) on_zone_change("deleted", *z);
    spdlog::info("fence '{}' deleted by {}", escape_for_log(id), r.peer);
    return {204, "", "application/json"};
  }
  if (r.method != "PUT") return json_error(405, fmt::format("{} not allowed here", r.method));
  json body;
  if (auto why = parse_body(r.body, body); !why.empty()) return json_error(400, why);
  Zone zone;
  zone.id = id;
  if (auto why = parse_fence(body, zone); !why.empty()) return json_error(400, why);
  if (zone.id != id) return json_error(400, "id: differs from the id in the path");
  bool created = false;
  if (auto why = state_.put_zone(zone, created); !why.empty()) return json_error(400, why);
  auto stored = state_.zone(id);
  if (on_zone_change && stored) on_zone_change(created ? "created" : "changed", *stored);
  spdlog::info("fence '{}' {} by {}", escape_for_log(id), created ? "created" : "changed", r.peer);
  return ok(fence_json(*stored), created ? 201 : 200);
}

}  // namespace landmarc::hub
