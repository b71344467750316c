// Leave-one-out over reference tags through the algorithm seam gives, for
// exact LANDMARC, the same bits as the two copies it replaced: the
// monitor's (one locator per left-out column of a calibration snapshot) and
// the alarm engine's (one locator per heard reference of a calibration
// table). Checked on the paper's testbed and on a denser grid, with
// quantised signals (ties in E), exact duplicate vectors (E = 0), unheard
// references, every k, and the seam's generic path beside LANDMARC's own.
#include <gtest/gtest.h>

#include <fmt/format.h>

#include <cmath>
#include <cstring>
#include <random>

#include "landmarc/alarms.hpp"
#include "landmarc/algorithms/locator_algorithm.hpp"
#include "landmarc/locator.hpp"
#include "landmarc/site.hpp"

namespace landmarc {
namespace {

const std::string kSites = LANDMARC_SITES_DIR;

// The monitor's leave-one-out as it was: columns of theta are heard[i].
std::vector<double> monitor_loo_before(const Site& site, const Eigen::MatrixXd& theta,
                                       const std::vector<std::uint32_t>& heard, int k) {
  std::vector<double> errors;
  if (heard.size() < 2) return errors;
  const auto readers = theta.rows();
  const auto m = static_cast<Eigen::Index>(heard.size());
  for (Eigen::Index left_out = 0; left_out < m; ++left_out) {
    ReferenceSet refs;
    refs.signals.resize(m - 1, readers);
    refs.positions.resize(m - 1, 3);
    Eigen::Index row = 0;
    for (Eigen::Index i = 0; i < m; ++i) {
      if (i == left_out) continue;
      const auto j = heard[static_cast<std::size_t>(i)];
      refs.site_index.push_back(j);
      refs.signals.row(row) = theta.col(i).transpose();
      refs.positions.row(row) = site.reference_tags[j].position->transpose();
      ++row;
    }
    LandmarcLocator locator(k, std::move(refs));
    const auto loc = locator.locate(theta.col(left_out));
    const auto j = heard[static_cast<std::size_t>(left_out)];
    errors.push_back((loc.position - *site.reference_tags[j].position).norm());
  }
  return errors;
}

// The alarm engine's as it was.
std::vector<ReferenceLooError> engine_loo_before(const CalibrationTable& table, const Site& site,
                                                 int k) {
  std::vector<ReferenceLooError> out;
  for (std::uint32_t j = 0; j < site.reference_tags.size(); ++j) {
    if (!table.heard(j)) continue;
    auto others = table.candidates(j);
    if (others.size() == 0) continue;
    const LandmarcLocator locator(k, std::move(others));
    const Location loc = locator.locate(table.vectors().col(j));
    if (loc.count == 0) continue;
    out.push_back({j, (loc.position - *site.reference_tags[j].position).norm(), loc.position});
  }
  return out;
}

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

// A log-distance signal with noise, rounded to whole dB (many equal E);
// every seventh reference copies its predecessor's vector (E = 0), and
// every eleventh is not heard at all.
CalibrationTable calibration_of(const Site& site, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 2.0);
  CalibrationTable table(site);
  Eigen::VectorXd previous;
  for (std::uint32_t j = 0; j < site.reference_tags.size(); ++j) {
    if (j % 11 == 10) continue;
    Eigen::VectorXd v(static_cast<Eigen::Index>(site.reader_count()));
    for (std::size_t r = 0; r < site.reader_count(); ++r) {
      const double d = (*site.reference_tags[j].position - *site.readers[r].position).norm();
      v[static_cast<Eigen::Index>(r)] = std::round(-40 - 25 * std::log10(1 + d) + noise(rng));
    }
    if (j % 7 == 6 && previous.size()) v = previous;
    table.set(j, v);
    previous = v;
  }
  return table;
}

Site grid_site(int nx, int ny) {
  std::string json = R"({"name": "loo-grid", "readers": [
      {"id": "R1", "position": {"x": 0, "y": 0}}, {"id": "R2", "position": {"x": 9, "y": 0}},
      {"id": "R3", "position": {"x": 0, "y": 9}}, {"id": "R4", "position": {"x": 9, "y": 9}},
      {"id": "R5", "position": {"x": 4.5, "y": 0}}, {"id": "R6", "position": {"x": 4.5, "y": 9}}],
      "reference_tags": [)";
  for (int i = 0; i < nx; ++i)
    for (int j = 0; j < ny; ++j)
      json += fmt::format(R"({}{{"id": "G{}_{}", "position": {{"x": {}, "y": {}}}}})",
                          i + j ? "," : "", i, j, 0.5 + 0.8 * i, 0.5 + 0.8 * j);
  json += "]}";
  return parse_site(json, "loo-grid.json");
}

