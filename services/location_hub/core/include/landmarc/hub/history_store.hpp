#pragma once
// Where the hub keeps location history, fence events and run-time zones.
// Two implementations behind one interface: SQLite (embedded, the default)
// and PostgreSQL (several hubs sharing one history). Both give the same
// answers on the same stream; tests check that.

#include <cstdint>
#include <memory>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "landmarc/hub/model.hpp"

namespace landmarc::hub {

// Any failure of the store (cannot open, disk full, read-only, lost
// connection) with a message that names the database and the cause.
class StoreError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Retention {
  double max_age_s = 0.0;       // 0: keep forever
  std::uint64_t max_bytes = 0;  // 0: no size bound
};

class HistoryStore {
 public:
  virtual ~HistoryStore() = default;

  // Stores one batch in one transaction; when it returns, the batch is
  // durable (the guarantee the hub reports as "stored"; each store's
  // source says exactly what durable means for it). A location is keyed by
  // (tag_id, event_ns): a repeat, in this batch or an earlier one, is not
  // stored again (the first one wins), so re-sending a batch is harmless.
  // Records with a non-finite x, y or z or an empty tag_id are not stored
  // (callers reject them first); a non-finite accuracy is stored as -1.
  // Returns the number of locations newly stored.
  virtual std::size_t append_locations(std::span<const LocationRecord> batch) = 0;
  virtual void append_events(std::span<const FenceEventRecord> batch) = 0;

  // A tag's locations with from_ns <= event_ns <= to_ns, oldest first, at
  // most `limit` rows.
  virtual std::vector<LocationRecord> track(const std::string& tag_id, std::int64_t from_ns,
                                            std::int64_t to_ns, std::size_t limit) = 0;
  // Every tag's newest location with event_ns <= at_ns and event_ns >=
  // at_ns - max_age_ns, ordered by tag id.
  virtual std::vector<LocationRecord> at_instant(std::int64_t at_ns, std::int64_t max_age_ns) = 0;
  // A zone's events (zone_id empty: every zone's), oldest first.
  virtual std::vector<FenceEventRecord> events(const std::string& zone_id, std::int64_t from_ns,
                                               std::int64_t to_ns, std::size_t limit) = 0;

  // Zones created or changed at run time (persisted, survive a restart).
  virtual void put_zone(const Zone& zone) = 0;
  virtual bool delete_zone(const std::string& id) = 0;
  virtual std::vector<Zone> zones() = 0;

  // Drops what the retention rule no longer keeps; returns rows removed.
  virtual std::uint64_t apply_retention(const Retention& rule, std::int64_t now_ns) = 0;
  virtual std::uint64_t size_bytes() = 0;
  // "sqlite" or "postgresql".
  virtual std::string kind() const = 0;
};

// Opens (creating the schema when needed) the store named by `url`:
// "postgresql://..." or "postgres://..." for PostgreSQL, "sqlite:PATH" or
// a plain path for SQLite. Throws StoreError.
std::unique_ptr<HistoryStore> open_history_store(const std::string& url);

}  // namespace landmarc::hub
