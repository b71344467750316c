#pragma once
// The omlox hub API v2 JSON forms of the hub's records (docs/hub.md): Location,
// Fence, FenceEvent, Trackable and LocationProvider objects, and the parsing
// of a Fence from a request body with a reason for every refusal.

#include <nlohmann/json.hpp>

#include <cstdint>
#include <optional>
#include <string>

#include "landmarc/hub/model.hpp"

namespace landmarc::hub {

// What a Location object says beyond the record itself.
struct LocationContext {
  std::string provider_type = "rfid";  // rfid, ibeacon, wifi, ...
  int floor = 0;
};

// RFC 3339 UTC with microseconds, e.g. "2026-12-15T04:26:18.123456Z".
std::string format_time(std::int64_t ns);
// RFC 3339 (Z or +hh:mm) or a plain number of Unix seconds; nullopt if
// neither.
std::optional<std::int64_t> parse_time(const std::string& text);

nlohmann::json location_json(const LocationRecord& r, const LocationContext& ctx,
                             std::int64_t sent_ns);
nlohmann::json fence_json(const Zone& z);
nlohmann::json fence_event_json(const FenceEventRecord& e);
std::string event_type_name(FenceEventRecord::Kind kind);  // region_entry | region_exit

// Reads a Fence object into `zone` (id from the body, or `id` when given by
// the path). Returns empty on success, else the reason naming the field.
// Shape errors only; validate_zone() judges the geometry.
std::string parse_fence(const nlohmann::json& body, Zone& zone);

}  // namespace landmarc::hub
