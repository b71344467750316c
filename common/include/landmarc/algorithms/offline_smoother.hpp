#pragma once
// Offline post-processing of a whole run: per tag, a constant-velocity
// Kalman filter forward over its fixes and a Rauch-Tung-Striebel pass
// backward, so each position uses the fixes before and after it. The white
// acceleration is a walking person's (0.5 m/s², the tracking filter's
// walking model), the fix noise each fix's own error estimate; a fix beyond
// the 99.9 % gate is not used. (Choosing the acceleration per tag by
// innovation likelihood picked a near-constant velocity for walkers, whose
// fingerprint errors are correlated from window to window, and smoothed them
// worse than the fixes.) Not causal, so not for the live locator service.

#include <span>
#include <vector>

#include "landmarc/algorithms/locator_algorithm.hpp"

namespace landmarc::algorithms {

// One tag's fixes in time order (times ascending), smoothed in place.
void smooth_track(std::span<const double> times_s, std::span<Fix> fixes);

AlgorithmInfo offline_smoother_algorithm();

}  // namespace landmarc::algorithms
