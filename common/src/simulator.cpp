#include "landmarc/simulator.hpp"

#include "landmarc/output_file.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <queue>

namespace landmarc {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr std::int64_t kTicksPerSecond = 1000;  // readings carry whole milliseconds
constexpr double kSpeedOfLight = 299'792'458.0;

// --- random numbers -----------------------------------------------------------
// Own generators and samplers: std:: distributions differ between standard
// libraries, and a seed must give the same bytes everywhere.

std::uint64_t splitmix64(std::uint64_t& state) {
  state += 0x9E3779B97F4A7C15ull;
  std::uint64_t z = state;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

std::uint64_t fnv1a(std::string_view text) {
  std::uint64_t h = 0xcbf29ce484222325ull;
  for (unsigned char c : text) {
    h ^= c;
    h *= 0x100000001b3ull;
  }
  return h;
}

// Independent stream per (seed, purpose, object id): a tag keeps its power
// offset and a reader its shadowing field whatever else the site contains.
std::uint64_t stream_seed(std::uint64_t seed, std::string_view purpose, std::string_view id) {
  std::uint64_t s = seed ^ (fnv1a(purpose) * 0x9E3779B97F4A7C15ull);
  s ^= splitmix64(s) + fnv1a(id);
  return splitmix64(s);
}

// xoshiro256** (Blackman and Vigna), seeded through SplitMix64.
class Rng {
 public:
  explicit Rng(std::uint64_t seed = 0) {
    for (auto& w : s_) w = splitmix64(seed);
  }
  std::uint64_t next() {
    const std::uint64_t result = rotl(s_[1] * 5, 7) * 9;
    const std::uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = rotl(s_[3], 45);
    return result;
  }
  // Uniform in [0, 1).
  double uniform() { return double(next() >> 11) * 0x1.0p-53; }
  // Standard normal by Box-Muller; the second variate is kept for the next call.
  double normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    const double u1 = 1.0 - uniform();  // (0, 1]: log is finite
    const double u2 = uniform();
    const double r = std::sqrt(-2.0 * std::log(u1));
    spare_ = r * std::sin(2.0 * std::numbers::pi * u2);
    has_spare_ = true;
    return r * std::cos(2.0 * std::numbers::pi * u2);
  }
  double exponential(double mean) { return -mean * std::log(1.0 - uniform()); }

 private:
  static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  std::array<std::uint64_t, 4> s_{};
  double spare_ = 0;
  bool has_spare_ = false;
};

// --- parameter validation -----------------------------------------------------

class Checker {
 public:
  [[noreturn]] void fail(std::string_view field, std::string_view message) const {
    throw SiteError(fmt::format("simulation.{}: {}", field, message));
  }
  double finite(double v, std::string_view field) const {
    if (!std::isfinite(v)) fail(field, fmt::format("must be a finite number, got {}", v));
    return v;
  }
  // lo < v (or lo <= v) and v <= hi.
  double range(double v, std::string_view field, double lo, double hi, bool lo_inclusive) const {
    finite(v, field);
    if ((lo_inclusive ? v < lo : v <= lo) || v > hi)
      fail(field, fmt::format("must be in {}{}, {}], got {}", lo_inclusive ? "[" : "(", lo, hi, v));
    return v;
  }
};

std::int64_t to_ticks(double seconds) {
  return static_cast<std::int64_t>(std::llround(seconds * kTicksPerSecond));
}

// Ticks are exact; converting them by division gives the double nearest the
// decimal time, which prints back as the short decimal.
double to_seconds(std::int64_t ticks) { return double(ticks) / double(kTicksPerSecond); }

// First tick at or after t.
std::int64_t ticks_at_or_after(double t) {
  auto ticks = static_cast<std::int64_t>(std::ceil(t * kTicksPerSecond));
  while (to_seconds(ticks - 1) >= t) --ticks;
  while (to_seconds(ticks) < t) ++ticks;
  return ticks;
}

// Whether the floor-plan segments p1-p2 and q1-q2 cross (touching counts).
bool segments_cross(const Eigen::Vector2d& p1, const Eigen::Vector2d& p2, const Eigen::Vector2d& q1,
                    const Eigen::Vector2d& q2) {
  auto cross = [](const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
    return a.x() * b.y() - a.y() * b.x();
  };
  const Eigen::Vector2d r = p2 - p1, s = q2 - q1;
  const double denom = cross(r, s);
  if (denom == 0) return false;  // parallel: a path along a wall does not pass through it
  const double t = cross(q1 - p1, s) / denom;
  const double u = cross(q1 - p1, r) / denom;
  return t >= 0 && t <= 1 && u >= 0 && u <= 1;
}

}  // namespace

