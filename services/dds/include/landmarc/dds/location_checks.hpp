#pragma once
// What a subscriber of landmarc/locations checks before it uses a sample:
// any DDS program may publish on the topic, not only our locators.

#include <cmath>

#include "landmarc.h"

namespace landmarc::dds {

// A tag id and three finite coordinates.
inline bool usable_location(const LocationEstimate& e) {
  return e.tag_id().size() > 0 && std::isfinite(e.position().x()) &&
         std::isfinite(e.position().y()) && std::isfinite(e.position().z());
}

}  // namespace landmarc::dds
