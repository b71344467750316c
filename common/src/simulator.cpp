#include "landmarc/simulator.hpp"

#include "landmarc/output_file.hpp"

#include <fmt/format.h>
#include <sys/mman.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <fstream>
#include <limits>
#include <numbers>
#include <optional>
#include <queue>
#include <stdexcept>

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

// --- screening of the static links --------------------------------------------
// The link setup evaluates the shadowing and standing-wave sums (96 cosines and
// 32 sines per reader-tag pair) for millions of pairs. It does so with a
// vectorised cosine and sine and a rigorous bound on how far the result can be
// from what the exact evaluation (std::cos, std::sin, in the order written)
// computes. Where the bound leaves a decision or the float that is kept open,
// the exact evaluation decides, so the links and their powers are the exact
// ones, bit for bit.

constexpr double kUnitRoundoff = 0x1.0p-53;
// Higham's gamma_n: bound on the relative error of n roundings.
constexpr double gamma_n(int n) { return n * kUnitRoundoff / (1.0 - n * kUnitRoundoff); }

// pi split for Cody-Waite reduction (the three parts sum to pi within 1e-49).
constexpr double kPi1 = 0x1.921fb54442d18p+1;
constexpr double kPi2 = 0x1.1a62633145c07p-53;
constexpr double kPi3 = -0x1.f1976b7ed8fbcp-109;
constexpr double kInvPi = 0x1.45f306dc9c883p-2;
constexpr double kRoundShifter = 0x1.8p52;  // x + 1.5 * 2^52 rounds x to an integer
// Arguments up to this size go through the fast path (|q| < 2^29, so q * pi2
// leaves |r| within 1.6 and the shifter trick exact).
constexpr double kFastArgumentLimit = 0x1.0p30;

// Taylor coefficients on the reduced argument |r| <= 1.6: cos to r^20 and
// sin to r^21 leave truncation errors below 3e-17. Horner's rule adds at most
// gamma_23 * cosh(1.6) < 7e-15, the coefficients' rounding 6e-16 and the
// reduction 3 * u * 1.6 < 6e-16. kTrigError takes more than ten times that.
constexpr std::array<double, 11> kCosTaylor = {1.0,
                                               -1.0 / 2,
                                               1.0 / 24,
                                               -1.0 / 720,
                                               1.0 / 40320,
                                               -1.0 / 3628800,
                                               1.0 / 479001600,
                                               -1.0 / 87178291200.0,
                                               1.0 / 20922789888000.0,
                                               -1.0 / 6402373705728000.0,
                                               1.0 / 2432902008176640000.0};
constexpr std::array<double, 11> kSinTaylor = {1.0,
                                               -1.0 / 6,
                                               1.0 / 120,
                                               -1.0 / 5040,
                                               1.0 / 362880,
                                               -1.0 / 39916800,
                                               1.0 / 6227020800.0,
                                               -1.0 / 1307674368000.0,
                                               1.0 / 355687428096000.0,
                                               -1.0 / 121645100408832000.0,
                                               1.0 / 51090942171709440000.0};
constexpr double kTrigError = 1e-13;
// std::cos and std::sin (glibc) are within one ulp; two ulps of 1 cover them.
constexpr double kLibmTrigError = 4.5e-16;

// cos(x) and sin(x) for |x| <= kFastArgumentLimit, each within kTrigError of
// the true value at x. Branch-free, so loops over it vectorise.
struct CosSin {
  double cos, sin;
};
inline CosSin fast_cos_sin(double x) {
  const double shifted = x * kInvPi + kRoundShifter;
  const double q = shifted - kRoundShifter;
  // cos(r + q pi) = (-1)^q cos(r), the same for sin: flip the sign when q is odd.
  const std::uint64_t odd = std::bit_cast<std::uint64_t>(shifted) << 63;
  double r = std::fma(-q, kPi1, x);
  r = std::fma(-q, kPi2, r);
  r = std::fma(-q, kPi3, r);
  const double r2 = r * r;
  double c = kCosTaylor[10], s = kSinTaylor[10];
  for (int k = 9; k >= 0; --k) {
    c = c * r2 + kCosTaylor[k];
    s = s * r2 + kSinTaylor[k];
  }
  s *= r;
  return {std::bit_cast<double>(std::bit_cast<std::uint64_t>(c) ^ odd),
          std::bit_cast<double>(std::bit_cast<std::uint64_t>(s) ^ odd)};
}

// Plane waves cos(w . x + phase) of one reader's field, laid out for the
// screening loop; components whose argument can exceed the fast path's limit
// somewhere on the site are summed with std::cos instead.
struct PlaneWaves {
  static constexpr std::size_t kLanes = 8;
  std::vector<double> wx, wy, wz, phase;  // fast components
  std::vector<Eigen::Vector3d> slow_wave;
  std::vector<double> slow_phase;
  double abs_w[3] = {0, 0, 0}, abs_phase = 0;  // sums of magnitudes, all components

