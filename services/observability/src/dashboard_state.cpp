#include <algorithm>
#include <cmath>

#include "landmarc/observability/dashboard.hpp"

namespace landmarc::obs {

using nlohmann::json;

namespace {

json point_json(const Vec3& p) { return json{{"x", p.x()}, {"y", p.y()}, {"z", p.z()}}; }

// A track point as drawn: its float rounded to the millimetre, so that the
// JSON says 12.346 rather than the float's 12.345678329467773.
double millimetres(float v) { return std::round(static_cast<double>(v) * 1e3) / 1e3; }

json optional_point(const std::optional<Vec3>& p) { return p ? point_json(*p) : json(nullptr); }

json stats_json(const ErrorStats& s) {
  return json{{"count", s.count},
              {"mean_m", s.mean_m},
              {"p50_m", s.p50_m},
              {"p90_m", s.p90_m},
              {"max_m", s.max_m}};
}

json cdf_json(std::vector<double> errors, std::size_t max_points) {
  json out = json::array();
  for (const auto& [e, f] : cdf_points(std::move(errors), max_points)) out.push_back({e, f});
  return out;
}

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

}  // namespace

std::vector<std::pair<double, double>> cdf_points(std::vector<double> errors,
                                                  std::size_t max_points) {
  std::vector<std::pair<double, double>> out;
  std::erase_if(errors, [](double e) { return !std::isfinite(e); });
  if (errors.empty() || max_points == 0) return out;
  std::sort(errors.begin(), errors.end());
  const std::size_t n = errors.size();
  const std::size_t points = std::min(n, max_points);
  out.reserve(points);
  for (std::size_t p = 1; p <= points; ++p) {
    // Rank of the p-th of `points` evenly spaced cumulative fractions.
    const std::size_t rank = (p * n + points - 1) / points;  // 1..n
    out.emplace_back(errors[rank - 1], static_cast<double>(rank) / static_cast<double>(n));
  }
  return out;
}

namespace {
std::shared_ptr<const Site> indexed(Site site) {
  site.index();
  return std::make_shared<const Site>(std::move(site));
}
}  // namespace

DashboardState::DashboardState(Site site, DashboardLimits limits)
    : DashboardState(indexed(std::move(site)), limits) {}

DashboardState::DashboardState(std::shared_ptr<const Site> site, DashboardLimits limits)
    : site_(std::move(site)), limits_(limits) {
  const std::size_t refs = site_->reference_tags.size();
  const std::size_t slots = refs + site_->tracking_tags.size();
  site_views_.resize(slots);
  slots_by_id_.resize(slots);
  for (std::size_t i = 0; i < slots; ++i) slots_by_id_[i] = static_cast<std::uint32_t>(i);
  const auto id_of = [&](std::uint32_t slot) -> const std::string& {
    return slot < refs ? site_->reference_tags[slot].id : site_->tracking_tags[slot - refs].id;
  };
  std::sort(slots_by_id_.begin(), slots_by_id_.end(),
            [&](std::uint32_t a, std::uint32_t b) { return id_of(a) < id_of(b); });
}

std::optional<std::size_t> DashboardState::site_slot(std::string_view id) const {
  if (const auto i = site_->reference_index(id)) return *i;
  if (const auto i = site_->tracking_index(id)) return site_->reference_tags.size() + *i;
  return std::nullopt;
}

template <class F>
void DashboardState::for_each_estimated(F&& f) const {
  const std::size_t refs = site_->reference_tags.size();
  auto site_it = slots_by_id_.begin();
  auto other_it = other_views_.begin();
  // The next estimated site view, or none.
  const auto skip_unestimated = [&] {
    while (site_it != slots_by_id_.end() &&
           (!site_views_[*site_it] || site_views_[*site_it]->updates == 0))
      ++site_it;
  };
  skip_unestimated();
  while (site_it != slots_by_id_.end() || other_it != other_views_.end()) {
    const std::string* site_id = nullptr;
    if (site_it != slots_by_id_.end())
      site_id = *site_it < refs ? &site_->reference_tags[*site_it].id
                                : &site_->tracking_tags[*site_it - refs].id;
    if (site_id && (other_it == other_views_.end() || *site_id < other_it->first)) {
      if (!f(*site_id, *site_views_[*site_it])) return;
      ++site_it;
      skip_unestimated();
    } else {
      if (!f(other_it->first, other_it->second)) return;
      ++other_it;
    }
  }
}

void DashboardState::changed() {
  ++version_;
  cv_.notify_all();
}

const std::string* DashboardState::neighbor_name(const std::string& id) {
  if (const auto i = site_->reference_index(id)) return &site_->reference_tags[*i].id;
  if (const auto it = other_neighbor_names_.find(id); it != other_neighbor_names_.end())
    return &*it;
  if (other_neighbor_names_.size() >= kMaxOtherNeighborNames) return nullptr;
  return &*other_neighbor_names_.insert(id).first;
}

void DashboardState::add_estimate(const std::string& tag_id, double t_s, const Vec3& position,
                                  std::vector<std::string> neighbors, std::optional<Vec3> truth,
                                  double estimated_error_m) {
  if (!position.allFinite()) return;
  if (!truth) {
    // A static tracking tag's site position is its truth; a moving one has none here.
    if (auto i = site_->tracking_index(tag_id)) {
      const auto& tag = site_->tracking_tags[*i];
      if (tag.path.empty() && tag.position) truth = tag.position;
    }
  }
  std::lock_guard lock(mutex_);
  TagView* slot_view = nullptr;
  if (const auto slot = site_slot(tag_id)) {
    auto& p = site_views_[*slot];
    if (!p) p = std::make_unique<TagView>();
    if (p->updates == 0) ++site_estimated_;
    slot_view = p.get();
  } else {
    slot_view = &other_views_[tag_id];
  }
  auto& view = *slot_view;
  view.t_s = t_s;
  view.position = position;
  view.neighbors.clear();
  for (const auto& n : neighbors)
    if (const auto* name = neighbor_name(n)) view.neighbors.push_back(name);
  view.truth = truth;
  view.estimated_error_m = estimated_error_m;
  const Eigen::Vector3f point = position.cast<float>();
  if (view.track.size() < limits_.track_points) {
    view.track.push_back(point);
  } else if (!view.track.empty()) {
    view.track[view.track_next] = point;
    view.track_next = (view.track_next + 1) % view.track.size();
  }
  view.received = std::chrono::steady_clock::now();
  ++view.updates;
  if (truth) {
    errors_.push_back((position - *truth).norm());
    while (errors_.size() > limits_.error_samples) errors_.pop_front();
  }
  last_data_ = view.received;
  if (!latest_t_s_ || t_s > *latest_t_s_) latest_t_s_ = t_s;
  changed();
}

void DashboardState::set_accuracy(const std::string& scope, const ErrorStats& stats, double t_s) {
  std::lock_guard lock(mutex_);
  if (const auto slot = site_slot(scope)) {
    auto& p = site_views_[*slot];
    if (!p) p = std::make_unique<TagView>();
    p->accuracy = ScopeView{stats, t_s};
  } else {
    scopes_[scope] = {stats, t_s};
  }
  changed();
}

void DashboardState::set_reference_errors(const std::vector<std::pair<std::string, double>>& errors,
                                          double t_s) {
  std::lock_guard lock(mutex_);
  for (const auto& [id, e] : errors)
    if (std::isfinite(e)) reference_errors_[id] = e;
  reference_errors_t_s_ = t_s;
  changed();
}

void DashboardState::set_alarms(std::vector<Alarm> alarms) {
  std::lock_guard lock(mutex_);
  alarms_ = std::move(alarms);
  changed();
}

json DashboardState::site_json() const {
  json readers = json::array(), refs = json::array(), tracking = json::array();
  double min_x = INFINITY, min_y = INFINITY, max_x = -INFINITY, max_y = -INFINITY;
  auto extend = [&](const Vec3& p) {
    min_x = std::min(min_x, p.x());
    min_y = std::min(min_y, p.y());
    max_x = std::max(max_x, p.x());
    max_y = std::max(max_y, p.y());
  };
  for (const auto& r : site_->readers) {
    readers.push_back({{"id", r.id}, {"position", optional_point(r.position)}});
    if (r.position) extend(*r.position);
  }
  for (const auto& t : site_->reference_tags) {
    refs.push_back({{"id", t.id}, {"position", optional_point(t.position)}});
    if (t.position) extend(*t.position);
  }
  for (const auto& t : site_->tracking_tags) {
    json path = json::array();
    for (const auto& p : t.path) {
      path.push_back(point_json(p));
      extend(p);
    }
    tracking.push_back({{"id", t.id},
                        {"position", optional_point(t.position)},
                        {"moving", !t.path.empty()},
                        {"path", path}});
    if (t.position) extend(*t.position);
  }
  json bounds = nullptr;
  if (std::isfinite(min_x))
    bounds = {{"min_x", min_x}, {"min_y", min_y}, {"max_x", max_x}, {"max_y", max_y}};
  return json{{"name", site_->name},    {"signal", std::string(to_string(site_->signal))},
              {"k", site_->k},          {"readers", readers},
              {"reference_tags", refs}, {"tracking_tags", tracking},
              {"bounds", bounds}};
}

json DashboardState::estimates_json(ListPage page) const {
  std::lock_guard lock(mutex_);
  const std::size_t limit = std::min(page.limit, limits_.page_tags);
  json tags = json::array();
  const std::size_t count = site_estimated_ + other_views_.size();
  std::size_t index = 0;
  for_each_estimated([&](const std::string& id, const TagView& v) {
    if (index++ < page.offset) return true;
    if (tags.size() >= limit) return false;
    json track = json::array();
    for (std::size_t i = 0; i < v.track.size(); ++i) {  // oldest first
      const auto& p = v.track[(v.track_next + i) % v.track.size()];
      track.push_back({millimetres(p.x()), millimetres(p.y()), millimetres(p.z())});
    }
    json neighbor_ids = json::array();
    for (const auto* n : v.neighbors) neighbor_ids.push_back(*n);
    const bool is_reference = site_->reference_index(id).has_value();
    tags.push_back({{"tag_id", id},
                    {"kind", is_reference ? "reference" : "tracking"},
                    {"t_s", v.t_s},
                    {"position", point_json(v.position)},
                    {"neighbors", neighbor_ids},
                    {"truth", optional_point(v.truth)},
                    {"error_m", v.truth ? json((v.position - *v.truth).norm()) : json(nullptr)},
                    {"estimated_error_m",
                     v.estimated_error_m >= 0 ? json(v.estimated_error_m) : json(nullptr)},
                    {"track", track},
                    {"updates", v.updates},
                    {"age_s", seconds_since(v.received)}});
    return true;
  });
  json missing = json::array();
  std::size_t missing_count = 0;
  for (const auto& t : site_->tracking_tags) {
    const auto slot = site_slot(t.id);
    const bool estimated = slot && site_views_[*slot] && site_views_[*slot]->updates > 0;
    if (!estimated && missing_count++ < limits_.page_tags) missing.push_back(t.id);
  }
  return json{{"count", count},
              {"offset", std::min(page.offset, count)},
              {"limit", limit},
              {"latest_t_s", latest_t_s_ ? json(*latest_t_s_) : json(nullptr)},
              {"data_age_s", last_data_ ? json(seconds_since(*last_data_)) : json(nullptr)},
              {"tags", tags},
              {"not_yet_estimated", missing},
              {"not_yet_estimated_count", missing_count}};
}

json DashboardState::accuracy_json() const {
  std::lock_guard lock(mutex_);
  json scopes = json::object();
  const auto add_scope = [&](const std::string& scope, const ScopeView& v) {
    auto s = stats_json(v.stats);
    s["t_s"] = v.t_s;
    scopes[scope] = s;
  };
  for (const auto& [scope, v] : scopes_) add_scope(scope, v);
  const std::size_t refs = site_->reference_tags.size();
  for (std::size_t slot = 0; slot < site_views_.size(); ++slot)
    if (const auto& view = site_views_[slot]; view && view->accuracy)
      add_scope(slot < refs ? site_->reference_tags[slot].id : site_->tracking_tags[slot - refs].id,
                *view->accuracy);
  std::vector<double> recent(errors_.begin(), errors_.end());
  std::vector<double> loo;
  json loo_list = json::array();
  for (const auto& [id, e] : reference_errors_) {
    loo.push_back(e);
    loo_list.push_back({{"tag_id", id}, {"error_m", e}});
  }
  return json{{"scopes", scopes},
              {"recent", stats_json(summarize(recent))},
              {"cdf",
               {{"tracking", cdf_json(recent, limits_.cdf_points)},
                {"reference_loo", cdf_json(loo, limits_.cdf_points)}}},
              {"reference_loo", loo_list},
              {"reference_loo_t_s",
               reference_errors_.empty() ? json(nullptr) : json(reference_errors_t_s_)}};
}

json DashboardState::alarms_json(ListPage page) const {
  std::lock_guard lock(mutex_);
  const std::size_t limit = std::min(page.limit, limits_.page_tags);
  const std::size_t offset = std::min(page.offset, alarms_.size());
  json list = json::array();
  std::size_t active = 0;
  for (std::size_t i = 0; i < alarms_.size(); ++i) {
    const auto& a = alarms_[i];
    active += a.active ? 1 : 0;
    if (i < offset || i - offset >= limit) continue;
    list.push_back({{"kind", std::string(to_string(a.kind))},
                    {"subject", a.subject},
                    {"active", a.active},
                    {"raised_s", a.raised_s},
                    {"cleared_s", a.cleared_s ? json(*a.cleared_s) : json(nullptr)},
                    {"value", a.value},
                    {"limit", a.limit},
                    {"message", a.message},
                    {"examples", a.examples}});
  }
  return json{{"active", active},
              {"count", alarms_.size()},
              {"offset", offset},
              {"limit", limit},
              {"alarms", list}};
}

json DashboardState::snapshot_json() const {
  return json{{"version", version()},
              {"estimates", estimates_json()},
              {"accuracy", accuracy_json()},
              {"alarms", alarms_json()}};
}

std::uint64_t DashboardState::version() const {
  std::lock_guard lock(mutex_);
  return version_;
}

std::uint64_t DashboardState::wait_change(std::uint64_t seen,
                                          std::chrono::milliseconds timeout) const {
  std::unique_lock lock(mutex_);
  cv_.wait_for(lock, timeout, [&] { return closed_ || version_ != seen; });
  return version_;
}

void DashboardState::close() {
  std::lock_guard lock(mutex_);
  closed_ = true;
  cv_.notify_all();
}

bool DashboardState::closed() const {
  std::lock_guard lock(mutex_);
  return closed_;
}

}  // namespace landmarc::obs
