#pragma once
// What the accuracy monitor's dashboard and JSON API show: the site, the
// latest estimate of every tag with its recent track, the error against truth
// where known, accuracy figures, a CDF of recent errors and the alarms.
// Thread-safe: the service's DDS callbacks write, HTTP handlers read.
// install_dashboard() adds the routes (docs/observability.md):
//   GET /                      the dashboard (static files built into the binary)
//   GET /api/site              site map
//   GET /api/estimates         latest estimate per tag, with track and error (paged)
//   GET /api/accuracy          figures per scope and the error CDFs
//   GET /api/alarms            alarms, active first (paged)
//   GET /api/events            server-sent events: a "snapshot" on every change

#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "landmarc/alarms.hpp"
#include "landmarc/evaluation.hpp"
#include "landmarc/site.hpp"

namespace landmarc::obs {

class HttpServer;

struct DashboardLimits {
  std::size_t track_points = 30;     // recent positions kept per tag
  std::size_t error_samples = 2000;  // recent errors behind the CDF and "recent" figures
  std::size_t cdf_points = 200;      // most points sent per CDF
  std::size_t max_streams = 8;       // concurrent /api/events clients
  // Most tags in one /api/estimates page, and most alarms in one
  // /api/alarms page (and in each /api/events push): a warehouse's 100,000
  // tags make a 25 MB page, and its JSON tree takes ten times that while it
  // is built; 10,000 silent reference tags are as many alarms.
  std::size_t page_tags = 5000;
};

// Which part of a list (/api/estimates, /api/alarms) a request wants:
// `offset` entries skipped (tags in tag-id order, alarms active first), then
// at most `limit` (capped by DashboardLimits::page_tags).
struct ListPage {
  std::size_t offset = 0;
  std::size_t limit = SIZE_MAX;
};

class DashboardState {
 public:
  explicit DashboardState(Site site, DashboardLimits limits = {});
  // Shares the caller's site (indexed) instead of keeping a copy.
  explicit DashboardState(std::shared_ptr<const Site> site, DashboardLimits limits = {});

  // One location estimate at site time t_s. Truth, where given (or known
  // from the site), adds the error to the CDF.
  void add_estimate(const std::string& tag_id, double t_s, const Vec3& position,
                    std::vector<std::string> neighbors, std::optional<Vec3> truth = std::nullopt,
                    double estimated_error_m = -1);  // negative: unknown
  // Figures of a scope as the monitor computed them ("all", "reference-loo", a tag).
  void set_accuracy(const std::string& scope, const ErrorStats& stats, double t_s);
  // Latest leave-one-out error of each reference tag.
  void set_reference_errors(const std::vector<std::pair<std::string, double>>& errors, double t_s);
  void set_alarms(std::vector<Alarm> alarms);

  nlohmann::json site_json() const;
  nlohmann::json estimates_json(ListPage page = {}) const;
  nlohmann::json accuracy_json() const;
  nlohmann::json alarms_json(ListPage page = {}) const;
  // Everything that changes, as pushed on /api/events.
  nlohmann::json snapshot_json() const;

  // Changes so far; wait_change blocks until there are more than `seen`, the
  // timeout passes, or close() is called. Returns the current count.
  std::uint64_t version() const;
  std::uint64_t wait_change(std::uint64_t seen, std::chrono::milliseconds timeout) const;
  // Wakes every waiter for good (server shutting down).
  void close();
  bool closed() const;

  // Live streams (/api/events clients) open now.
  std::size_t open_streams() const { return open_streams_.load(); }
  void stream_opened() { ++open_streams_; }
  void stream_closed() { --open_streams_; }

  const Site& site() const { return *site_; }
  const DashboardLimits& limits() const { return limits_; }

 private:
  struct ScopeView {
    ErrorStats stats;
    double t_s = 0;
  };
  struct TagView {
    double t_s = 0;
    Vec3 position = Vec3::Zero();
    // Names held by the site, or by other_neighbor_names_: a pointer each
    // instead of a string each (the warehouse keeps 100,000 of these views).
    std::vector<const std::string*> neighbors;
    std::optional<Vec3> truth;
    double estimated_error_m = -1;  // the algorithm's error radius, negative: unknown
    // A ring once full, track_next the oldest: a vector grows by the points
    // a tag has, where a deque takes a 512-byte block for its first one (on a
    // site of 100,000 tags, 50 MB before any track is drawn).
    // Float: a track is only drawn, and keeps a millimetre to 10 km.
    std::vector<Eigen::Vector3f> track;
    std::size_t track_next = 0;
    std::chrono::steady_clock::time_point received;
    std::uint64_t updates = 0;          // 0: no estimate yet (the view holds only the figures)
    std::optional<ScopeView> accuracy;  // the tag's own figures (set_accuracy)
  };
  void changed();                                           // mutex_ held
  const std::string* neighbor_name(const std::string& id);  // mutex_ held; null: not kept
  // The slot of a site tag in site_views_ (reference tags, then tracking tags).
  std::optional<std::size_t> site_slot(std::string_view id) const;
  // Calls f(id, view) for every estimated tag in tag-id order until f returns false.
  template <class F>
  void for_each_estimated(F&& f) const;  // mutex_ held
  std::shared_ptr<const Site> site_;
  DashboardLimits limits_;
  mutable std::mutex mutex_;
  mutable std::condition_variable cv_;
  std::uint64_t version_ = 0;
  bool closed_ = false;
  std::atomic<std::size_t> open_streams_{0};
  // The site's tags by slot, a view allocated at a tag's first estimate or
  // figures: a pointer per tag instead of a string-keyed map node and a
  // second map for the figures (on the warehouse, 10 MB less).
  std::vector<std::unique_ptr<TagView>> site_views_;
  std::vector<std::uint32_t> slots_by_id_;  // every slot, in tag-id order
  std::size_t site_estimated_ = 0;          // site views with updates > 0
  // Tags the site does not list.
  std::map<std::string, TagView, std::less<>> other_views_;
  // Neighbours the site does not list (another locator's virtual references),
  // at most kMaxOtherNeighborNames of them; further ones are not drawn.
  static constexpr std::size_t kMaxOtherNeighborNames = 4096;
  std::set<std::string, std::less<>> other_neighbor_names_;
  std::deque<double> errors_;
  std::map<std::string, ScopeView, std::less<>> scopes_;  // scopes other than site tags
  std::map<std::string, double, std::less<>> reference_errors_;
  double reference_errors_t_s_ = 0;
  std::vector<Alarm> alarms_;
  std::optional<std::chrono::steady_clock::time_point> last_data_;
  std::optional<double> latest_t_s_;
};

// Adds the dashboard, the JSON API and the live stream to `server`.
void install_dashboard(HttpServer& server, std::shared_ptr<DashboardState> state);

// Points of an empirical CDF, (error, cumulative fraction), at most max_points.
std::vector<std::pair<double, double>> cdf_points(std::vector<double> errors,
                                                  std::size_t max_points);

}  // namespace landmarc::obs
