#pragma once
// What the hub knows, shared by its worker (which stores batches and runs the
// fence engine) and its HTTP thread (which reads and changes zones): the
// history store, the fence engine, every tag's newest location and the
// accuracy figures. Every member function is safe from any thread.

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "landmarc/hub/fences.hpp"
#include "landmarc/hub/history_store.hpp"
#include "landmarc/hub/model.hpp"

namespace landmarc::hub {

class HubState {
 public:
  // `site_zones` replace any stored zone of the same id (the site file is
  // their source); zones created over the API come from the store. Throws
  // StoreError, or std::invalid_argument naming a bad site zone.
  // `floor`: the floor of every location this hub serves (--floor).
  HubState(std::unique_ptr<HistoryStore> store, const std::vector<Zone>& site_zones, int floor,
           std::vector<std::string> known_tags);

  // Worker: stores `batch` in one transaction (durable when this returns),
  // then runs the fence engine over it and stores the events it decides.
  // Throws StoreError; the batch may then be offered again.
  std::vector<FenceEventRecord> store_batch(const std::vector<LocationRecord>& batch);
  // Exits due without a new fix; stored before they are returned.
  std::vector<FenceEventRecord> expire(std::int64_t now_ns);

  // Accuracy in metres of a scope ("all" or a tag id); a tag without its
  // own figure gets the "all" one.
  void set_accuracy(const std::string& scope, double metres);
  double accuracy_for(const std::string& tag) const;

  std::vector<std::string> tags() const;  // the site's and every tag seen, sorted
  bool known_tag(const std::string& tag) const;
  std::optional<LocationRecord> latest(const std::string& tag) const;
  std::vector<LocationRecord> latest_all() const;

  std::vector<LocationRecord> track(const std::string& tag, std::int64_t from_ns,
                                    std::int64_t to_ns, std::size_t limit);
  std::vector<LocationRecord> at_instant(std::int64_t at_ns, std::int64_t max_age_ns);
  std::vector<FenceEventRecord> events(const std::string& zone, std::int64_t from_ns,
                                       std::int64_t to_ns, std::size_t limit);

  std::vector<Zone> zones() const;
  std::optional<Zone> zone(const std::string& id) const;
  // Validates (the reason when not valid, nothing stored), persists and
  // applies a zone; `created` says whether the id was new. Throws StoreError.
  std::string put_zone(Zone zone, bool& created);
  bool delete_zone(const std::string& id);
  std::vector<std::string> inside(const std::string& tag) const;

  std::uint64_t apply_retention(const Retention& rule, std::int64_t now_ns);
  std::string store_kind() const { return kind_; }
  std::uint64_t store_bytes();

 private:
  void apply_zones_locked();

  mutable std::mutex store_mutex_;  // store_ and engine_
  std::unique_ptr<HistoryStore> store_;
  FenceEngine engine_;
  std::map<std::string, Zone> zones_;
  std::string kind_;

  mutable std::mutex latest_mutex_;  // the rest
  std::map<std::string, LocationRecord> latest_;
  std::map<std::string, bool> known_;
  std::map<std::string, double> accuracy_;
};

}  // namespace landmarc::hub
