#pragma once
// Fence evaluation: for each location update, which zones a tag enters or
// leaves, with the hysteresis of model.hpp's Zone. Pure and clock-free:
// time is the updates' event time, so replays give the same events.

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "landmarc/hub/model.hpp"

namespace landmarc::hub {

class FenceEngine {
 public:
  FenceEngine();
  // The floor every fix is on (a hub's --floor): a zone on another floor
  // contains none of them. Without one, a zone's floor is not checked.
  explicit FenceEngine(std::optional<int> floor);
  ~FenceEngine();
  FenceEngine(FenceEngine&&) noexcept;
  FenceEngine& operator=(FenceEngine&&) noexcept;

  // Replaces the zone set. A tag's membership of a zone whose id and
  // revision are unchanged is kept; a changed or removed zone's is dropped
  // without an event. Throws std::invalid_argument (naming the zone and the
  // reason from validate_zone) for an invalid zone or an id given twice,
  // leaving the engine as it was.
  void set_zones(std::vector<Zone> zones);
  const std::vector<Zone>& zones() const;

  // Events decided by this update (entries and exits), in zone id order.
  // An exit carries the time it fell due (first fix outside + exit delay)
  // and that first fix's position, so it is the same whether a later fix
  // or expire() decides it. Fixes older than the tag's last one, or with a
  // non-finite coordinate, are ignored.
  std::vector<FenceEventRecord> update(const LocationRecord& fix);
  // Exits that fall due without a new fix (exit delay passed at now_ns),
  // ordered by time, then tag, then zone.
  std::vector<FenceEventRecord> expire(std::int64_t now_ns);
  // Zone ids the tag is inside of now.
  std::vector<std::string> inside(const std::string& tag_id) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace landmarc::hub
