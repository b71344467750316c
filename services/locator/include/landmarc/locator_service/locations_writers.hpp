#pragma once
// The writers of one locator on landmarc/locations. A big site's tags are
// split over several DataWriters of the same ownership strength, each tag
// always on the same one: Fast DDS 2.9 keeps a writer's history in one
// vector, and a write that replaces a tag's previous estimate (KEEP_LAST 1)
// searches and shifts it, as each matched reader's list of unacknowledged
// changes shifts too, so a write costs time in proportion to the writer's
// tags. Subscribers see the same samples: ownership is per tag, and a tag
// has one writer in each locator.

#include <fastdds/rtps/common/Time_t.h>
#include <fastdds/dds/common/InstanceHandle.hpp>

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "landmarc.h"
#include "landmarc/dds/node.hpp"
#include "landmarc/locator_service/failover_ledger.hpp"

namespace landmarc::locator_service {

// A writer's instance handle (its GUID) as the failover ledger keys writers.
failover::WriterKey writer_key(const eprosima::fastdds::dds::InstanceHandle_t& handle);

class LocationsWriters {
 public:
  // Tags per writer when the count is chosen from the site.
  static constexpr std::size_t kTagsPerWriter = 12'500;
  static constexpr int kMaxWriters = 16;
  // Writers for `tags` tags: `requested` if positive, else one per
  // kTagsPerWriter (at least 1, at most kMaxWriters).
  static int count_for(std::size_t tags, int requested);

  // Like dds::Writer, a view: the node's participant owns the writers and
  // deletes them with itself; drop() deletes them sooner.
  LocationsWriters() = default;
  LocationsWriters(const LocationsWriters&) = delete;
  LocationsWriters& operator=(const LocationsWriters&) = delete;

  // The partition of a shard's writers ("landmarc-shard-i-of-N"). They are
  // in the default partition too, which every subscriber that names none is
  // in; a locator's own reader of landmarc/locations (the failover ledger's)
  // names only its shard's, so shards do not acknowledge each other's
  // estimates, which only the shard's own locators can use.
  static std::string shard_partition(std::uint32_t index, std::uint32_t count);

  // `count` writers of ownership strength `strength` in `partition` (and
  // the default one); throws dds::DdsError.
  void create(dds::Node& node, int strength, int count, const std::string& partition);
  // Deletes them (nothing when there are none). False if Fast DDS refused one.
  bool drop();
  bool exists() const { return !writers_.empty(); }
  std::size_t size() const { return writers_.size(); }

  // On the writer of the estimate's tag (the same one for the writers'
  // lifetime, and independent of the shard's own hash).
  bool write(const LocationEstimate& estimate);
  // Which writer a tag goes to among `count`.
  static std::size_t writer_of(std::string_view tag_id, std::size_t count);
  // Subscribers matched by every writer (0 without writers).
  int matched() const;
  // Every writer's subscribers acknowledged all it wrote, within one
  // deadline `max_wait` from now.
  bool wait_for_acknowledgments(const eprosima::fastrtps::Duration_t& max_wait);
  bool assert_liveliness();
  // The writers' instance handles as the failover ledger keys them.
  std::vector<failover::WriterKey> keys() const;

 private:
  std::vector<dds::Writer<LocationEstimate>> writers_;
};

}  // namespace landmarc::locator_service
