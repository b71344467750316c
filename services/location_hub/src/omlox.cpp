#include "landmarc/hub_service/omlox.hpp"

#include <fmt/format.h>

#include <cmath>
#include <ctime>
#include <limits>

namespace landmarc::hub {

using nlohmann::json;

std::string format_time(std::int64_t ns) {
  std::int64_t s = ns / 1'000'000'000;
  std::int64_t frac = ns % 1'000'000'000;
  if (frac < 0) {
    frac += 1'000'000'000;
    --s;
  }
  const std::time_t t = static_cast<std::time_t>(s);
  std::tm tm{};
  gmtime_r(&t, &tm);
  return fmt::format("{:04}-{:02}-{:02}T{:02}:{:02}:{:02}.{:06}Z", tm.tm_year + 1900, tm.tm_mon + 1,
                     tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, frac / 1000);
}

std::optional<std::int64_t> parse_time(const std::string& text) {
  if (text.empty()) return std::nullopt;
  // A plain number: Unix seconds.
  char* end = nullptr;
  const double seconds = std::strtod(text.c_str(), &end);
  if (end && *end == '\0' && text.find_first_of("Tt:") == std::string::npos) {
    if (!std::isfinite(seconds) || std::fabs(seconds) > 9.2e9) return std::nullopt;
    return static_cast<std::int64_t>(std::llround(seconds * 1e9));
  }
  std::tm tm{};
  int year = 0, month = 0, day = 0, hour = 0, minute = 0, second = 0, used = 0;
  if (std::sscanf(text.c_str(), "%4d-%2d-%2d%*1[Tt ]%2d:%2d:%2d%n", &year, &month, &day, &hour,
                  &minute, &second, &used) != 6)
    return std::nullopt;
  if (month < 1 || month > 12 || day < 1 || day > 31 || hour > 23 || minute > 59 || second > 60)
    return std::nullopt;
  std::size_t i = static_cast<std::size_t>(used);
  std::int64_t frac_ns = 0;
  if (i < text.size() && text[i] == '.') {
    ++i;
    std::int64_t scale = 100'000'000;
    const std::size_t first = i;
    for (; i < text.size() && std::isdigit(static_cast<unsigned char>(text[i])); ++i) {
      frac_ns += (text[i] - '0') * scale;
      scale /= 10;
    }
    if (i == first) return std::nullopt;
  }
  std::int64_t offset_s = 0;
  if (i < text.size() && (text[i] == 'Z' || text[i] == 'z')) {
    ++i;
  } else if (i < text.size() && (text[i] == '+' || text[i] == '-')) {
    int oh = 0, om = 0;
    if (std::sscanf(text.c_str() + i + 1, "%2d:%2d", &oh, &om) != 2 || oh > 23 || om > 59)
      return std::nullopt;
    offset_s = (text[i] == '+' ? 1 : -1) * (oh * 3600 + om * 60);
    i += 6;
  } else {
    return std::nullopt;
  }
  if (i != text.size()) return std::nullopt;
  tm.tm_year = year - 1900;
  tm.tm_mon = month - 1;
  tm.tm_mday = day;
  tm.tm_hour = hour;
  tm.tm_min = minute;
  tm.tm_sec = second;
  const std::int64_t s = static_cast<std::int64_t>(timegm(&tm)) - offset_s;
  return s * 1'000'000'000 + frac_ns;
}

json location_json(const LocationRecord& r, const LocationContext& ctx, std::int64_t sent_ns) {
  json j = {
      {"position", {{"type", "Point"}, {"coordinates", {r.x, r.y, r.z}}}},
      {"crs", "local"},
      {"provider_type", ctx.provider_type},
      {"provider_id", r.tag_id},
      {"trackables", {r.tag_id}},
      {"source", r.provider_id},
      {"timestamp_generated", format_time(r.event_ns)},
      {"timestamp_sent", format_time(sent_ns)},
      {"floor", ctx.floor},
      {"properties", {{"algorithm", r.algorithm}}},
  };
  if (r.accuracy_m >= 0) j["accuracy"] = r.accuracy_m;
  return j;
}

json fence_json(const Zone& z) {
  json j = {{"id", z.id}, {"crs", "local"}};
  if (!z.name.empty()) j["name"] = z.name;
  if (z.shape == Zone::Shape::Circle) {
    j["region"] = {{"type", "Point"}, {"coordinates", {z.center.x, z.center.y}}};
    j["radius"] = z.radius_m;
  } else {
    json ring = json::array();
    for (const auto& p : z.polygon) ring.push_back({p.x, p.y});
    if (!z.polygon.empty()) ring.push_back({z.polygon.front().x, z.polygon.front().y});
    j["region"] = {{"type", "Polygon"}, {"coordinates", json::array({ring})}};
  }
  if (z.floor) j["floor"] = *z.floor;
  j["exit_tolerance"] = z.tolerance_m;
  j["exit_delay"] = std::llround(z.exit_delay_s * 1000.0);
  if (z.timeout_s > 0) j["timeout"] = std::llround(z.timeout_s * 1000.0);
  json props = {{"revision", z.revision}};
  if (z.min_dwell_s > 0) props["min_dwell"] = std::llround(z.min_dwell_s * 1000.0);
  if (z.z_min) props["z_min"] = *z.z_min;
  if (z.z_max) props["z_max"] = *z.z_max;
  j["properties"] = props;
  return j;
}

std::string event_type_name(FenceEventRecord::Kind kind) {
  return kind == FenceEventRecord::Kind::Entry ? "region_entry" : "region_exit";
}

json fence_event_json(const FenceEventRecord& e) {
  json j = {
      {"id", fmt::format("{}/{}/{}", e.zone_id, e.tag_id, e.event_ns)},
      {"fence_id", e.zone_id},
      {"provider_id", e.tag_id},
      {"trackable_id", e.tag_id},
      {"entity_type", "trackable"},
      {"event_type", event_type_name(e.kind)},
      {"properties", {{"position", {e.x, e.y, e.z}}}},
  };
  j[e.kind == FenceEventRecord::Kind::Entry ? "entry_time" : "exit_time"] = format_time(e.event_ns);
  return j;
}

namespace {

// A finite number, or the reason it is not.
std::string number_at(const json& v, const std::string& field, double& out) {
  if (!v.is_number()) return fmt::format("{}: must be a number", field);
  out = v.get<double>();
  if (!std::isfinite(out)) return fmt::format("{}: must be finite", field);
  return {};
}

std::string point_at(const json& v, const std::string& field, Point2& out) {
  if (!v.is_array() || v.size() < 2 || v.size() > 3)
    return fmt::format("{}: must be [x, y] or [x, y, z]", field);
  if (auto why = number_at(v[0], field + "[0]", out.x); !why.empty()) return why;
  return number_at(v[1], field + "[1]", out.y);
}

}  // namespace

std::string parse_fence(const json& body, Zone& zone) {
  if (!body.is_object()) return "body: must be a JSON object (an omlox Fence)";
  if (body.contains("id")) {
    if (!body["id"].is_string() || body["id"].get<std::string>().empty())
      return "id: must be a non-empty string";
    zone.id = body["id"].get<std::string>();
  }
  if (zone.id.size() > 64) return "id: longer than 64 characters";
  for (unsigned char c : zone.id)
    if (c < 0x20 || c == 0x7f || c == '/') return "id: contains a control character or '/'";
  if (body.contains("name")) {
    if (!body["name"].is_string()) return "name: must be a string";
    zone.name = body["name"].get<std::string>();
  }
  if (body.contains("crs") && body["crs"] != "local")
    return "crs: only \"local\" (site coordinates, metres) is supported";
  if (!body.contains("region")) return "region: missing (a GeoJSON Polygon or Point)";
  const auto& region = body["region"];
  if (!region.is_object() || !region.contains("type") || !region.contains("coordinates"))
    return "region: must be a GeoJSON geometry with type and coordinates";
  const auto& coords = region["coordinates"];
  if (region["type"] == "Polygon") {
    zone.shape = Zone::Shape::Polygon;
    if (!coords.is_array() || coords.empty() || !coords[0].is_array())
      return "region.coordinates: must be an array of linear rings";
    if (coords.size() > 1) return "region.coordinates: polygons with holes are not supported";
    const auto& ring = coords[0];
    if (ring.size() > 10'000) return "region.coordinates[0]: more than 10000 points";
    zone.polygon.clear();
    for (std::size_t i = 0; i < ring.size(); ++i) {
      Point2 p;
      if (auto why = point_at(ring[i], fmt::format("region.coordinates[0][{}]", i), p);
          !why.empty())
        return why;
      zone.polygon.push_back(p);
    }
    // GeoJSON rings repeat the first point at the end; the model does not.
    if (zone.polygon.size() >= 2 && zone.polygon.front().x == zone.polygon.back().x &&
        zone.polygon.front().y == zone.polygon.back().y)
      zone.polygon.pop_back();
  } else if (region["type"] == "Point") {
    zone.shape = Zone::Shape::Circle;
    if (auto why = point_at(coords, "region.coordinates", zone.center); !why.empty()) return why;
    if (!body.contains("radius")) return "radius: a Point region needs a radius in metres";
    if (auto why = number_at(body["radius"], "radius", zone.radius_m); !why.empty()) return why;
  } else {
    return "region.type: must be \"Polygon\" or \"Point\"";
  }
  if (body.contains("floor")) {
    const auto& floor = body["floor"];
    if (!floor.is_number_integer()) return "floor: must be an integer";
    // Not narrowed: a floor beyond int would silently become another floor.
    const bool fits = floor.is_number_unsigned()
                          ? floor.get<std::uint64_t>() <= std::numeric_limits<int>::max()
                          : floor.get<std::int64_t>() >= std::numeric_limits<int>::min() &&
                                floor.get<std::int64_t>() <= std::numeric_limits<int>::max();
    if (!fits) return "floor: out of range";
    zone.floor = floor.get<int>();
  }
  if (body.contains("exit_tolerance"))
    if (auto why = number_at(body["exit_tolerance"], "exit_tolerance", zone.tolerance_m);
        !why.empty())
      return why;
  double ms = 0;
  if (body.contains("exit_delay")) {
    if (auto why = number_at(body["exit_delay"], "exit_delay", ms); !why.empty()) return why;
    zone.exit_delay_s = ms / 1000.0;
  }
  if (body.contains("timeout")) {
    if (auto why = number_at(body["timeout"], "timeout", ms); !why.empty()) return why;
    zone.timeout_s = ms / 1000.0;
  }
  if (body.contains("properties")) {
    const auto& p = body["properties"];
    if (!p.is_object()) return "properties: must be an object";
    if (p.contains("min_dwell")) {
      if (auto why = number_at(p["min_dwell"], "properties.min_dwell", ms); !why.empty())
        return why;
      zone.min_dwell_s = ms / 1000.0;
    }
    double v = 0;
    if (p.contains("z_min")) {
      if (auto why = number_at(p["z_min"], "properties.z_min", v); !why.empty()) return why;
      zone.z_min = v;
    }
    if (p.contains("z_max")) {
      if (auto why = number_at(p["z_max"], "properties.z_max", v); !why.empty()) return why;
      zone.z_max = v;
    }
  }
  return {};
}

}  // namespace landmarc::hub
