#pragma once
// Fence evaluation: for each location update, which zones a tag enters or
// leaves, with the hysteresis of model.hpp's Zone. Pure and clock-free:
// time is the updates' event time, so replays give the same events.

#include <memory>
#include <string>
#include <vector>

#include "landmarc/hub/model.hpp"

namespace landmarc::hub {

class FenceEngine {
 public:
  FenceEngine();
  ~FenceEngine();
  FenceEngine(FenceEngine&&) noexcept;
  FenceEngine& operator=(FenceEngine&&) noexcept;

  // Replaces the zone set (zones must be valid). A tag's membership of a
  // zone whose id and revision are unchanged is kept.
  void set_zones(std::vector<Zone> zones);
  const std::vector<Zone>& zones() const;

  // Events decided by this update (entries and exits), in zone id order.
  std::vector<FenceEventRecord> update(const LocationRecord& fix);
  // Exits that fall due without a new fix (exit delay passed at now_ns).
  std::vector<FenceEventRecord> expire(std::int64_t now_ns);
  // Zone ids the tag is inside of now.
  std::vector<std::string> inside(const std::string& tag_id) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace landmarc::hub
