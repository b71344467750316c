#pragma once
// The algorithm seam: every way of turning signal vectors into positions is a
// Locator, made by name from the registry (common/src/algorithms/registry.cpp).
// A Locator builds an immutable Calibration from the reference tags' current
// vectors (shared by every window computed with that calibration) and
// locates batches of tracking tags against it, keeping per-tag state across
// windows where the algorithm needs it (a tracking filter). Exact LANDMARC is
// the algorithm named "landmarc".

#include <Eigen/Core>
#include <cmath>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "landmarc/locator.hpp"
#include "landmarc/signals.hpp"
#include "landmarc/site.hpp"
#include "landmarc/worker_pool.hpp"

namespace landmarc::algorithms {

// One tracking tag's answer: LANDMARC's Location (position, neighbours) and
// the estimated error radius in metres (NaN when the algorithm has none).
struct Fix {
  Location location;
  double error_m = NAN;
  // Mean over the readers that heard the tag of its value minus the
  // algorithm's signal map at the fix (NaN when the algorithm has no map):
  // what a transmit-offset stage learns the tag's offset from.
  double signal_residual = NAN;
};

// Which tag a signal vector belongs to, and its time: the window start
// (tumbling windows) or the newest reading (sliding).
struct TagTime {
  std::string_view id;
  double time_s = 0;
};

// An algorithm's view of one calibration epoch. Immutable once built, so one
// instance may serve several threads and windows.
class Calibration {
 public:
  virtual ~Calibration() = default;
  virtual std::size_t reference_count() const = 0;
  // Heap bytes this calibration holds, so a service can bound how many it
  // keeps by memory rather than by count (a site's size varies a thousandfold).
  virtual std::size_t memory_bytes() const = 0;
  // One Fix per column of s (readers x tags), without per-tag state.
  virtual void locate_batch(const Eigen::Ref<const Eigen::MatrixXd>& s,
                            std::span<Fix> out) const = 0;
};

class Locator {
 public:
  virtual ~Locator() = default;
  // The algorithm's registered name (an alias resolves to its target).
  virtual std::string_view name() const = 0;
  virtual std::shared_ptr<const Calibration> calibrate(ReferenceSet refs) const = 0;
  // Column c of s is the vector of tags[c]. Each tag's calls must come in
  // time order: an algorithm with per-tag state uses nothing later than the
  // vector's time (causal). The default has no state and returns the
  // calibration's answers.
  virtual void locate(const Calibration& calibration, const Eigen::Ref<const Eigen::MatrixXd>& s,
                      std::span<const TagTime> tags, std::span<Fix> out);
  // An offline algorithm revises every fix of a whole run after its last
  // window: finish() gets all of them, in the order locate() returned them.
  virtual bool revises_at_end() const { return false; }
  virtual void finish(std::span<const TagTime> /*tags*/, std::span<Fix> /*fixes*/) {}
  // Leave-one-out over reference tags: fix i locates row i of refs from the
  // other rows, as if it were a tracking tag (no per-tag state). The rows'
  // site indices must be distinct. The default calibrates once per left-out
  // row; an algorithm with a cheaper exact way overrides it.
  virtual std::vector<Fix> leave_one_out(const ReferenceSet& refs) const;
};

// ReferenceSet of the columns of theta (readers x heard): column i is the
// vector of reference tag heard[i], at its site position.
ReferenceSet reference_set(const Site& site, const Eigen::Ref<const Eigen::MatrixXd>& theta,
                           std::span<const std::uint32_t> heard);

// Leave-one-out error of every row of refs that the others locate (fewer
// than two rows: none): where the algorithm places it and how far that is
// from its known position. What the accuracy monitor publishes as its
// "reference-loo" scope and what the alarm engine judges jumps by.
struct LeftOutFix {
  std::uint32_t reference = 0;  // site index
  Fix fix;
  double error_m = 0;
};
std::vector<LeftOutFix> leave_one_out_errors(const Locator& algorithm, const ReferenceSet& refs);

// An algorithm built on another one (a fingerprint stage) and sharing its
// calibration: smoothing before it, filtering after it.
class LayeredLocator : public Locator {
 public:
  LayeredLocator(std::string name, std::unique_ptr<Locator> inner)
      : name_(std::move(name)), inner_(std::move(inner)) {}
  std::string_view name() const override { return name_; }
  std::shared_ptr<const Calibration> calibrate(ReferenceSet refs) const override {
    return inner_->calibrate(std::move(refs));
  }

 protected:
  Locator& inner() { return *inner_; }

 private:
  std::string name_;
  std::unique_ptr<Locator> inner_;
};

// A fingerprint algorithm without per-tag state: its calibration
// `C(refs, site, k, pool)` does all the work, spreading its batches over the
// worker pool (null: one thread).
template <typename C>
class CalibrationLocator final : public Locator {
 public:
  CalibrationLocator(std::string_view name, const Site& site, int k, WorkerPool* pool = nullptr)
      : name_(name), site_(&site), k_(k), pool_(pool) {}
  std::string_view name() const override { return name_; }
  std::shared_ptr<const Calibration> calibrate(ReferenceSet refs) const override {
    return std::make_shared<C>(std::move(refs), *site_, k_, pool_);
  }

 private:
  std::string_view name_;  // a literal of the registry
  const Site* site_;
  int k_;
  WorkerPool* pool_;
};

// Per-tag state of an algorithm, found by the tag's id without a copy.
struct TagIdHash {
  using is_transparent = void;
  std::size_t operator()(std::string_view s) const { return std::hash<std::string_view>{}(s); }
};
template <typename State>
using PerTag = std::unordered_map<std::string, State, TagIdHash, std::equal_to<>>;

// The state of `id` in `states`, default-constructed on first use.
template <typename State>
State& state_of(PerTag<State>& states, std::string_view id) {
  auto it = states.find(id);
  if (it == states.end()) it = states.emplace(std::string(id), State{}).first;
  return it->second;
}

struct LocatorConfig {
  int k = 4;                   // the site's (or --k) k: neighbours of exact LANDMARC
  const Site* site = nullptr;  // signal kind, missing value, reference layout
  // Spreads a batch over the cores where the algorithm can (exact LANDMARC);
  // owned by the caller and outliving every calibration made. nullptr: one
  // thread.
  WorkerPool* pool = nullptr;
};

struct AlgorithmInfo {
  std::string_view name;
  std::string_view summary;
  std::string_view alias_of;  // non-empty for an alias such as "recommended"
  std::function<std::unique_ptr<Locator>(const LocatorConfig&)> make;
  bool offline_only = false;  // not causal: for locate and evaluate, not the live service
};

// Every registered algorithm, in registry order.
std::span<const AlgorithmInfo> registered_algorithms();
// "landmarc, vire, ..." for help texts and errors.
std::string algorithm_names();
// nullptr for an unknown name.
const AlgorithmInfo* find_algorithm(std::string_view name);
// Throws std::invalid_argument naming the known algorithms.
std::unique_ptr<Locator> make_locator(std::string_view name, const LocatorConfig& config);

// The registry's entries, one per algorithm file.
AlgorithmInfo landmarc_algorithm();

}  // namespace landmarc::algorithms
