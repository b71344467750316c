// Zone checks: every reason names the field it is about.

#include <cmath>
#include <string>

#include "geometry.hpp"
#include "landmarc/hub/limits.hpp"
#include "landmarc/hub/model.hpp"

namespace landmarc::hub {
namespace {

std::string vertex_field(std::size_t i, const char* axis) {
  return "polygon[" + std::to_string(i) + "]." + axis;
}

// Empty when v is finite and |v| <= bound, else the reason for `field`.
std::string check_coordinate(const std::string& field, double v) {
  if (!std::isfinite(v)) return field + ": not a finite number";
  if (std::fabs(v) > kMaxCoordinateM) return field + ": beyond +-1e7 m";
  return {};
}

std::string check_non_negative(const char* field, double v, double bound, const char* bound_text) {
  if (!std::isfinite(v)) return std::string(field) + ": not a finite number";
  if (v < 0.0) return std::string(field) + ": negative";
  if (v > bound) return std::string(field) + ": larger than " + bound_text;
  return {};
}

std::string check_polygon(const std::vector<Point2>& poly) {
  const std::size_t n = poly.size();
  if (n < 3) return "polygon: " + std::to_string(n) + " vertices, at least 3 are needed";
  if (n > kMaxPolygonVertices) {
    return "polygon: " + std::to_string(n) + " vertices, at most " +
           std::to_string(kMaxPolygonVertices) + " are allowed";
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (auto r = check_coordinate(vertex_field(i, "x"), poly[i].x); !r.empty()) return r;
    if (auto r = check_coordinate(vertex_field(i, "y"), poly[i].y); !r.empty()) return r;
  }
  for (std::size_t i = 0; i < n; ++i) {
    const Point2& a = poly[i];
    const Point2& b = poly[(i + 1) % n];
    if (a.x == b.x && a.y == b.y) {
      return "polygon: vertices " + std::to_string(i) + " and " + std::to_string((i + 1) % n) +
             " are the same point" + (i + 1 == n ? " (do not repeat the first vertex)" : "");
    }
  }
  // Adjacent edges meet only at their shared vertex; others never meet.
  for (std::size_t i = 0; i < n; ++i) {
    const Point2& a = poly[i];
    const Point2& b = poly[(i + 1) % n];
    const Point2& c = poly[(i + 2) % n];
    if (geometry::orientation(a, b, c) == 0.0 &&
        ((c.x - b.x) * (a.x - b.x) + (c.y - b.y) * (a.y - b.y)) > 0.0) {
      return "polygon: edges " + std::to_string(i) + " and " + std::to_string((i + 1) % n) +
             " overlap (the border folds back at vertex " + std::to_string((i + 1) % n) + ")";
    }
    for (std::size_t j = i + 2; j < n; ++j) {
      if (i == 0 && j == n - 1) continue;  // adjacent through vertex 0
      if (geometry::segments_intersect(a, b, poly[j], poly[(j + 1) % n])) {
        return "polygon: self-intersecting at edges " + std::to_string(i) + " and " +
               std::to_string(j);
      }
    }
  }
  const double area = std::fabs(geometry::twice_area(poly)) / 2.0;
  if (!(area > 0.0)) return "polygon: zero area";
  return {};
}

}  // namespace

std::string validate_zone(const Zone& zone) {
  if (zone.id.empty()) return "id: empty";
  if (zone.id.size() > kMaxIdBytes) return "id: longer than 256 bytes";
  if (zone.name.size() > kMaxNameBytes) return "name: longer than 1024 bytes";
  if (zone.shape == Zone::Shape::Polygon) {
    if (auto r = check_polygon(zone.polygon); !r.empty()) return r;
  } else if (zone.shape == Zone::Shape::Circle) {
    if (auto r = check_coordinate("center.x", zone.center.x); !r.empty()) return r;
    if (auto r = check_coordinate("center.y", zone.center.y); !r.empty()) return r;
    if (!std::isfinite(zone.radius_m)) return "radius_m: not a finite number";
    if (!(zone.radius_m > 0.0)) return "radius_m: must be greater than 0";
    if (zone.radius_m > kMaxCoordinateM) return "radius_m: beyond 1e7 m";
  } else {
    return "shape: neither polygon nor circle";
  }
  if (zone.z_min && !std::isfinite(*zone.z_min)) return "z_min: not a finite number";
  if (zone.z_max && !std::isfinite(*zone.z_max)) return "z_max: not a finite number";
  if (zone.z_min && zone.z_max && *zone.z_min > *zone.z_max) {
    return "z_min: greater than z_max";
  }
  if (auto r = check_non_negative("tolerance_m", zone.tolerance_m, kMaxToleranceM, "1e4 m");
      !r.empty()) {
    return r;
  }
  if (auto r = check_non_negative("exit_delay_s", zone.exit_delay_s, kMaxDelayS, "1e8 s");
      !r.empty()) {
    return r;
  }
  if (auto r = check_non_negative("min_dwell_s", zone.min_dwell_s, kMaxDelayS, "1e8 s");
      !r.empty()) {
    return r;
  }
  if (auto r = check_non_negative("timeout_s", zone.timeout_s, kMaxDelayS, "1e8 s"); !r.empty()) {
    return r;
  }
  return {};
}

}  // namespace landmarc::hub