double SimulationParameters::weakest_decodable_dbm(SignalKind signal) const {
  return signal == SignalKind::PowerLevel ? range_thresholds_dbm.back() : sensitivity_dbm;
}

const SimulationParameters::Activity& SimulationParameters::activity_at(double t) const {
  if (profile == config::DAY) return day;
  if (profile == config::NIGHT) return night;
  const double hour = std::fmod(t / 3600.0, 24.0);
  return hour >= day_start_h && hour < day_end_h ? day : night;
}

SimulationParameters simulation_parameters(const config::Simulation& s) {
  SimulationParameters p;
  Checker c;
  if (s.has_reference_power_dbm())
    p.reference_power_dbm =
        c.range(s.reference_power_dbm(), "reference_power_dbm", -200, 100, true);
  if (s.has_reference_distance_m())
    p.reference_distance_m =
        c.range(s.reference_distance_m(), "reference_distance_m", 0, 1000, false);
  if (s.has_path_loss_exponent())
    p.path_loss_exponent = c.range(s.path_loss_exponent(), "path_loss_exponent", 0, 10, false);
  if (s.has_shadowing_sigma_db())
    p.shadowing_sigma_db = c.range(s.shadowing_sigma_db(), "shadowing_sigma_db", 0, 30, true);
  if (s.has_shadowing_correlation_m())
    p.shadowing_correlation_m =
        c.range(s.shadowing_correlation_m(), "shadowing_correlation_m", 0, 1e6, false);
  if (s.has_shadowing_components()) {
    if (s.shadowing_components() < 1 || s.shadowing_components() > 4096)
      c.fail("shadowing_components",
             fmt::format("must be in 1..4096, got {}", s.shadowing_components()));
    p.shadowing_components = s.shadowing_components();
  }
  if (s.has_tag_power_sigma_db())
    p.tag_power_sigma_db = c.range(s.tag_power_sigma_db(), "tag_power_sigma_db", 0, 20, true);
  for (int i = 0; i < s.walls_size(); ++i) {
    const auto& w = s.walls(i);
    const std::string f = fmt::format("walls[{}]", i);
    SimulationParameters::Wall wall;
    wall.id = w.id();
    wall.from = {c.finite(w.from().x(), f + ".from.x"), c.finite(w.from().y(), f + ".from.y")};
    wall.to = {c.finite(w.to().x(), f + ".to.x"), c.finite(w.to().y(), f + ".to.y")};
    if (wall.from == wall.to) c.fail(f + ".to", "a wall needs two different end points");
    wall.attenuation_db = c.range(w.attenuation_db(), f + ".attenuation_db", 0, 200, true);
    p.walls.push_back(std::move(wall));
  }
  if (s.has_profile()) {
    if (!config::ActivityProfile_IsValid(s.profile()))
      c.fail("profile", fmt::format("unknown profile {} (DAILY, DAY or NIGHT)",
                                    static_cast<int>(s.profile())));
    p.profile = s.profile();
  }
  if (s.has_day_start_h()) p.day_start_h = c.range(s.day_start_h(), "day_start_h", 0, 24, true);
  if (s.has_day_end_h()) p.day_end_h = c.range(s.day_end_h(), "day_end_h", 0, 24, true);
  if (p.day_end_h < p.day_start_h)
    c.fail("day_end_h",
           fmt::format("must not be before day_start_h ({} < {})", p.day_end_h, p.day_start_h));
  auto activity = [&](const config::Activity& a, SimulationParameters::Activity& out,
                      std::string_view name) {
    if (a.has_fading_sigma_db())
      out.fading_sigma_db =
          c.range(a.fading_sigma_db(), fmt::format("{}.fading_sigma_db", name), 0, 30, true);
    if (a.has_blockage_rate_per_hour())
      out.blockage_rate_per_hour =
          c.range(a.blockage_rate_per_hour(), fmt::format("{}.blockage_rate_per_hour", name), 0,
                  3600, true);
  };
  activity(s.day(), p.day, "day");
  activity(s.night(), p.night, "night");
  if (s.has_blockage_duration_s())
    p.blockage_duration_s =
        c.range(s.blockage_duration_s(), "blockage_duration_s", 0, 86400, false);
  if (s.has_blockage_attenuation_db())
    p.blockage_attenuation_db =
        c.range(s.blockage_attenuation_db(), "blockage_attenuation_db", 0, 200, true);
  if (s.has_beacon_interval_s())
    p.beacon_interval_s = c.range(s.beacon_interval_s(), "beacon_interval_s", 0.01, 86400, true);
  if (s.has_beacon_jitter()) {
    p.beacon_jitter = c.finite(s.beacon_jitter(), "beacon_jitter");
    if (p.beacon_jitter < 0 || p.beacon_jitter >= 1)
      c.fail("beacon_jitter", fmt::format("must be in [0, 1), got {}", p.beacon_jitter));
  }
  if (s.has_beacon_loss_probability()) {
    p.beacon_loss_probability = c.finite(s.beacon_loss_probability(), "beacon_loss_probability");
    if (p.beacon_loss_probability < 0 || p.beacon_loss_probability >= 1)
      c.fail("beacon_loss_probability",
             fmt::format("must be in [0, 1), got {}", p.beacon_loss_probability));
  }
  if (s.has_reader_capacity()) {
    if (s.reader_capacity() < 1) c.fail("reader_capacity", "must be at least 1");
    p.reader_capacity = s.reader_capacity();
  }
  if (s.has_capacity_window_s())
    p.capacity_window_s = c.range(s.capacity_window_s(), "capacity_window_s", 0.001, 86400, true);
  if (s.range_thresholds_dbm_size() > 0) {
    if (s.range_thresholds_dbm_size() > 32)
      c.fail("range_thresholds_dbm",
             fmt::format("at most 32 ranges, got {}", s.range_thresholds_dbm_size()));
    for (int i = 0; i < s.range_thresholds_dbm_size(); ++i) {
      const std::string f = fmt::format("range_thresholds_dbm[{}]", i);
      const double v = c.finite(s.range_thresholds_dbm(i), f);
      if (i > 0 && !(v < p.range_thresholds_dbm.back()))
        c.fail(f, fmt::format("must be below range {}'s threshold {} (range 1 is the shortest)", i,
                              p.range_thresholds_dbm.back()));
      p.range_thresholds_dbm.push_back(v);
    }
  } else {
    for (int r = 0; r < 8; ++r) p.range_thresholds_dbm.push_back(-45.0 - 5.0 * r);
  }
  if (s.has_range_dwell_s())
    p.range_dwell_s = c.range(s.range_dwell_s(), "range_dwell_s", 0.001, 86400, true);
  if (s.has_sensitivity_dbm())
    p.sensitivity_dbm = c.range(s.sensitivity_dbm(), "sensitivity_dbm", -300, 100, true);
  if (s.has_rssi_step_db())
    p.rssi_step_db = c.range(s.rssi_step_db(), "rssi_step_db", 0, 20, false);
  if (s.has_truth_interval_s())
    p.truth_interval_s = c.range(s.truth_interval_s(), "truth_interval_s", 0.001, 86400, true);
  if (s.has_carrier_frequency_hz())
    p.carrier_frequency_hz =
        c.range(s.carrier_frequency_hz(), "carrier_frequency_hz", 1e6, 1e12, true);
  if (s.has_multipath_k_factor_db())
    p.multipath_k_factor_db =
        c.range(s.multipath_k_factor_db(), "multipath_k_factor_db", -30, 60, true);
  if (s.has_multipath_components()) {
    if (s.multipath_components() > 4096)
      c.fail("multipath_components",
             fmt::format("must be in 0..4096, got {}", s.multipath_components()));
    p.multipath_components = s.multipath_components();
  }
  return p;
}

