// Fence engine: a uniform grid over the zones' bounding boxes (inflated by
// their tolerance) finds the few zones a fix can affect; a small state per
// tag and zone applies the hysteresis of model.hpp.

#include "landmarc/hub/fences.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <queue>
#include <stdexcept>
#include <unordered_map>

#include "geometry.hpp"

namespace landmarc::hub {
namespace {

std::int64_t seconds_to_ns(double s) { return std::llround(s * 1e9); }

struct CompiledZone {
  double min_x, min_y, max_x, max_y;  // bounding box inflated by the tolerance
  std::int64_t exit_delay_ns, min_dwell_ns;
  std::int64_t timeout_ns;  // 0: a silent tag stays inside
  bool other_floor;         // on a floor the fixes are not on: contains none
};

// Signed distance to the zone's border, positive inside. With a z range,
// the vertical overshoot counts too (the larger of the two decides).
double zone_depth(const Zone& zone, double x, double y, double z) {
  const Point2 p{x, y};
  double depth = zone.shape == Zone::Shape::Circle
                     ? geometry::circle_depth(zone.center, zone.radius_m, p)
                     : geometry::polygon_depth(zone.polygon, p);
  if (zone.z_min) depth = std::min(depth, z - *zone.z_min);
  if (zone.z_max) depth = std::min(depth, *zone.z_max - z);
  return depth;
}

CompiledZone compile(const Zone& zone, std::optional<int> floor) {
  CompiledZone c{};
  c.other_floor = zone.floor && floor && *zone.floor != *floor;
  if (zone.shape == Zone::Shape::Circle) {
    c.min_x = zone.center.x - zone.radius_m;
    c.max_x = zone.center.x + zone.radius_m;
    c.min_y = zone.center.y - zone.radius_m;
    c.max_y = zone.center.y + zone.radius_m;
  } else {
    c.min_x = c.max_x = zone.polygon.front().x;
    c.min_y = c.max_y = zone.polygon.front().y;
    for (const Point2& v : zone.polygon) {
      c.min_x = std::min(c.min_x, v.x);
      c.max_x = std::max(c.max_x, v.x);
      c.min_y = std::min(c.min_y, v.y);
      c.max_y = std::max(c.max_y, v.y);
    }
  }
  c.min_x -= zone.tolerance_m;
  c.min_y -= zone.tolerance_m;
  c.max_x += zone.tolerance_m;
  c.max_y += zone.tolerance_m;
  c.exit_delay_ns = seconds_to_ns(zone.exit_delay_s);
  c.min_dwell_ns = seconds_to_ns(zone.min_dwell_s);
  c.timeout_ns = seconds_to_ns(zone.timeout_s);
  return c;
}

// Zone indices per cell of a uniform grid covering every inflated box.
class Grid {
 public:
  void build(const std::vector<CompiledZone>& zones) {
    cells_.clear();
    n_ = 0;
    if (zones.empty()) return;
    min_x_ = zones[0].min_x, min_y_ = zones[0].min_y;
    double max_x = zones[0].max_x, max_y = zones[0].max_y;
    for (const auto& z : zones) {
      min_x_ = std::min(min_x_, z.min_x);
      min_y_ = std::min(min_y_, z.min_y);
      max_x = std::max(max_x, z.max_x);
      max_y = std::max(max_y, z.max_y);
    }
    n_ = static_cast<int>(
        std::clamp(std::ceil(std::sqrt(static_cast<double>(zones.size()))) * 2.0, 1.0, 512.0));
    cell_w_ = std::max((max_x - min_x_) / n_, 1e-9);
    cell_h_ = std::max((max_y - min_y_) / n_, 1e-9);
    cells_.assign(static_cast<std::size_t>(n_) * n_, {});
    for (std::uint32_t i = 0; i < zones.size(); ++i) {
      const int x0 = column(zones[i].min_x), x1 = column(zones[i].max_x);
      const int y0 = row(zones[i].min_y), y1 = row(zones[i].max_y);
      for (int yy = y0; yy <= y1; ++yy) {
        for (int xx = x0; xx <= x1; ++xx)
          cells_[static_cast<std::size_t>(yy) * n_ + xx].push_back(i);
      }
    }
  }

  const std::vector<std::uint32_t>* at(double x, double y) const {
    if (n_ == 0) return nullptr;
    const double cx = (x - min_x_) / cell_w_, cy = (y - min_y_) / cell_h_;
    if (!(cx >= 0.0 && cy >= 0.0 && cx <= n_ && cy <= n_)) return nullptr;
    return &cells_[static_cast<std::size_t>(row(y)) * n_ + column(x)];
  }