  PlaneWaves() = default;
  PlaneWaves(const std::vector<Eigen::Vector3d>& waves, const std::vector<double>& phases,
             double max_coordinate) {
    for (std::size_t m = 0; m < waves.size(); ++m) {
      const Eigen::Vector3d& w = waves[m];
      for (int i = 0; i < 3; ++i) abs_w[i] += std::abs(w[i]);
      abs_phase += std::abs(phases[m]);
      if (w.cwiseAbs().sum() * max_coordinate + std::abs(phases[m]) <= kFastArgumentLimit) {
        wx.push_back(w.x());
        wy.push_back(w.y());
        wz.push_back(w.z());
        phase.push_back(phases[m]);
      } else {
        slow_wave.push_back(w);
        slow_phase.push_back(phases[m]);
      }
    }
  }
  std::size_t size() const { return wx.size() + slow_wave.size(); }

  // Bound on the sum over the components of |x_computed - x_exact| for two
  // evaluations of the arguments w . at + phase in any order (three products
  // and three additions each, with or without fused multiply-adds).
  double argument_error(const Vec3& at) const {
    const double a = abs_w[0] * std::abs(at.x()) + abs_w[1] * std::abs(at.y()) +
                     abs_w[2] * std::abs(at.z()) + abs_phase;
    return 2.0 * gamma_n(4) * a * (1.0 + 1e-6);
  }

  // Sums of cos and (when wanted) sin of the arguments at `at`.
  template <bool kWithSin>
  CosSin sums(const Vec3& at) const {
    const double a0 = at.x(), a1 = at.y(), a2 = at.z();
    double cs[kLanes] = {}, ss[kLanes] = {};
    const std::size_t n = wx.size(), blocks = n / kLanes * kLanes;
    for (std::size_t b = 0; b < blocks; b += kLanes) {
      for (std::size_t j = 0; j < kLanes; ++j) {
        const std::size_t i = b + j;
        const CosSin t = fast_cos_sin(wx[i] * a0 + wy[i] * a1 + wz[i] * a2 + phase[i]);
        cs[j] += t.cos;
        if constexpr (kWithSin) ss[j] += t.sin;
      }
    }
    for (std::size_t i = blocks; i < n; ++i) {
      const CosSin t = fast_cos_sin(wx[i] * a0 + wy[i] * a1 + wz[i] * a2 + phase[i]);
      cs[0] += t.cos;
      if constexpr (kWithSin) ss[0] += t.sin;
    }
    CosSin total{0, 0};
    for (std::size_t j = 0; j < kLanes; ++j) {
      total.cos += cs[j];
      total.sin += ss[j];
    }
    for (std::size_t m = 0; m < slow_wave.size(); ++m) {
      const double x = slow_wave[m].dot(at) + slow_phase[m];
      total.cos += std::cos(x);
      if constexpr (kWithSin) total.sin += std::sin(x);
    }
    return total;
  }

  // Bound on |sum computed here - sum computed exactly| of cosines (or sines)
  // of magnitude <= 1: each term's error, plus both summations' rounding.
  double sum_error(const Vec3& at) const {
    const double m = double(size());
    return m * (kTrigError + kLibmTrigError) + argument_error(at) +
           2.0 * gamma_n(int(size()) + 1) * m;
  }
};

// Large tables filled once (millions of links) fault in far fewer pages as
// transparent huge pages; only advice, so any failure is ignored.
void advise_huge_pages(void* data, std::size_t bytes) {
  constexpr std::uintptr_t kHugePage = 2u << 20;
  const auto begin = (reinterpret_cast<std::uintptr_t>(data) + kHugePage - 1) & ~(kHugePage - 1);
  const auto end = (reinterpret_cast<std::uintptr_t>(data) + bytes) & ~(kHugePage - 1);
  if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
}

// A closed interval known to contain a value.
struct Bounds {
  double lo, hi;
};