SimulationParameters resolve_simulation(const Site& site) {
  SimulationParameters p = simulation_parameters(site.simulation);
  for (std::size_t i = 0; i < site.readers.size(); ++i)
    if (!site.readers[i].position)
      throw SiteError(
          fmt::format("readers[{}].position: reader '{}' needs a position to be simulated", i,
                      site.readers[i].id));
  for (std::size_t i = 0; i < site.tracking_tags.size(); ++i) {
    const auto& t = site.tracking_tags[i];
    if (!t.position && t.path.empty())
      throw SiteError(fmt::format(
          "tracking_tags[{}].position: tag '{}' needs a position or a path to be simulated", i,
          t.id));
  }
  return p;
}

// -----------------------------------------------------------------------------

struct Simulator::Impl {
  // One reader-tag path the simulator follows.
  struct Link {
    std::uint32_t reader;
    std::uint8_t best_range = kNoRange;  // lowest range detected in this scan cycle
    float static_dbm = 0;                // mean received power (static tags)
    double blocked_until = -kInf;
    double next_blockage = kInf;  // next candidate blocking (thinned Poisson)
  };
  static constexpr std::uint8_t kNoRange = 0xff;

  struct Tag {
    bool moving = false;
    Vec3 position = Vec3::Zero();  // static tags
    std::vector<Vec3> route;       // moving tags: waypoints ...
    std::vector<double> route_at;  // ... and the distance along the route to each
    double speed_mps = 0;
    double power_offset_db = 0;
    Rng rng;
    std::uint32_t first_link = 0, link_count = 0;
  };

