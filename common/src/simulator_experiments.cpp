#include "landmarc/simulator_experiments.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <map>

#include "landmarc/offline.hpp"
#include "landmarc/tag_table.hpp"

namespace landmarc {
namespace {

PaperSeries series(std::string label, std::vector<double> errors) {
  PaperSeries s{std::move(label), std::move(errors), {}};
  s.stats = summarize(s.errors);
  return s;
}

// Runs each site once per seed and k set, however many figures use it.
class Runs {
 public:
  explicit Runs(const PaperOptions& o) : o_(o) {}

  const Site& site(const std::string& name) {
    auto it = sites_.find(name);
    if (it == sites_.end())
      it = sites_.emplace(name, load_site(o_.sites_dir / (name + ".json"))).first;
    return it->second;
  }

  const GroupedErrors& errors(const std::string& name, int k) {
    auto key = std::make_pair(name, k);
    auto it = cache_.find(key);
    if (it != cache_.end()) return it->second;
    // Every k the experiments use, in one simulation.
    const std::vector<int> ks{1, 2, 3, 4, 5, 8};
    auto all = simulate_and_evaluate(site(name), o_.seed, o_.hours, ks);
    for (std::size_t i = 0; i < ks.size(); ++i) cache_[{name, ks[i]}] = std::move(all[i]);
    return cache_.at(key);
  }

