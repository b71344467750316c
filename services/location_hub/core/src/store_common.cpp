#include "store_common.hpp"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <regex>
#include <unordered_set>

namespace landmarc::hub {
namespace detail {

using nlohmann::json;

std::string zone_to_json(const Zone& zone) {
  json j;
  j["id"] = zone.id;
  j["name"] = zone.name;
  j["revision"] = zone.revision;
  if (zone.shape == Zone::Shape::Circle) {
    j["shape"] = "circle";
    j["center"] = {zone.center.x, zone.center.y};
    j["radius_m"] = zone.radius_m;
  } else {
    j["shape"] = "polygon";
    json poly = json::array();
    for (const Point2& p : zone.polygon) poly.push_back({p.x, p.y});
    j["polygon"] = std::move(poly);
  }
  if (zone.z_min) j["z_min"] = *zone.z_min;
  if (zone.z_max) j["z_max"] = *zone.z_max;
  if (zone.floor) j["floor"] = *zone.floor;
  j["tolerance_m"] = zone.tolerance_m;
  j["exit_delay_s"] = zone.exit_delay_s;
  j["min_dwell_s"] = zone.min_dwell_s;
  if (zone.timeout_s > 0) j["timeout_s"] = zone.timeout_s;
  return j.dump();
}

Zone zone_from_json(const std::string& text) {
  try {
    const json j = json::parse(text);
    Zone z;
    z.id = j.at("id").get<std::string>();
    z.name = j.at("name").get<std::string>();
    z.revision = j.at("revision").get<std::int64_t>();
    if (j.at("shape").get<std::string>() == "circle") {
      z.shape = Zone::Shape::Circle;
      z.center = {j.at("center").at(0).get<double>(), j.at("center").at(1).get<double>()};
      z.radius_m = j.at("radius_m").get<double>();
    } else {
      for (const auto& p : j.at("polygon"))
        z.polygon.push_back({p.at(0).get<double>(), p.at(1).get<double>()});
    }
    if (j.contains("z_min")) z.z_min = j["z_min"].get<double>();
    if (j.contains("z_max")) z.z_max = j["z_max"].get<double>();
    if (j.contains("floor")) z.floor = j["floor"].get<int>();
    z.tolerance_m = j.at("tolerance_m").get<double>();
    z.exit_delay_s = j.at("exit_delay_s").get<double>();
    z.min_dwell_s = j.at("min_dwell_s").get<double>();
    z.timeout_s = j.value("timeout_s", 0.0);  // absent in zones stored before it existed
    return z;
  } catch (const json::exception& e) {
    throw StoreError(std::string("zones table: damaged zone row: ") + e.what());
  }
}

std::vector<std::size_t> storable_locations(std::span<const LocationRecord> batch) {
  struct Key {
    const std::string* tag;
    std::int64_t ns;
    bool operator==(const Key& o) const { return ns == o.ns && *tag == *o.tag; }
  };
  struct Hash {
    std::size_t operator()(const Key& k) const {
      return std::hash<std::string>{}(*k.tag) ^
             (std::hash<std::int64_t>{}(k.ns) * 0x9e3779b97f4a7c15ull);
    }
  };
  std::unordered_set<Key, Hash> seen;
  seen.reserve(batch.size());
  std::vector<std::size_t> keep;
  keep.reserve(batch.size());
  for (std::size_t i = 0; i < batch.size(); ++i) {
    const LocationRecord& r = batch[i];
    if (r.tag_id.empty() || !std::isfinite(r.x) || !std::isfinite(r.y) || !std::isfinite(r.z)) {
      continue;
    }
    if (seen.insert({&batch[i].tag_id, batch[i].event_ns}).second) keep.push_back(i);
  }
  return keep;
}

std::int64_t retention_cutoff(const Retention& rule, std::int64_t now_ns) {
  if (!(rule.max_age_s > 0.0) || !std::isfinite(rule.max_age_s)) return INT64_MIN;
  const double age_ns = rule.max_age_s * 1e9;
  if (age_ns >= static_cast<double>(now_ns) - static_cast<double>(INT64_MIN)) return INT64_MIN;
  return now_ns - static_cast<std::int64_t>(std::llround(age_ns));
}

std::int64_t instant_from(std::int64_t at_ns, std::int64_t max_age_ns) {
  return max_age_ns < 0 || at_ns < INT64_MIN + max_age_ns ? INT64_MIN : at_ns - max_age_ns;
}

std::string redact_url(const std::string& url) {
  static const std::regex userinfo(R"(^([a-z]+://[^:/@]*):[^@]*@)");
  static const std::regex keyword(R"((password=)[^&\s]*)");
  return std::regex_replace(std::regex_replace(url, userinfo, "$1:***@"), keyword, "$1***");
}

}  // namespace detail

std::unique_ptr<HistoryStore> open_history_store(const std::string& url) {
  if (url.rfind("postgresql://", 0) == 0 || url.rfind("postgres://", 0) == 0) {
    return detail::open_postgres_store(url);
  }
  std::string path = url.rfind("sqlite:", 0) == 0 ? url.substr(7) : url;
  if (path.empty()) throw StoreError("history store: empty SQLite path in '" + url + "'");
  return detail::open_sqlite_store(path);
}

}  // namespace landmarc::hub