  struct Reader {
    Vec3 position;
    std::vector<Eigen::Vector3d> wave;     // shadowing field: wave vectors ...
    std::vector<double> phase;             // ... and phases
    std::vector<Eigen::Vector3d> scatter;  // multipath: scattered plane waves ...
    std::vector<double> scatter_phase;     // ... and their phases
    std::int64_t capacity_window = -1;
    std::uint32_t decoded_in_window = 0;
  };

  SimulationParameters p;
  SignalKind signal;
  std::vector<Tag> tags;  // TagTable order
  std::size_t reference_count = 0;
  std::vector<Reader> readers;
  std::vector<Link> links;
  double weakest_dbm;
  double blockage_peak_per_s;  // highest blockage rate of any activity
  std::int64_t dwell_ticks, cycle_ticks, capacity_ticks;
  std::int64_t now_ticks = 0;
  double now_s = 0;
  std::int64_t next_cycle_end;                           // POWER_LEVEL
  using Event = std::pair<std::int64_t, std::uint32_t>;  // beacon tick, tag
  std::priority_queue<Event, std::vector<Event>, std::greater<>> beacons;

  Impl(const Site& site, std::uint64_t seed);

  double shadowing_db(const Reader& r, const Vec3& at) const {
    if (p.shadowing_sigma_db == 0) return 0;
    double sum = 0;
    for (std::size_t m = 0; m < r.wave.size(); ++m) sum += std::cos(r.wave[m].dot(at) + r.phase[m]);
    return p.shadowing_sigma_db * std::sqrt(2.0 / double(r.wave.size())) * sum;
  }