 private:
  int column(double x) const {
    return std::clamp(static_cast<int>((x - min_x_) / cell_w_), 0, n_ - 1);
  }
  int row(double y) const {
    return std::clamp(static_cast<int>((y - min_y_) / cell_h_), 0, n_ - 1);
  }

  int n_ = 0;
  double min_x_ = 0, min_y_ = 0, cell_w_ = 1, cell_h_ = 1;
  std::vector<std::vector<std::uint32_t>> cells_;
};

// A tag's relation to one zone; kept only while it is inside or entering.
struct ZoneState {
  std::uint32_t zone = 0;
  bool inside = false;
  bool entering = false;  // inside by more than the tolerance, dwell running
  bool leaving = false;   // outside by more than the tolerance, exit delay running
  std::int64_t entry_since = 0;
  std::int64_t exit_since = 0;
  std::int64_t stay = 0;  // which stay inside a timeout belongs to (numbered per engine)
  double exit_x = 0, exit_y = 0, exit_z = 0;  // the fix that started the exit delay
};

// A tag's last fix, kept while it is inside or entering a zone.
struct LastFix {
  std::int64_t ns = 0;
  double x = 0, y = 0, z = 0;
};

struct TagState {
  LastFix last;
  std::vector<ZoneState> zones;
};

// An exit that may fall due without a new fix: an exit delay running
// (since = its first fix outside), or a zone's timeout on a tag inside
// (since = the stay's number; checked against the tag's last fix when it
// comes due, and queued again while newer fixes keep the tag inside).
struct DueExit {
  std::int64_t due_ns;
  std::string tag_id;
  std::uint32_t zone;
  std::int64_t since;
  bool timeout = false;
  bool operator>(const DueExit& o) const { return due_ns > o.due_ns; }
};

}  // namespace

struct FenceEngine::Impl {
  std::optional<int> floor;
  std::vector<Zone> zones;
  std::vector<CompiledZone> compiled;
  Grid grid;
  std::unordered_map<std::string, TagState> tags;
  std::int64_t stays = 0;  // entries so far: each stay inside has its own number
  std::priority_queue<DueExit, std::vector<DueExit>, std::greater<>> due;

  FenceEventRecord exit_at(const std::string& tag_id, std::uint32_t zone, std::int64_t ns, double x,
                           double y, double z) const {
    return {zones[zone].id, tag_id, FenceEventRecord::Kind::Exit, ns, x, y, z};
  }

  // The exit an exit delay decides: when the delay ran out, where the tag
  // was first seen outside.
  FenceEventRecord exit_event(const std::string& tag_id, const ZoneState& s) const {
    return exit_at(tag_id, s.zone, s.exit_since + compiled[s.zone].exit_delay_ns, s.exit_x,
                   s.exit_y, s.exit_z);
  }

  // The exit of a tag silent inside a zone for its timeout: at the last
  // fix plus the timeout, where that fix was.
  FenceEventRecord timeout_event(const std::string& tag_id, const ZoneState& s,
                                 const LastFix& last) const {
    return exit_at(tag_id, s.zone, last.ns + compiled[s.zone].timeout_ns, last.x, last.y, last.z);
  }

  void enter(const std::string& tag_id, ZoneState& s, std::int64_t t) {
    s.inside = true;
    s.entering = false;
    s.stay = ++stays;
    if (compiled[s.zone].timeout_ns > 0)
      due.push({t + compiled[s.zone].timeout_ns, tag_id, s.zone, s.stay, true});
  }

