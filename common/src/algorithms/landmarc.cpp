// Exact LANDMARC (CONTRACT 5.4-5.6) behind the algorithm seam: the answers of
// LandmarcLocator, unchanged.
#include "landmarc/algorithms/locator_algorithm.hpp"

namespace landmarc::algorithms {
namespace {

class LandmarcCalibration final : public Calibration {
 public:
  LandmarcCalibration(int k, ReferenceSet refs, WorkerPool* pool)
      : locator_(k, std::move(refs)), pool_(pool) {}
  std::size_t reference_count() const override { return locator_.reference_count(); }
  void locate_batch(const Eigen::Ref<const Eigen::MatrixXd>& s, std::span<Fix> out) const override {
    std::vector<Location> locations(out.size());
    if (pool_)
      locator_.locate_batch(s, locations, *pool_);
    else
      locator_.locate_batch(s, locations);
    for (std::size_t i = 0; i < out.size(); ++i) out[i] = {locations[i], NAN};
  }

 private:
  LandmarcLocator locator_;
  WorkerPool* pool_;
};

class LandmarcAlgorithm final : public Locator {
 public:
  LandmarcAlgorithm(int k, WorkerPool* pool) : k_(k), pool_(pool) {}
  std::string_view name() const override { return "landmarc"; }
  std::shared_ptr<const Calibration> calibrate(ReferenceSet refs) const override {
    return std::make_shared<LandmarcCalibration>(k_, std::move(refs), pool_);
  }

 private:
  int k_;
  WorkerPool* pool_;
};

}  // namespace

AlgorithmInfo landmarc_algorithm() {
  return {"landmarc", "exact LANDMARC: k nearest reference tags weighted by 1/E^2 (default)", "",
          [](const LocatorConfig& c) { return std::make_unique<LandmarcAlgorithm>(c.k, c.pool); }};
}

}  // namespace landmarc::algorithms