  // Rician standing-wave pattern of a still room (Clarke's model): the direct
  // wave plus plane waves from scatterers in random directions, all at the
  // carrier's wavelength; mean power 1, so only the pattern is added.
  double multipath_db(const Reader& r, const Vec3& at) const {
    if (r.scatter.empty()) return 0;
    const double k = 2.0 * std::numbers::pi * p.carrier_frequency_hz / kSpeedOfLight;
    const double kf = std::pow(10.0, p.multipath_k_factor_db / 10.0);
    const double direct = std::sqrt(kf / (kf + 1.0));
    const double each = std::sqrt(1.0 / ((kf + 1.0) * double(r.scatter.size())));
    const double los_phase = k * (at - r.position).norm();
    double re = direct * std::cos(los_phase), im = direct * std::sin(los_phase);
    for (std::size_t m = 0; m < r.scatter.size(); ++m) {
      const double phase = r.scatter[m].dot(at) + r.scatter_phase[m];
      re += each * std::cos(phase);
      im += each * std::sin(phase);
    }
    return 10.0 * std::log10(std::max(re * re + im * im, 1e-4));  // deepest fade -40 dB
  }

  double wall_loss_db(const Vec3& a, const Vec3& b) const {
    double loss = 0;
    const Eigen::Vector2d a2 = a.head<2>(), b2 = b.head<2>();
    for (const auto& w : p.walls)
      if (segments_cross(a2, b2, w.from, w.to)) loss += w.attenuation_db;
    return loss;
  }

  double path_loss_db(const Vec3& a, const Vec3& b) const {
    const double d = std::max((a - b).norm(), p.reference_distance_m);
    return 10.0 * p.path_loss_exponent * std::log10(d / p.reference_distance_m);
  }

  // Mean power at reader r of a beacon sent from `at` (no fading, no blocking).
  double mean_power_dbm(const Tag& tag, const Reader& r, const Vec3& at) const {
    return p.reference_power_dbm + tag.power_offset_db - path_loss_db(r.position, at) -
           wall_loss_db(r.position, at) + shadowing_db(r, at) + multipath_db(r, at);
  }

  Vec3 position_at(const Tag& tag, double t) const {
    if (!tag.moving) return tag.position;
    const double length = tag.route_at.back();
    // Back and forth along the route, so the tag moves for the whole run.
    double s = std::fmod(tag.speed_mps * t, 2.0 * length);
    if (s > length) s = 2.0 * length - s;
    auto it = std::upper_bound(tag.route_at.begin(), tag.route_at.end(), s);
    if (it == tag.route_at.end()) return tag.route.back();
    const auto i = static_cast<std::size_t>(it - tag.route_at.begin());  // s < route_at[i], i >= 1
    const double seg = tag.route_at[i] - tag.route_at[i - 1];
    const double f = seg > 0 ? (s - tag.route_at[i - 1]) / seg : 0.0;
    return tag.route[i - 1] + f * (tag.route[i] - tag.route[i - 1]);
  }

  double next_interval_s(Rng& rng) const {
    return p.beacon_interval_s * (1.0 + p.beacon_jitter * (2.0 * rng.uniform() - 1.0));
  }

  // Whether the path is blocked by a person at time t; catches the blocking
  // process up to t (events thinned to the activity in force when they start).
  bool blocked(Link& link, Rng& rng, double t) const {
    while (link.next_blockage <= t) {
      const double start = link.next_blockage;
      const double rate = p.activity_at(start).blockage_rate_per_hour / 3600.0;
      if (rng.uniform() * blockage_peak_per_s < rate)
        link.blocked_until =
            std::max(link.blocked_until, start + rng.exponential(p.blockage_duration_s));
      link.next_blockage = start + rng.exponential(1.0 / blockage_peak_per_s);
    }
    return t < link.blocked_until;
  }