  // Applies one fix to one zone state, appending the events it decides.
  // `last` is the tag's fix before this one.
  void step(const std::string& tag_id, ZoneState& s, double depth, const LocationRecord& fix,
            const LastFix& last, std::vector<FenceEventRecord>& out) {
    const Zone& zone = zones[s.zone];
    const CompiledZone& c = compiled[s.zone];
    const std::int64_t t = fix.event_ns;
    // An exit already due before this fix, the last fix's state having held
    // until now: the exit delay's or the timeout's, whichever fell due first
    // (as the clock would have decided it).
    if (s.inside) {
      const std::int64_t delay_due =
          s.leaving ? s.exit_since + c.exit_delay_ns : std::numeric_limits<std::int64_t>::max();
      const std::int64_t timeout_due =
          c.timeout_ns > 0 ? last.ns + c.timeout_ns : std::numeric_limits<std::int64_t>::max();
      if (std::min(delay_due, timeout_due) <= t) {
        out.push_back(delay_due <= timeout_due ? exit_event(tag_id, s)
                                               : timeout_event(tag_id, s, last));
        s.inside = s.leaving = false;
      }
    }
    if (s.inside) {
      if (depth < -zone.tolerance_m) {
        if (!s.leaving) {
          s.leaving = true;
          s.exit_since = t;
          s.exit_x = fix.x, s.exit_y = fix.y, s.exit_z = fix.z;
          if (c.exit_delay_ns > 0) due.push({t + c.exit_delay_ns, tag_id, s.zone, t});
        }
        if (s.exit_since + c.exit_delay_ns <= t) {
          out.push_back(exit_event(tag_id, s));
          s.inside = s.leaving = false;
        }
      } else {
        s.leaving = false;
      }
    } else if (depth > zone.tolerance_m) {
      if (!s.entering) {
        s.entering = true;
        s.entry_since = t;
      }
      if (t - s.entry_since >= c.min_dwell_ns) {
        out.push_back({zone.id, tag_id, FenceEventRecord::Kind::Entry, t, fix.x, fix.y, fix.z});
        enter(tag_id, s, t);
      }
    } else if (depth < -zone.tolerance_m) {
      s.entering = false;
    }
  }

  static void drop_idle(TagState& tag) {
    std::erase_if(tag.zones, [](const ZoneState& s) { return !s.inside && !s.entering; });
  }

