#include "landmarc/hub_service/hub_state.hpp"

#include <fmt/format.h>

#include "landmarc/hub_service/omlox.hpp"

#include <chrono>
#include <stdexcept>

namespace landmarc::hub {

HubState::HubState(std::unique_ptr<HistoryStore> store, const std::vector<Zone>& site_zones,
                   int floor, std::vector<std::string> known_tags)
    : store_(std::move(store)), engine_(floor), kind_(store_->kind()) {
  for (auto& z : store_->zones()) zones_[z.id] = z;
  for (std::size_t i = 0; i < site_zones.size(); ++i) {
    Zone z = site_zones[i];
    if (auto why = validate_zone(z); !why.empty())
      throw std::invalid_argument(fmt::format("zones[{}] ('{}'): {}", i, z.id, why));
    auto old = zones_.find(z.id);
    z.revision = old == zones_.end() ? 1 : old->second.revision;
    // An unchanged site zone keeps its revision, and with it the tags'
    // membership; a changed one is a new revision.
    if (old != zones_.end() && fence_json(old->second) != fence_json(z))
      z.revision = old->second.revision + 1;
    store_->put_zone(z);
    zones_[z.id] = z;
  }
  apply_zones_locked();
  for (auto& t : known_tags) known_[std::move(t)] = true;
  // Every tag's newest stored location, so a restart answers at once and
  // does not store again what DDS delivers a second time.
  constexpr std::int64_t kDay = 86'400'000'000'000;
  const auto now = std::chrono::duration_cast<std::chrono::nanoseconds>(
                       std::chrono::system_clock::now().time_since_epoch())
                       .count();
  for (auto& r : store_->at_instant(now + 365 * kDay, 3650 * kDay)) {
    known_[r.tag_id] = true;
    latest_[r.tag_id] = std::move(r);
  }
}

void HubState::apply_zones_locked() {
  std::vector<Zone> all;
  all.reserve(zones_.size());
  for (const auto& [id, z] : zones_) all.push_back(z);
  engine_.set_zones(std::move(all));
}

std::vector<FenceEventRecord> HubState::store_batch(const std::vector<LocationRecord>& batch) {
  std::vector<FenceEventRecord> events;
  {
    std::lock_guard lock(store_mutex_);
    store_->append_locations(batch);
    for (const auto& r : batch) {
      auto e = engine_.update(r);
      events.insert(events.end(), e.begin(), e.end());
    }
    if (!events.empty()) store_->append_events(events);
  }
  std::lock_guard lock(latest_mutex_);
  for (const auto& r : batch) {
    auto& newest = latest_[r.tag_id];
    if (r.event_ns >= newest.event_ns) newest = r;
    known_[r.tag_id] = true;
  }
  return events;
}

std::vector<FenceEventRecord> HubState::expire(std::int64_t now_ns) {
  std::lock_guard lock(store_mutex_);
  auto events = engine_.expire(now_ns);
  if (!events.empty()) store_->append_events(events);
  return events;
}

void HubState::set_accuracy(const std::string& scope, double metres) {
  std::lock_guard lock(latest_mutex_);
  accuracy_[scope] = metres;
}

double HubState::accuracy_for(const std::string& tag) const {
  std::lock_guard lock(latest_mutex_);
  if (auto it = accuracy_.find(tag); it != accuracy_.end()) return it->second;
  if (auto it = accuracy_.find("all"); it != accuracy_.end()) return it->second;
  return -1.0;
}

std::vector<std::string> HubState::tags() const {
  std::lock_guard lock(latest_mutex_);
  std::vector<std::string> out;
  for (const auto& [tag, _] : known_) out.push_back(tag);
  return out;
}

bool HubState::known_tag(const std::string& tag) const {
  std::lock_guard lock(latest_mutex_);
  return known_.count(tag) > 0;
}

std::optional<LocationRecord> HubState::latest(const std::string& tag) const {
  std::lock_guard lock(latest_mutex_);
  auto it = latest_.find(tag);
  if (it == latest_.end()) return std::nullopt;
  return it->second;
}

std::vector<LocationRecord> HubState::latest_all() const {
  std::lock_guard lock(latest_mutex_);
  std::vector<LocationRecord> out;
  for (const auto& [_, r] : latest_) out.push_back(r);
  return out;
}

std::vector<LocationRecord> HubState::track(const std::string& tag, std::int64_t from_ns,
                                            std::int64_t to_ns, std::size_t limit) {
  std::lock_guard lock(store_mutex_);
  return store_->track(tag, from_ns, to_ns, limit);
}

std::vector<LocationRecord> HubState::at_instant(std::int64_t at_ns, std::int64_t max_age_ns) {
  std::lock_guard lock(store_mutex_);
  return store_->at_instant(at_ns, max_age_ns);
}

std::vector<FenceEventRecord> HubState::events(const std::string& zone, std::int64_t from_ns,
                                               std::int64_t to_ns, std::size_t limit) {
  std::lock_guard lock(store_mutex_);
  return store_->events(zone, from_ns, to_ns, limit);
}

std::vector<Zone> HubState::zones() const {
  std::lock_guard lock(store_mutex_);
  std::vector<Zone> out;
  for (const auto& [_, z] : zones_) out.push_back(z);
  return out;
}

std::optional<Zone> HubState::zone(const std::string& id) const {
  std::lock_guard lock(store_mutex_);
  auto it = zones_.find(id);
  if (it == zones_.end()) return std::nullopt;
  return it->second;
}

std::string HubState::put_zone(Zone zone, bool& created) {
  if (auto why = validate_zone(zone); !why.empty()) return why;
  std::lock_guard lock(store_mutex_);
  auto old = zones_.find(zone.id);
  created = old == zones_.end();
  zone.revision = created ? 1 : old->second.revision + 1;
  store_->put_zone(zone);
  zones_[zone.id] = zone;
  apply_zones_locked();
  return {};
}

bool HubState::delete_zone(const std::string& id) {
  std::lock_guard lock(store_mutex_);
  if (!zones_.count(id)) return false;
  store_->delete_zone(id);
  zones_.erase(id);
  apply_zones_locked();
  return true;
}

std::vector<std::string> HubState::inside(const std::string& tag) const {
  std::lock_guard lock(store_mutex_);
  return engine_.inside(tag);
}

std::uint64_t HubState::apply_retention(const Retention& rule, std::int64_t now_ns) {
  std::lock_guard lock(store_mutex_);
  return store_->apply_retention(rule, now_ns);
}

std::uint64_t HubState::store_bytes() {
  std::lock_guard lock(store_mutex_);
  return store_->size_bytes();
}

}  // namespace landmarc::hub
