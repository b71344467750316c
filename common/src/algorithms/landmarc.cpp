// Exact LANDMARC (CONTRACT 5.4-5.6) behind the algorithm seam: the answers of
// LandmarcLocator, unchanged.
#include "landmarc/algorithms/locator_algorithm.hpp"

namespace landmarc::algorithms {
namespace {

class LandmarcCalibration final : public Calibration {
 public:
  LandmarcCalibration(int k, ReferenceSet refs) : locator_(k, std::move(refs)) {}
  std::size_t reference_count() const override { return locator_.reference_count(); }
  void locate_batch(const Eigen::Ref<const Eigen::MatrixXd>& s, std::span<Fix> out) const override {
    std::vector<Location> locations(out.size());
    locator_.locate_batch(s, locations);
    for (std::size_t i = 0; i < out.size(); ++i) out[i] = {locations[i], NAN};
  }

 private:
  LandmarcLocator locator_;
};

class LandmarcAlgorithm final : public Locator {
 public:
  explicit LandmarcAlgorithm(int k) : k_(k) {}
  std::string_view name() const override { return "landmarc"; }
  std::shared_ptr<const Calibration> calibrate(ReferenceSet refs) const override {
    return std::make_shared<LandmarcCalibration>(k_, std::move(refs));
  }

 private:
  int k_;
};

}  // namespace

AlgorithmInfo landmarc_algorithm() {
  return {"landmarc", "exact LANDMARC: k nearest reference tags weighted by 1/E^2 (default)", "",
          [](const LocatorConfig& c) { return std::make_unique<LandmarcAlgorithm>(c.k); }};
}

}  // namespace landmarc::algorithms
