#pragma once
// What both history stores share: the zone encoding, batch de-duplication
// and the factory's URL parsing.

#include <memory>
#include <span>
#include <string>
#include <vector>

#include "landmarc/hub/history_store.hpp"

namespace landmarc::hub::detail {

// Zones are stored as one JSON document each (their shape varies).
std::string zone_to_json(const Zone& zone);
Zone zone_from_json(const std::string& text);  // throws StoreError on a damaged row

// The records of a batch a store writes, in batch order: the first of each
// (tag_id, event_ns) within the batch, with finite coordinates and a tag id.
std::vector<std::size_t> storable_locations(std::span<const LocationRecord> batch);

// The accuracy as stored: -1 (unknown) when it is not a finite number.
inline double stored_accuracy(double a) { return a == a && a - a == 0.0 ? a : -1.0; }

// The oldest event time the age rule keeps (INT64_MIN: keep everything).
std::int64_t retention_cutoff(const Retention& rule, std::int64_t now_ns);
// The oldest event time at_instant() looks at.
std::int64_t instant_from(std::int64_t at_ns, std::int64_t max_age_ns);

// The URL with any password replaced by "***", for messages.
std::string redact_url(const std::string& url);

std::unique_ptr<HistoryStore> open_sqlite_store(const std::string& path);
std::unique_ptr<HistoryStore> open_postgres_store(const std::string& url);

}  // namespace landmarc::hub::detail
