#pragma once
// Radio simulator of a site: turns the site's geometry and its `simulation`
// section into the detections readers would report, in event-time order.
// Deterministic for a given site and seed.

#include <cstdint>
#include <memory>
#include <vector>

#include "landmarc/csv.hpp"
#include "landmarc/site.hpp"

namespace landmarc {

class Simulator {
 public:
  // Tags are numbered as TagTable(site) numbers them: reference tags
  // 0..m-1 in site order, then the site's tracking tags. Throws SiteError
  // naming the field when a simulation parameter is invalid.
  Simulator(const Site& site, std::uint64_t seed);
  ~Simulator();
  Simulator(Simulator&&) noexcept;
  Simulator& operator=(Simulator&&) noexcept;

  // Site time reached so far (starts at 0).
  double now() const;

  // Simulates [now(), t_end) and appends the readings reported in it, sorted
  // by time_s (POWER_LEVEL: one reading per tag and reader per scan cycle,
  // stamped at the end of the cycle; RSSI_DBM: one per received beacon).
  void advance(double t_end, std::vector<Reading>& out);

  // Ground truth of tracking tag `tracking_index` (site order) at time t.
  Vec3 true_position(std::size_t tracking_index, double t) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace landmarc