  void beacon(std::int64_t tick, std::uint32_t tag_index, std::vector<Reading>& out);
  void end_cycle(std::vector<Reading>& out);
};

Simulator::Impl::Impl(const Site& site, std::uint64_t seed)
    : p(resolve_simulation(site)), signal(site.signal) {
  weakest_dbm = p.weakest_decodable_dbm(signal);
  blockage_peak_per_s =
      std::max(p.day.blockage_rate_per_hour, p.night.blockage_rate_per_hour) / 3600.0;
  dwell_ticks = std::max<std::int64_t>(1, to_ticks(p.range_dwell_s));
  cycle_ticks = dwell_ticks * static_cast<std::int64_t>(p.range_thresholds_dbm.size());
  capacity_ticks = std::max<std::int64_t>(1, to_ticks(p.capacity_window_s));
  next_cycle_end = cycle_ticks;

  // Readers and their static shadowing fields: a sum of cosines with random
  // wave vectors from the spectrum of the exponential (Gudmundson) correlation
  // exp(-d / d_c), i.e. a 3D Student-t with one degree of freedom.
  for (const auto& r : site.readers) {
    Reader reader;
    reader.position = *r.position;
    Rng rng(stream_seed(seed, "shadowing", r.id));
    for (std::uint32_t m = 0; m < p.shadowing_components; ++m) {
      Eigen::Vector3d z(rng.normal(), rng.normal(), rng.normal());
      double w = std::abs(rng.normal());
      if (w < 1e-12) w = 1e-12;
      reader.wave.push_back(z / (w * p.shadowing_correlation_m));
      reader.phase.push_back(2.0 * std::numbers::pi * rng.uniform());
    }
    Rng scatter_rng(stream_seed(seed, "multipath", r.id));
    const double k = 2.0 * std::numbers::pi * p.carrier_frequency_hz / kSpeedOfLight;
    for (std::uint32_t m = 0; m < p.multipath_components; ++m) {
      // Uniform direction on the sphere: isotropic scattering.
      Eigen::Vector3d d(scatter_rng.normal(), scatter_rng.normal(), scatter_rng.normal());
      if (d.norm() < 1e-12) d = Eigen::Vector3d::UnitX();
      reader.scatter.push_back(k * d.normalized());
      reader.scatter_phase.push_back(2.0 * std::numbers::pi * scatter_rng.uniform());
    }
    readers.push_back(std::move(reader));
  }

  auto add_tag = [&](const TagInfo& info, bool tracking) {
    Tag tag;
    Rng power_rng(stream_seed(seed, "tag-power", info.id));
    tag.power_offset_db = p.tag_power_sigma_db * power_rng.normal();
    tag.rng = Rng(stream_seed(seed, "tag-dynamics", info.id));
    if (tracking && !info.path.empty()) {
      if (info.position) tag.route.push_back(*info.position);
      tag.route.insert(tag.route.end(), info.path.begin(), info.path.end());
      tag.route_at.push_back(0);
      for (std::size_t i = 1; i < tag.route.size(); ++i)
        tag.route_at.push_back(tag.route_at.back() + (tag.route[i] - tag.route[i - 1]).norm());
      tag.speed_mps = info.speed_mps;
      tag.moving = tag.route_at.back() > 0;
      tag.position = tag.route.front();
    } else {
      tag.position = *info.position;
    }
    tag.first_link = static_cast<std::uint32_t>(links.size());
    // A static tag keeps only the readers that can ever decode it: a beacon
    // 4.5 fading sigmas above its mean (probability 3e-6) is taken as never.
    // Cheaper tests first skip readers that even a +4 sigma shadowing and a
    // +6 dB standing-wave peak would leave out of reach (large sites).
    const double margin = 4.5 * std::max(p.day.fading_sigma_db, p.night.fading_sigma_db);
    const double random_peak = 4.0 * p.shadowing_sigma_db + (p.multipath_components ? 6.0 : 0.0);
    for (std::uint32_t r = 0; r < readers.size(); ++r) {
      Link link{r};
      if (!tag.moving) {
        const Reader& reader = readers[r];
        const double deterministic = p.reference_power_dbm + tag.power_offset_db -
                                     path_loss_db(reader.position, tag.position) -
                                     wall_loss_db(reader.position, tag.position);
        if (deterministic + random_peak + margin < weakest_dbm) continue;
        const double shadowed = deterministic + shadowing_db(reader, tag.position);
        if (shadowed + random_peak - 4.0 * p.shadowing_sigma_db + margin < weakest_dbm) continue;
        const double mean = shadowed + multipath_db(reader, tag.position);
        if (mean + margin < weakest_dbm) continue;
        link.static_dbm = static_cast<float>(mean);
      }
      if (blockage_peak_per_s > 0)
        link.next_blockage = tag.rng.exponential(1.0 / blockage_peak_per_s);
      links.push_back(link);
    }
    tag.link_count = static_cast<std::uint32_t>(links.size()) - tag.first_link;
    // Tags are switched on at random phases.
    const double first = p.beacon_interval_s * (1.0 + p.beacon_jitter) * tag.rng.uniform();
    beacons.emplace(to_ticks(first), static_cast<std::uint32_t>(tags.size()));
    tags.push_back(std::move(tag));
  };
  reference_count = site.reference_tags.size();
  tags.reserve(site.reference_tags.size() + site.tracking_tags.size());
  for (const auto& t : site.reference_tags) add_tag(t, false);
  for (const auto& t : site.tracking_tags) add_tag(t, true);
}