// Heard columns of a table, as the monitor receives them in a snapshot.
void snapshot_of(const CalibrationTable& table, const Site& site, Eigen::MatrixXd& theta,
                 std::vector<std::uint32_t>& heard) {
  heard.clear();
  for (std::uint32_t j = 0; j < site.reference_tags.size(); ++j)
    if (table.heard(j)) heard.push_back(j);
  theta.resize(static_cast<Eigen::Index>(site.reader_count()),
               static_cast<Eigen::Index>(heard.size()));
  for (std::size_t i = 0; i < heard.size(); ++i)
    theta.col(static_cast<Eigen::Index>(i)) = table.vectors().col(heard[i]);
}

// The generic path of the seam (one calibration per left-out reference),
// which every algorithm without its own inherits.
class GenericLandmarc final : public algorithms::Locator {
 public:
  GenericLandmarc(int k, const Site& site)
      : inner_(algorithms::make_locator("landmarc", {k, &site})) {}
  std::string_view name() const override { return "landmarc"; }
  std::shared_ptr<const algorithms::Calibration> calibrate(ReferenceSet refs) const override {
    return inner_->calibrate(std::move(refs));
  }

 private:
  std::unique_ptr<algorithms::Locator> inner_;
};

void expect_same_as_before(const Site& site, unsigned seed, int k_max = kMaxK) {
  const auto table = calibration_of(site, seed);
  Eigen::MatrixXd theta;
  std::vector<std::uint32_t> heard;
  snapshot_of(table, site, theta, heard);
  ASSERT_GE(heard.size(), 10u);
  for (int k = 1; k <= k_max; ++k) {
    SCOPED_TRACE(fmt::format("{}, k = {}", site.name, k));
    // The monitor: the errors it publishes as "reference-loo".
    const auto before = monitor_loo_before(site, theta, heard, k);
    const auto landmarc = algorithms::make_locator("landmarc", {k, &site});
    const GenericLandmarc generic(k, site);
    const auto refs = algorithms::reference_set(site, theta, heard);
    for (const algorithms::Locator* algorithm :
         {static_cast<const algorithms::Locator*>(landmarc.get()),
          static_cast<const algorithms::Locator*>(&generic)}) {
      const auto now = algorithms::leave_one_out_errors(*algorithm, refs);
      ASSERT_EQ(now.size(), before.size());
      for (std::size_t i = 0; i < now.size(); ++i) {
        EXPECT_EQ(now[i].reference, heard[i]);
        EXPECT_TRUE(same_bits(now[i].error_m, before[i]))
            << heard[i] << ": " << now[i].error_m << " vs " << before[i];
      }
    }
    // The alarm engine: error and estimate of each heard reference.
    const auto engine_before = engine_loo_before(table, site, k);
    const auto engine_now = leave_one_out_errors(table, site, k);
    ASSERT_EQ(engine_now.size(), engine_before.size());
    for (std::size_t i = 0; i < engine_now.size(); ++i) {
      EXPECT_EQ(engine_now[i].reference, engine_before[i].reference);
      EXPECT_TRUE(same_bits(engine_now[i].error_m, engine_before[i].error_m));
      for (int c = 0; c < 3; ++c)
        EXPECT_TRUE(same_bits(engine_now[i].estimate[c], engine_before[i].estimate[c]));
    }
  }
}

TEST(LeaveOneOutSeam, BitIdenticalOnThePaperTestbed) {
  expect_same_as_before(load_site(kSites + "/paper-standard-rssi.json"), 1);
}

TEST(LeaveOneOutSeam, BitIdenticalOnAGridWithTiesAndDuplicates) {
  expect_same_as_before(grid_site(12, 12), 2);
}

// More references than one slice of queries (1,024) in the batch path.
TEST(LeaveOneOutSeam, BitIdenticalOnAGridOfSeveralSlices) {
  expect_same_as_before(grid_site(45, 30), 3, 5);
}

TEST(LeaveOneOutSeam, TooFewReferencesGiveNoErrors) {
  const Site site = grid_site(1, 2);
  CalibrationTable table(site);
  table.set(0, Eigen::VectorXd::Constant(6, -60.0));
  EXPECT_TRUE(leave_one_out_errors(table, site, 4).empty());  // one heard: nothing to locate from
  table.set(1, Eigen::VectorXd::Constant(6, -61.0));
  const auto two = leave_one_out_errors(table, site, 4);
  ASSERT_EQ(two.size(), 2u);
  // Each is placed on the other.
  EXPECT_EQ(two[0].estimate, *site.reference_tags[1].position);
  EXPECT_EQ(two[1].estimate, *site.reference_tags[0].position);
}

}  // namespace
}  // namespace landmarc
