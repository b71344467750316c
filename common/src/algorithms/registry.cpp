// The algorithm registry. Adding an algorithm: one file in this folder that
// defines its `AlgorithmInfo xxx_algorithm()`, and one line below.
#include <fmt/format.h>

#include <stdexcept>

#include "landmarc/algorithms/lattice_posterior.hpp"
#include "landmarc/algorithms/locator_algorithm.hpp"
#include "landmarc/algorithms/offline_smoother.hpp"
#include "landmarc/algorithms/signal_smoothing.hpp"
#include "landmarc/algorithms/tracking_filter.hpp"
#include "landmarc/algorithms/transmit_offset.hpp"
#include "landmarc/algorithms/virtual_references.hpp"

namespace landmarc::algorithms {

std::span<const AlgorithmInfo> registered_algorithms() {
  // clang-format off
  static const std::vector<AlgorithmInfo> all = {
      landmarc_algorithm(),
      vire_algorithm(),
      vire_kalman_algorithm(),
      vire_smooth_algorithm(),
      vire_offset_algorithm(),
      vire_offset_kalman_algorithm(),
      posterior_algorithm(),
      posterior_kalman_algorithm(),
      posterior_offset_kalman_algorithm(),
      offline_smoother_algorithm(),
      recommended_algorithm(),
  };
  // clang-format on
  return all;
}

void Locator::locate(const Calibration& calibration, const Eigen::Ref<const Eigen::MatrixXd>& s,
                     std::span<const TagTime> /*tags*/, std::span<Fix> out) {
  calibration.locate_batch(s, out);
}

std::string algorithm_names() {
  std::string out;
  for (const auto& a : registered_algorithms()) {
    if (!out.empty()) out += ", ";
    out += a.name;
  }
  return out;
}

const AlgorithmInfo* find_algorithm(std::string_view name) {
  for (const auto& a : registered_algorithms())
    if (a.name == name) return a.alias_of.empty() ? &a : find_algorithm(a.alias_of);
  return nullptr;
}

std::unique_ptr<Locator> make_locator(std::string_view name, const LocatorConfig& config) {
  const auto* a = find_algorithm(name);
  if (!a)
    throw std::invalid_argument(
        fmt::format("unknown algorithm '{}' (known: {})", name, algorithm_names()));
  return a->make(config);
}

}  // namespace landmarc::algorithms