void Simulator::Impl::beacon(std::int64_t tick, std::uint32_t tag_index,
                             std::vector<Reading>& out) {
  Tag& tag = tags[tag_index];
  const double t = to_seconds(tick);
  const auto& activity = p.activity_at(t);
  const Vec3 at = tag.moving ? position_at(tag, t) : tag.position;
  const std::int64_t window = tick / capacity_ticks;
  const std::size_t range = static_cast<std::size_t>((tick % cycle_ticks) / dwell_ticks);
  for (std::uint32_t l = tag.first_link; l < tag.first_link + tag.link_count; ++l) {
    Link& link = links[l];
    Reader& reader = readers[link.reader];
    double power = tag.moving ? mean_power_dbm(tag, reader, at) : double(link.static_dbm);
    power += activity.fading_sigma_db * tag.rng.normal();
    if (blockage_peak_per_s > 0 && blocked(link, tag.rng, t)) power -= p.blockage_attenuation_db;
    if (power < weakest_dbm) continue;
    if (tag.rng.uniform() < p.beacon_loss_probability) continue;  // collision, interference
    if (reader.capacity_window != window) {
      reader.capacity_window = window;
      reader.decoded_in_window = 0;
    }
    if (reader.decoded_in_window >= p.reader_capacity) continue;
    ++reader.decoded_in_window;
    if (signal == SignalKind::RssiDbm) {
      out.push_back(
          {t, link.reader, tag_index, std::round(power / p.rssi_step_db) * p.rssi_step_db});
    } else if (power >= p.range_thresholds_dbm[range] && range < link.best_range) {
      link.best_range = static_cast<std::uint8_t>(range);
    }
  }
  const std::int64_t next = tick + std::max<std::int64_t>(1, to_ticks(next_interval_s(tag.rng)));
  beacons.emplace(next, tag_index);
}