  void rebuild_due() {
    due = {};
    for (const auto& [tag_id, tag] : tags) {
      for (const ZoneState& s : tag.zones) {
        if (s.inside && s.leaving && compiled[s.zone].exit_delay_ns > 0) {
          due.push({s.exit_since + compiled[s.zone].exit_delay_ns, tag_id, s.zone, s.exit_since});
        }
        if (s.inside && compiled[s.zone].timeout_ns > 0) {
          due.push({tag.last.ns + compiled[s.zone].timeout_ns, tag_id, s.zone, s.stay, true});
        }
      }
    }
  }
};

FenceEngine::FenceEngine() : impl_(std::make_unique<Impl>()) {}
FenceEngine::FenceEngine(std::optional<int> floor) : impl_(std::make_unique<Impl>()) {
  impl_->floor = floor;
}
FenceEngine::~FenceEngine() = default;
FenceEngine::FenceEngine(FenceEngine&&) noexcept = default;
FenceEngine& FenceEngine::operator=(FenceEngine&&) noexcept = default;

void FenceEngine::set_zones(std::vector<Zone> zones) {
  std::sort(zones.begin(), zones.end(), [](const Zone& a, const Zone& b) { return a.id < b.id; });
  for (std::size_t i = 0; i < zones.size(); ++i) {
    if (auto reason = validate_zone(zones[i]); !reason.empty()) {
      throw std::invalid_argument("zone '" + zones[i].id + "': " + reason);
    }
    if (i > 0 && zones[i].id == zones[i - 1].id) {
      throw std::invalid_argument("zone '" + zones[i].id + "': id given twice");
    }
  }
  // Old index -> new index for zones whose id and revision are unchanged.
  std::vector<std::int64_t> remap(impl_->zones.size(), -1);
  for (std::size_t i = 0; i < impl_->zones.size(); ++i) {
    const Zone& old = impl_->zones[i];
    auto it = std::lower_bound(zones.begin(), zones.end(), old.id,
                               [](const Zone& z, const std::string& id) { return z.id < id; });
    if (it != zones.end() && it->id == old.id && it->revision == old.revision) {
      remap[i] = it - zones.begin();
    }
  }
  for (auto it = impl_->tags.begin(); it != impl_->tags.end();) {
    auto& states = it->second.zones;
    std::erase_if(states, [&](const ZoneState& s) { return remap[s.zone] < 0; });
    for (ZoneState& s : states) s.zone = static_cast<std::uint32_t>(remap[s.zone]);
    it = states.empty() ? impl_->tags.erase(it) : std::next(it);
  }
  impl_->zones = std::move(zones);
  impl_->compiled.clear();
  for (const Zone& z : impl_->zones) impl_->compiled.push_back(compile(z, impl_->floor));
  impl_->grid.build(impl_->compiled);
  impl_->rebuild_due();
}

const std::vector<Zone>& FenceEngine::zones() const { return impl_->zones; }

std::vector<FenceEventRecord> FenceEngine::update(const LocationRecord& fix) {
  std::vector<FenceEventRecord> out;
  if (!std::isfinite(fix.x) || !std::isfinite(fix.y) || !std::isfinite(fix.z)) return out;
  Impl& im = *impl_;
  auto found = im.tags.find(fix.tag_id);
  if (found != im.tags.end() && fix.event_ns < found->second.last.ns) return out;  // out of order

  TagState scratch;
  TagState& tag = found != im.tags.end() ? found->second : scratch;
  const LastFix last = tag.last;
  tag.last = {fix.event_ns, fix.x, fix.y, fix.z};
  for (ZoneState& s : tag.zones) {
    const Zone& z = im.zones[s.zone];
    im.step(fix.tag_id, s, zone_depth(z, fix.x, fix.y, fix.z), fix, last, out);
  }
  if (const auto* cell = im.grid.at(fix.x, fix.y)) {
    const std::size_t known = tag.zones.size();
    for (std::uint32_t zi : *cell) {
      const auto end = tag.zones.begin() + static_cast<std::ptrdiff_t>(known);
      if (std::any_of(tag.zones.begin(), end, [zi](const ZoneState& s) { return s.zone == zi; })) {
        continue;
      }
      if (im.compiled[zi].other_floor) continue;
      const Zone& z = im.zones[zi];
      const double depth = zone_depth(z, fix.x, fix.y, fix.z);
      if (depth <= z.tolerance_m) continue;  // nothing starts outside the inner band
      ZoneState s;
      s.zone = zi;
      im.step(fix.tag_id, s, depth, fix, last, out);
      tag.zones.push_back(s);
    }
  }
  Impl::drop_idle(tag);
  if (found == im.tags.end()) {
    if (!tag.zones.empty()) im.tags.emplace(fix.tag_id, std::move(tag));
  } else if (tag.zones.empty()) {
    im.tags.erase(found);
  }
  std::sort(out.begin(), out.end(), [](const FenceEventRecord& a, const FenceEventRecord& b) {
    if (a.zone_id != b.zone_id) return a.zone_id < b.zone_id;
    if (a.event_ns != b.event_ns) return a.event_ns < b.event_ns;
    return a.kind == FenceEventRecord::Kind::Exit && b.kind == FenceEventRecord::Kind::Entry;
  });
  return out;
}

std::vector<FenceEventRecord> FenceEngine::expire(std::int64_t now_ns) {
  std::vector<FenceEventRecord> out;
  Impl& im = *impl_;
  while (!im.due.empty() && im.due.top().due_ns <= now_ns) {
    DueExit d = im.due.top();
    im.due.pop();
    auto it = im.tags.find(d.tag_id);
    if (it == im.tags.end()) continue;
    const LastFix& last = it->second.last;
    for (ZoneState& s : it->second.zones) {
      if (s.zone != d.zone || !s.inside) continue;
      if (!d.timeout && s.leaving && s.exit_since == d.since) {
        out.push_back(im.exit_event(d.tag_id, s));
        s.inside = s.leaving = false;
      } else if (d.timeout && s.stay == d.since) {
        const std::int64_t due_ns = last.ns + im.compiled[s.zone].timeout_ns;
        if (due_ns > d.due_ns) {
          // A newer fix came: due later, in its turn (an exit delay due
          // before it goes first).
          im.due.push({due_ns, d.tag_id, d.zone, d.since, true});
        } else {
          out.push_back(im.timeout_event(d.tag_id, s, last));
          s.inside = s.leaving = false;
        }
      }
    }
    Impl::drop_idle(it->second);
    if (it->second.zones.empty()) im.tags.erase(it);
  }
  std::sort(out.begin(), out.end(), [](const FenceEventRecord& a, const FenceEventRecord& b) {
    if (a.event_ns != b.event_ns) return a.event_ns < b.event_ns;
    if (a.tag_id != b.tag_id) return a.tag_id < b.tag_id;
    return a.zone_id < b.zone_id;
  });
  return out;
}

std::vector<std::string> FenceEngine::inside(const std::string& tag_id) const {
  std::vector<std::string> ids;
  auto it = impl_->tags.find(tag_id);
  if (it == impl_->tags.end()) return ids;
  for (const ZoneState& s : it->second.zones) {
    if (s.inside) ids.push_back(impl_->zones[s.zone].id);
  }
  std::sort(ids.begin(), ids.end());
  return ids;
}

}  // namespace landmarc::hub