 private:
  const PaperOptions& o_;
  std::map<std::string, Site> sites_;
  std::map<std::pair<std::string, int>, GroupedErrors> cache_;
};

// Second series no more than `factor` times the first's mean error.
bool within(const PaperSeries& a, const PaperSeries& b, double factor) {
  return b.stats.mean_m <= factor * a.stats.mean_m && a.stats.mean_m <= factor * b.stats.mean_m;
}

}  // namespace

std::vector<double> GroupedErrors::between_hours(double from_h, double to_h) const {
  std::vector<double> out;
  for (std::size_t i = 0; i < errors.size(); ++i) {
    const double hour = std::fmod(window_start_s[i] / 3600.0, 24.0);
    if (hour >= from_h && hour < to_h) out.push_back(errors[i]);
  }
  return out;
}

std::vector<GroupedErrors> simulate_and_evaluate(const Site& site, std::uint64_t seed, int hours,
                                                 const std::vector<int>& ks) {
  Simulator sim(site, seed);
  const double duration = double(hours) * kGroupSeconds;
  std::vector<Reading> readings;
  sim.advance(duration, readings);
  const TruthFile truth = simulated_truth(sim, site, duration);
  const TagTable tags(site);
  std::vector<GroupedErrors> out;
  for (int k : ks) {
    GroupedErrors g;
    for (const auto& e : locate_readings(readings, site, tags, {kGroupSeconds, k})) {
      auto at = truth_for(truth, e.tag_id, e.window_start_s, kGroupSeconds);
      if (!at) continue;
      g.errors.push_back((e.position - *at).norm());
      g.window_start_s.push_back(e.window_start_s);
    }
    out.push_back(std::move(g));
  }
  return out;
}

std::vector<std::string> paper_site_names() {
  return {"paper-standard",      "paper-placement2", "paper-3readers", "paper-dense",
          "paper-dense-2",       "paper-sparse",     "paper-sparse-2", "paper-partition",
          "paper-standard-rssi", "shelf-3d"};
}

std::vector<PaperFigure> run_paper_experiments(const PaperOptions& o) {
  Runs runs(o);
  std::vector<PaperFigure> figures;
  auto wanted = [&](const std::string& id) {
    return o.only.empty() || std::find(o.only.begin(), o.only.end(), id) != o.only.end();
  };
  const std::string standard = "paper-standard";

  if (wanted("fig5")) {
    PaperFigure f{"fig5",
                  "k = 1..5, standard placement",
                  "k = 4 works best; p50 about 1 m, max below 2 m",
                  "k = 4 within 5% of the best mean error",
                  false,
                  {}};
    double best = INFINITY;
    for (int k = 1; k <= 5; ++k) {
      f.series.push_back(series(fmt::format("k = {}", k), runs.errors(standard, k).errors));
      best = std::min(best, f.series.back().stats.mean_m);
    }
    f.finding_holds = f.series[3].stats.mean_m <= 1.05 * best;
    figures.push_back(std::move(f));
  }
  if (wanted("fig6")) {
    const auto& g = runs.errors(standard, 4);
    PaperFigure f{"fig6",
                  "day (10-15 h) vs night (0-5 h) groups of the standard run, k = 4",
                  "not much difference between day and night",
                  "mean errors within 25% of each other",
                  false,
                  {series("day 10:00-15:00", g.between_hours(10, 15)),
                   series("night 00:00-05:00", g.between_hours(0, 5))}};
    f.finding_holds = within(f.series[0], f.series[1], 1.25);
    figures.push_back(std::move(f));
  }
  if (wanted("fig7")) {
    PaperFigure f{"fig7",
                  "tracking-tag placement 1 vs 2 (figure 4), k = 4",
                  "the distribution changes but the accuracy stays at the same level",
                  "mean errors within 25% of each other",
                  false,
                  {series("placement 1", runs.errors(standard, 4).errors),
                   series("placement 2", runs.errors("paper-placement2", 4).errors)}};
    f.finding_holds = within(f.series[0], f.series[1], 1.25);
    figures.push_back(std::move(f));
  }
  if (wanted("fig8")) {
    PaperFigure f{"fig8",
                  "4 readers vs 3 readers, k = 4",
                  "more readers give better accuracy",
                  "4 readers have the lower mean error",
                  false,
                  {series("4 readers", runs.errors(standard, 4).errors),
                   series("3 readers", runs.errors("paper-3readers", 4).errors)}};
    f.finding_holds = f.series[0].stats.mean_m < f.series[1].stats.mean_m;
    figures.push_back(std::move(f));
  }
  if (wanted("fig12")) {
    PaperFigure f{"fig12",
                  "higher reference density (figure 11: Near 1, Near 2), k = 4",
                  "accuracy improves, though less than expected",
                  "both higher-density runs have a lower mean error than the standard",
                  false,
                  {series("standard", runs.errors(standard, 4).errors),
                   series("Near 1", runs.errors("paper-dense", 4).errors),
                   series("Near 2", runs.errors("paper-dense-2", 4).errors)}};
    f.finding_holds = f.series[1].stats.mean_m < f.series[0].stats.mean_m &&
                      f.series[2].stats.mean_m < f.series[0].stats.mean_m;
    figures.push_back(std::move(f));
  }
  if (wanted("fig14")) {
    PaperFigure f{"fig14",
                  "lower reference density (figure 13: Far 1, Far 2), k = 4",
                  "accuracy drops quite significantly",
                  "both lower-density runs have a mean error at least 20% above the standard",
                  false,
                  {series("standard", runs.errors(standard, 4).errors),
                   series("Far 1", runs.errors("paper-sparse", 4).errors),
                   series("Far 2", runs.errors("paper-sparse-2", 4).errors)}};
    f.finding_holds = f.series[1].stats.mean_m >= 1.2 * f.series[0].stats.mean_m &&
                      f.series[2].stats.mean_m >= 1.2 * f.series[0].stats.mean_m;
    figures.push_back(std::move(f));
  }
  if (wanted("fig9")) {
    PaperFigure f{"fig9",
                  "a partition shadowing two reference tags (figure 9), k = 4",
                  "the partition makes neighbour selection worse: more error",
                  "the partitioned site has the higher mean error",
                  false,
                  {series("no partition", runs.errors(standard, 4).errors),
                   series("partition", runs.errors("paper-partition", 4).errors)}};
    f.finding_holds = f.series[1].stats.mean_m > f.series[0].stats.mean_m;
    figures.push_back(std::move(f));
  }
  if (wanted("rssi")) {
    PaperFigure f{"rssi",
                  "power levels vs RSSI readers (section 6, first problem), k = 4",
                  "reporting signal strength directly would reduce errors",
                  "RSSI readers have the lower mean error",
                  false,
                  {series("POWER_LEVEL", runs.errors(standard, 4).errors),
                   series("RSSI_DBM", runs.errors("paper-standard-rssi", 4).errors)}};
    f.finding_holds = f.series[1].stats.mean_m < f.series[0].stats.mean_m;
    figures.push_back(std::move(f));
  }
  if (wanted("3d")) {
    PaperFigure f{"3d",
                  "two shelf levels, 3D positions: k = 4 vs k = 8 (section 6)",
                  "in 3D the number of neighbours is likely to increase from 4 to 8",
                  "k = 8 has a mean error no worse than 5% above k = 4",
                  false,
                  {series("k = 4", runs.errors("shelf-3d", 4).errors),
                   series("k = 8", runs.errors("shelf-3d", 8).errors)}};
    f.finding_holds = f.series[1].stats.mean_m <= 1.05 * f.series[0].stats.mean_m;
    figures.push_back(std::move(f));
  }
  return figures;
}

}  // namespace landmarc