// Whether `value + offset < limit` as the exact evaluation computes it, for
// every value in `v` (one way or the other), or nullopt when the interval
// straddles the limit. `slack` covers the rounding of the additions.
// `offset_magnitude` is the sum of the magnitudes of the terms in `offset`.
std::optional<bool> below_for_all(Bounds v, double offset, double offset_magnitude, double limit) {
  const double slack =
      8.0 * kUnitRoundoff * (2.0 * std::max(std::abs(v.lo), std::abs(v.hi)) + offset_magnitude);
  if (v.hi + offset + slack < limit) return true;
  if (v.lo + offset - slack >= limit) return false;
  return std::nullopt;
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
  // 24 bytes: a large site has millions (2.9 million on the warehouse).
  struct Link {
    double blocked_until = -kInf;
    double next_blockage = kInf;  // next candidate blocking (thinned Poisson)
    float static_dbm = 0;         // mean received power (static tags)
    std::uint32_t reader : 24 = 0;
    std::uint32_t best_range : 8 = kNoRange;  // lowest range detected in this scan cycle
  };
  static constexpr std::uint8_t kNoRange = 0xff;
  static constexpr std::size_t kMaxReaders = std::size_t{1} << 24;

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
    PlaneWaves shadowing_waves, scatter_waves;  // the same fields, for the screening
    double scatter_each = 0;                    // amplitude of each scattered wave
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
  LinkSetup setup;
  // multipath_db's constants, for the screening.
  double multipath_wavenumber = 0, multipath_direct = 0;
  std::size_t exact_link_evaluations = 0;

  Impl(const Site& site, std::uint64_t seed, LinkSetup setup);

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

  // Mean power of a static link from a tag at `at`, or nullopt when the link
  // is left out (never decodable). `deterministic` is the power without the
  // static fields; `random_peak` and `margin` as in the link setup.
  std::optional<float> exact_static_dbm(const Reader& reader, const Vec3& at, double deterministic,
                                        double random_peak, double margin) const {
    const double shadowed = deterministic + shadowing_db(reader, at);
    if (shadowed + random_peak - 4.0 * p.shadowing_sigma_db + margin < weakest_dbm)
      return std::nullopt;
    const double mean = shadowed + multipath_db(reader, at);
    if (mean + margin < weakest_dbm) return std::nullopt;
    return static_cast<float>(mean);
  }

  // Bounds on the exact evaluation's shadowing_db(r, at).
  Bounds shadowing_bounds(const Reader& r, const Vec3& at) const {
    if (p.shadowing_sigma_db == 0) return {0, 0};
    const PlaneWaves& w = r.shadowing_waves;
    const double scale = p.shadowing_sigma_db * std::sqrt(2.0 / double(r.wave.size()));
    const double sum = w.sums<false>(at).cos;
    const double error = w.sum_error(at);
    // One more rounding in the product, on either side.
    const double slack = 4.0 * kUnitRoundoff * scale * (std::abs(sum) + error);
    return {scale * (sum - error) - slack, scale * (sum + error) + slack};
  }

  // Bounds on the exact evaluation's multipath_db(r, at).
  Bounds multipath_bounds(const Reader& r, const Vec3& at) const {
    if (r.scatter.empty()) return {0, 0};
    const PlaneWaves& w = r.scatter_waves;
    const double k = multipath_wavenumber, direct = multipath_direct, each = r.scatter_each;
    const double los_phase = k * (at - r.position).norm();
    const CosSin sums = w.sums<true>(at);
    const double re = direct * std::cos(los_phase) + each * sums.cos;
    const double im = direct * std::sin(los_phase) + each * sums.sin;
    // The line-of-sight phase differs by the rounding of a norm and a
    // product (relative gamma_6 each way); both sums by their summation's
    // rounding (any order) and each term's error.
    const double n = double(r.scatter.size());
    const double los_error = 2.0 * gamma_n(6) * std::abs(los_phase) + kLibmTrigError;
    const double error = 2.0 * gamma_n(int(r.scatter.size()) + 4) * (direct + n * each) +
                         each * w.sum_error(at) + direct * los_error;
    auto magnitude = [&](double v) -> Bounds {
      return {std::max(0.0, std::abs(v) - error), std::abs(v) + error};
    };
    const Bounds mre = magnitude(re), mim = magnitude(im);
    // re * re + im * im: two or three roundings in the exact evaluation, as
    // many here.
    const double power_lo = (mre.lo * mre.lo + mim.lo * mim.lo) * (1.0 - 8.0 * kUnitRoundoff);
    const double power_hi = (mre.hi * mre.hi + mim.hi * mim.hi) * (1.0 + 8.0 * kUnitRoundoff);
    // log10 is monotone and std::log10 within two ulps of it.
    return {10.0 * std::log10(std::max(power_lo, 1e-4)) - 1e-12,
            10.0 * std::log10(std::max(power_hi, 1e-4)) + 1e-12};
  }

  // exact_static_dbm's answer, found from the bounds where they decide it.
  std::optional<float> screened_static_dbm(const Reader& reader, const Vec3& at,
                                           double deterministic, double random_peak,
                                           double margin) {
    auto exact = [&] {
      ++exact_link_evaluations;
      return exact_static_dbm(reader, at, deterministic, random_peak, margin);
    };
    // deterministic + shadowing: one rounding (or none, fused) in the exact
    // evaluation.
    auto add = [](double a, Bounds b) -> Bounds {
      const double slack =
          4.0 * kUnitRoundoff * (std::abs(a) + std::max(std::abs(b.lo), std::abs(b.hi)));
      return {a + b.lo - slack, a + b.hi + slack};
    };
    const Bounds shadowed = add(deterministic, shadowing_bounds(reader, at));
    const double sigma4 = 4.0 * p.shadowing_sigma_db;
    const auto shadow_cut =
        below_for_all(shadowed, random_peak - sigma4 + margin,
                      std::abs(random_peak) + sigma4 + std::abs(margin), weakest_dbm);
    if (!shadow_cut) return exact();
    if (*shadow_cut) return std::nullopt;
    const Bounds multipath = multipath_bounds(reader, at);
    const double slack = 4.0 * kUnitRoundoff *
                         (std::max(std::abs(shadowed.lo), std::abs(shadowed.hi)) +
                          std::max(std::abs(multipath.lo), std::abs(multipath.hi)));
    const Bounds mean{shadowed.lo + multipath.lo - slack, shadowed.hi + multipath.hi + slack};
    const auto mean_cut = below_for_all(mean, margin, std::abs(margin), weakest_dbm);
    if (!mean_cut) return exact();
    if (*mean_cut) return std::nullopt;
    // Rounding to float is monotone: one float for both ends is the float.
    const float lo = static_cast<float>(mean.lo), hi = static_cast<float>(mean.hi);
    if (lo != hi) return exact();
    return lo;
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

Simulator::Impl::Impl(const Site& site, std::uint64_t seed, LinkSetup link_setup)
    : p(resolve_simulation(site)), signal(site.signal), setup(link_setup) {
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
  if (site.readers.size() >= kMaxReaders)
    throw SiteError(fmt::format("readers: the simulator takes fewer than {} readers, got {}",
                                kMaxReaders, site.readers.size()));
  // Largest coordinate of any static tag: bounds the plane waves' arguments.
  double max_coordinate = 0;
  for (const auto* tags_of_kind : {&site.reference_tags, &site.tracking_tags})
    for (const auto& t : *tags_of_kind)
      if (t.position) max_coordinate = std::max(max_coordinate, t.position->cwiseAbs().maxCoeff());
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
    reader.shadowing_waves = PlaneWaves(reader.wave, reader.phase, max_coordinate);
    reader.scatter_waves = PlaneWaves(reader.scatter, reader.scatter_phase, max_coordinate);
    const double kf = std::pow(10.0, p.multipath_k_factor_db / 10.0);
    multipath_wavenumber = k;
    multipath_direct = std::sqrt(kf / (kf + 1.0));
    reader.scatter_each = std::sqrt(1.0 / ((kf + 1.0) * double(reader.scatter.size())));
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
      Link link;
      link.reader = r;
      if (!tag.moving) {
        const Reader& reader = readers[r];
        const double deterministic = p.reference_power_dbm + tag.power_offset_db -
                                     path_loss_db(reader.position, tag.position) -
                                     wall_loss_db(reader.position, tag.position);
        if (deterministic + random_peak + margin < weakest_dbm) continue;
        const auto mean =
            setup == LinkSetup::Exact
                ? exact_static_dbm(reader, tag.position, deterministic, random_peak, margin)
                : screened_static_dbm(reader, tag.position, deterministic, random_peak, margin);
        if (!mean) continue;
        link.static_dbm = *mean;
      }
      if (blockage_peak_per_s > 0)
        link.next_blockage = tag.rng.exponential(1.0 / blockage_peak_per_s);
      if (links.size() == links.capacity()) {
        // Grow to what the tags so far predict for all of them: a large site
        // then fills its links once instead of copying them at every doubling.
        const std::size_t done = tags.size() + 1, total = tags.capacity();
        links.reserve(std::max(2 * links.size() + 64, links.size() / done * total * 21 / 20));
        advise_huge_pages(links.data(), links.capacity() * sizeof(Link));
      }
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
    } else if (power >= p.range_thresholds_dbm[range] && range < std::size_t{link.best_range}) {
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

Simulator::Simulator(const Site& site, std::uint64_t seed, LinkSetup setup)
    : impl_(std::make_unique<Impl>(site, seed, setup)) {}
Simulator::~Simulator() = default;
Simulator::Simulator(Simulator&&) noexcept = default;
Simulator& Simulator::operator=(Simulator&&) noexcept = default;

double Simulator::now() const { return impl_->now_s; }

void Simulator::advance(double t_end, std::vector<Reading>& out) {
  Impl& s = *impl_;
  if (!(t_end > s.now_s)) return;
  if (!(t_end <= kMaxSimulatedSeconds))
    throw std::out_of_range(
        fmt::format("site time {} s is beyond the simulator's {} s", t_end, kMaxSimulatedSeconds));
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

std::size_t Simulator::exact_link_evaluations() const { return impl_->exact_link_evaluations; }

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
