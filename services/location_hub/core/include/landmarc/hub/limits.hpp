#pragma once
// Bounds validate_zone() enforces, so geometry and time arithmetic stay
// exact and cheap (no overflow in nanoseconds, bounded validation cost).

#include <cstddef>

namespace landmarc::hub {

inline constexpr double kMaxCoordinateM = 1e7;  // |x|, |y|, radius
inline constexpr double kMaxToleranceM = 1e4;   // tolerance_m
inline constexpr double kMaxDelayS = 1e8;       // exit_delay_s, min_dwell_s (~3 years)
inline constexpr std::size_t kMaxPolygonVertices = 4096;
inline constexpr std::size_t kMaxIdBytes = 256;
inline constexpr std::size_t kMaxNameBytes = 1024;

}  // namespace landmarc::hub
