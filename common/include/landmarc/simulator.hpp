#pragma once
// Radio simulator of a site: turns the site's geometry and its `simulation`
// section into the detections readers would report, in event-time order.
// Deterministic for a given site and seed.

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "landmarc/csv.hpp"
#include "landmarc/site.hpp"

namespace landmarc {

// The `simulation` section with every default filled in and validated.
struct SimulationParameters {
  struct Wall {
    std::string id;
    Eigen::Vector2d from, to;
    double attenuation_db = 0;
  };
  struct Activity {
    double fading_sigma_db = 0;
    double blockage_rate_per_hour = 0;
  };
  double reference_power_dbm = -40;
  double reference_distance_m = 1;
  double path_loss_exponent = 2.5;
  double shadowing_sigma_db = 4;
  double shadowing_correlation_m = 2;
  std::uint32_t shadowing_components = 64;
  double tag_power_sigma_db = 2;
  std::vector<Wall> walls;
  config::ActivityProfile profile = config::DAILY;
  double day_start_h = 8, day_end_h = 18;
  Activity day{3.0, 0.5}, night{1.0, 0.02};
  double blockage_duration_s = 60;
  double blockage_attenuation_db = 8;
  double beacon_interval_s = 7.5;
  double beacon_jitter = 0.5;
  double beacon_loss_probability = 0.05;
  std::uint32_t reader_capacity = 500;
  double capacity_window_s = 7.5;
  std::vector<double> range_thresholds_dbm;  // range 1 first
  double range_dwell_s = 30;
  double sensitivity_dbm = -95;
  double rssi_step_db = 1;
  double truth_interval_s = 1;
  double carrier_frequency_hz = 308e6;
  double multipath_k_factor_db = 0;
  std::uint32_t multipath_components = 32;

  // Weakest power any reader of this site can decode.
  double weakest_decodable_dbm(SignalKind signal) const;
  // The activity in force at site time t (seconds since midnight of day 0).
  const Activity& activity_at(double t) const;
};

// Defaults merged with the site's section. Throws SiteError naming the field
// ("simulation.path_loss_exponent: ...") when a value is out of range, or
// naming the reader/tag when the simulator lacks a position.
SimulationParameters resolve_simulation(const Site& site);

// Site time is counted in whole milliseconds in an int64; a million years
// stays far inside it, and no time beyond is ever converted.
inline constexpr double kMaxSimulatedSeconds = 3.15e13;
// The same checks of the section alone (the site loader applies them, so a
// bad section is refused when the site is loaded, not when it is simulated).
SimulationParameters simulation_parameters(const config::Simulation& simulation);

// How the simulator finds the links of static tags and their mean powers.
// Both give the same links and the same readings, bit for bit: Screened
// bounds the static fields with a vectorised cosine and evaluates them
// exactly only where the bound leaves the answer open; Exact evaluates every
// pair with std::cos (the reference the tests and benchmarks compare with).
enum class LinkSetup { Screened, Exact };

class Simulator {
 public:
  // Tags are numbered as TagTable(site) numbers them: reference tags
  // 0..m-1 in site order, then the site's tracking tags. Throws SiteError
  // naming the field when a simulation parameter is invalid.
  Simulator(const Site& site, std::uint64_t seed, LinkSetup setup = LinkSetup::Screened);
  ~Simulator();
  Simulator(Simulator&&) noexcept;
  Simulator& operator=(Simulator&&) noexcept;

  // Site time reached so far (starts at 0).
  double now() const;

  // Simulates [now(), t_end) and appends the readings reported in it, sorted
  // by time_s (POWER_LEVEL: one reading per tag and reader per scan cycle,
  // stamped at the end of the cycle; RSSI_DBM: one per received beacon).
  // Times are whole milliseconds; the result does not depend on how the
  // interval is split into calls.
  // t_end beyond kMaxSimulatedSeconds throws std::out_of_range.
  void advance(double t_end, std::vector<Reading>& out);

  // Ground truth of tracking tag `tracking_index` (site order) at time t.
  Vec3 true_position(std::size_t tracking_index, double t) const;

  const SimulationParameters& parameters() const;
  // Whether tracking tag `tracking_index` moves along a path.
  bool is_moving(std::size_t tracking_index) const;
  // Reader-tag pairs the simulator considers at all (those that can ever be
  // heard); the rest are too far for any beacon to be decoded.
  std::size_t link_count() const;
  // Reader-tag pairs whose link the screened setup left to the exact
  // evaluation (0 with LinkSetup::Exact).
  std::size_t exact_link_evaluations() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Ground truth of a simulated run of `duration_s`: one row at time 0 for a
// static tracking tag, one row every truth_interval_s for a moving one.
TruthFile simulated_truth(const Simulator& sim, const Site& site, double duration_s);

// Writes truth as the CSV of CONTRACT section 3, tags in site order.
void write_truth_csv(const std::filesystem::path& path, const Site& site, const TruthFile& truth);

}  // namespace landmarc
