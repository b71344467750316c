#pragma once
// Plane geometry shared by zone validation and the fence engine.

#include <algorithm>
#include <cmath>
#include <vector>

#include "landmarc/hub/model.hpp"

namespace landmarc::hub::geometry {

// > 0 when a, b, c turn counter-clockwise, < 0 clockwise, 0 collinear.
inline double orientation(const Point2& a, const Point2& b, const Point2& c) {
  return (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
}

inline int sign(double v) { return (v > 0.0) - (v < 0.0); }

// q lies on segment pr, given that p, q, r are collinear.
inline bool on_segment(const Point2& p, const Point2& q, const Point2& r) {
  return std::min(p.x, r.x) <= q.x && q.x <= std::max(p.x, r.x) && std::min(p.y, r.y) <= q.y &&
         q.y <= std::max(p.y, r.y);
}

// Closed segments ab and cd share at least one point.
inline bool segments_intersect(const Point2& a, const Point2& b, const Point2& c, const Point2& d) {
  const int o1 = sign(orientation(a, b, c));
  const int o2 = sign(orientation(a, b, d));
  const int o3 = sign(orientation(c, d, a));
  const int o4 = sign(orientation(c, d, b));
  if (o1 != o2 && o3 != o4) return true;
  if (o1 == 0 && on_segment(a, c, b)) return true;
  if (o2 == 0 && on_segment(a, d, b)) return true;
  if (o3 == 0 && on_segment(c, a, d)) return true;
  if (o4 == 0 && on_segment(c, b, d)) return true;
  return false;
}

// Twice the signed area (counter-clockwise positive).
inline double twice_area(const std::vector<Point2>& poly) {
  double sum = 0.0;
  for (std::size_t i = 0, n = poly.size(); i < n; ++i) {
    const Point2& a = poly[i];
    const Point2& b = poly[(i + 1) % n];
    sum += a.x * b.y - b.x * a.y;
  }
  return sum;
}

inline double squared_distance_to_segment(const Point2& p, const Point2& a, const Point2& b) {
  const double dx = b.x - a.x, dy = b.y - a.y;
  const double len2 = dx * dx + dy * dy;
  double t = len2 > 0.0 ? ((p.x - a.x) * dx + (p.y - a.y) * dy) / len2 : 0.0;
  t = std::clamp(t, 0.0, 1.0);
  const double ex = a.x + t * dx - p.x, ey = a.y + t * dy - p.y;
  return ex * ex + ey * ey;
}

// Signed distance from p to the polygon's border: positive inside, negative
// outside (even-odd rule; the polygon is simple, so it is also nonzero).
inline double polygon_depth(const std::vector<Point2>& poly, const Point2& p) {
  bool inside = false;
  double best = INFINITY;
  for (std::size_t i = 0, n = poly.size(), j = n - 1; i < n; j = i++) {
    const Point2& a = poly[i];
    const Point2& b = poly[j];
    if ((a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x) {
      inside = !inside;
    }
    best = std::min(best, squared_distance_to_segment(p, a, b));
  }
  const double d = std::sqrt(best);
  return inside ? d : -d;
}

inline double circle_depth(const Point2& center, double radius, const Point2& p) {
  return radius - std::hypot(p.x - center.x, p.y - center.y);
}

}  // namespace landmarc::hub::geometry