void Simulator::Impl::end_cycle(std::vector<Reading>& out) {
  const double t = to_seconds(next_cycle_end);
  for (std::uint32_t i = 0; i < tags.size(); ++i) {
    const Tag& tag = tags[i];
    for (std::uint32_t l = tag.first_link; l < tag.first_link + tag.link_count; ++l) {
      Link& link = links[l];
      if (link.best_range == kNoRange) continue;
      out.push_back({t, link.reader, i, double(link.best_range + 1)});
      link.best_range = kNoRange;
    }
  }
  next_cycle_end += cycle_ticks;
}

Simulator::Simulator(const Site& site, std::uint64_t seed)
    : impl_(std::make_unique<Impl>(site, seed)) {}
Simulator::~Simulator() = default;
Simulator::Simulator(Simulator&&) noexcept = default;
Simulator& Simulator::operator=(Simulator&&) noexcept = default;

double Simulator::now() const { return impl_->now_s; }

void Simulator::advance(double t_end, std::vector<Reading>& out) {
  Impl& s = *impl_;
  if (!(t_end > s.now_s)) return;
  if (!(t_end <= kMaxSimulatedSeconds))
    throw std::out_of_range(fmt::format("site time {} s is beyond the simulator's {} s", t_end,
                                        kMaxSimulatedSeconds));
  const std::int64_t end = ticks_at_or_after(t_end);
  const bool scanning = s.signal == SignalKind::PowerLevel;
  while (true) {
    const std::int64_t beacon_tick = s.beacons.empty() ? end : s.beacons.top().first;
    // A beacon at the very tick a cycle ends belongs to the next cycle.
    if (scanning && s.next_cycle_end < end && s.next_cycle_end <= beacon_tick) {
      s.end_cycle(out);
      continue;
    }
    if (beacon_tick >= end) break;
    const auto tag = s.beacons.top().second;
    s.beacons.pop();
    s.beacon(beacon_tick, tag, out);
  }
  s.now_ticks = end;
  s.now_s = t_end;
}

Vec3 Simulator::true_position(std::size_t tracking_index, double t) const {
  return impl_->position_at(impl_->tags.at(impl_->reference_count + tracking_index), t);
}

const SimulationParameters& Simulator::parameters() const { return impl_->p; }

bool Simulator::is_moving(std::size_t tracking_index) const {
  return impl_->tags.at(impl_->reference_count + tracking_index).moving;
}

std::size_t Simulator::link_count() const { return impl_->links.size(); }

TruthFile simulated_truth(const Simulator& sim, const Site& site, double duration_s) {
  TruthFile truth;
  const double step = sim.parameters().truth_interval_s;
  for (std::size_t i = 0; i < site.tracking_tags.size(); ++i) {
    auto& rows = truth.by_tag[site.tracking_tags[i].id];
    if (!sim.is_moving(i)) {
      rows.push_back({0.0, sim.true_position(i, 0.0)});
      continue;
    }
    // Whole multiples of the interval in ticks, so times print short and exact.
    const std::int64_t step_ticks = std::max<std::int64_t>(1, to_ticks(step));
    for (std::int64_t n = 0;; ++n) {
      const double t = to_seconds(n * step_ticks);
      if (!(t < duration_s) && n > 0) break;
      rows.push_back({t, sim.true_position(i, t)});
    }
  }
  return truth;
}

void write_truth_csv(const std::filesystem::path& path, const Site& site, const TruthFile& truth) {
  OutputFile out(path);
  out.write("time_s,tag_id,x,y,z\n");
  fmt::memory_buffer buf;
  for (const auto& tag : site.tracking_tags) {
    auto it = truth.by_tag.find(tag.id);
    if (it == truth.by_tag.end()) continue;
    for (const auto& row : it->second) {
      buf.clear();
      fmt::format_to(std::back_inserter(buf), "{},{},{},{},{}\n", row.time_s, tag.id,
                     format_number(row.position.x()), format_number(row.position.y()),
                     format_number(row.position.z()));
      out.write(std::string_view(buf.data(), buf.size()));
    }
  }
  out.finish();
}

}  // namespace landmarc
