#pragma once
// Records of the location hub: what it stores and what it serves. Pure data,
// no DDS, no database: the service converts DDS samples into these, the
// history stores persist them, the fence engine reads and emits them.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace landmarc::hub {

struct Point2 {
  double x = 0.0;
  double y = 0.0;
};

// One location update of one tag, as received from landmarc/locations.
struct LocationRecord {
  std::string tag_id;
  double x = 0.0, y = 0.0, z = 0.0;  // metres, site frame
  std::int64_t event_ns = 0;         // LocationEstimate.stamp_ns
  std::int64_t received_ns = 0;      // hub's wall clock when it arrived
  double accuracy_m = -1.0;          // < 0: unknown
  std::string provider_id;           // locator instance that wrote it
  std::string algorithm;
};

// A zone (omlox: zone or fence): polygon or circle in site coordinates,
// optionally bounded in z / floor.
struct Zone {
  enum class Shape { Polygon, Circle };
  std::string id;
  std::string name;
  Shape shape = Shape::Polygon;
  std::vector<Point2> polygon;  // Polygon: >= 3 vertices, simple, not closed
  Point2 center;                // Circle
  double radius_m = 0.0;        // Circle: > 0
  std::optional<double> z_min, z_max;
  std::optional<int> floor;
  // Hysteresis (omlox fence semantics): a tag enters when it is inside by
  // more than tolerance_m, exits when outside by more than tolerance_m for
  // exit_delay_s; min_dwell_s delays the entry event until it has stayed.
  // timeout_s (omlox `timeout`): a tag inside that sends no fix for this
  // long has left, at its last fix plus the timeout (0: never).
  double tolerance_m = 0.0;
  double exit_delay_s = 0.0;
  double min_dwell_s = 0.0;
  double timeout_s = 0.0;
  std::int64_t revision = 0;  // bumped on every change
};

struct FenceEventRecord {
  enum class Kind { Entry, Exit };
  std::string zone_id;
  std::string tag_id;
  Kind kind = Kind::Entry;
  std::int64_t event_ns = 0;  // time of the fix that decided it
  double x = 0.0, y = 0.0, z = 0.0;
};

// Checks a zone; an empty string means valid, otherwise the reason, naming
// the field (e.g. "polygon: self-intersecting at edges 1 and 3").
std::string validate_zone(const Zone& zone);

}  // namespace landmarc::hub
