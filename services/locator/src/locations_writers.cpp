#include "landmarc/locator_service/locations_writers.hpp"

#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/publisher/qos/DataWriterQos.hpp>

#include <algorithm>
#include <chrono>
#include <cstring>

#include <fmt/format.h>

#include "landmarc/dds/topics.hpp"
#include "landmarc/locator_service/locator_service.hpp"
#include "landmarcPubSubTypes.h"

namespace landmarc::locator_service {

namespace fdds = eprosima::fastdds::dds;
using eprosima::fastrtps::types::ReturnCode_t;

failover::WriterKey writer_key(const fdds::InstanceHandle_t& handle) {
  failover::WriterKey key{};
  const eprosima::fastrtps::rtps::octet* bytes = handle.value;
  std::memcpy(key.data(), bytes, key.size());
  return key;
}

int LocationsWriters::count_for(std::size_t tags, int requested) {
  if (requested > 0) return std::min(requested, kMaxWriters);
  const std::size_t n = (tags + kTagsPerWriter - 1) / kTagsPerWriter;
  return static_cast<int>(std::clamp<std::size_t>(n, 1, kMaxWriters));
}

std::size_t LocationsWriters::writer_of(std::string_view tag_id, std::size_t count) {
  if (count <= 1) return 0;
  // The high bits of an odd multiple: spread evenly even among the tags of
  // one shard, whose shard_hash agree modulo the shard count.
  const std::uint64_t mixed = shard_hash(tag_id) * 0x9e3779b97f4a7c15ull;
  return static_cast<std::size_t>((mixed >> 32) % count);
}

std::string LocationsWriters::shard_partition(std::uint32_t index, std::uint32_t count) {
  return fmt::format("landmarc-shard-{}-of-{}", index, count);
}

void LocationsWriters::create(dds::Node& node, int strength, int count,
                              const std::string& partition) {
  drop();
  // All or none: a writer made before a failure is deleted again, so none
  // publishes without being known as this locator's own.
  try {
    for (int i = 0; i < std::max(count, 1); ++i)
      writers_.push_back(node.writer<LocationEstimatePubSubType>(
          dds::kLocations, [strength, &partition](fdds::DataWriterQos& q) {
            q.ownership_strength().value = static_cast<std::uint32_t>(strength);
            // Fast DDS 2.9's per-endpoint partitions, ';'-separated: the empty
            // name first is the default partition.
            q.properties().properties().emplace_back("partitions", ";" + partition);
          }));
  } catch (...) {
    drop();
    throw;
  }
}

bool LocationsWriters::drop() {
  bool ok = true;
  for (auto& w : writers_) {
    auto* writer = w.get();
    // Fast DDS 2.9 hands out a writer's publisher only as const; deleting
    // the writer through it is what the publisher is for.
    if (const_cast<fdds::Publisher*>(writer->get_publisher())->delete_datawriter(writer) !=
        ReturnCode_t::RETCODE_OK)
      ok = false;
  }
  writers_.clear();
  return ok;
}

bool LocationsWriters::write(const LocationEstimate& estimate) {
  if (writers_.empty()) return false;
  const auto& id = estimate.tag_id();
  return writers_[writer_of(std::string_view(id.c_str(), id.size()), writers_.size())].write(
      estimate);
}

int LocationsWriters::matched() const {
  if (writers_.empty()) return 0;
  int least = writers_.front().matched();
  for (const auto& w : writers_) least = std::min(least, w.matched());
  return least;
}

bool LocationsWriters::wait_for_acknowledgments(const eprosima::fastrtps::Duration_t& max_wait) {
  using Clock = std::chrono::steady_clock;
  const auto deadline = Clock::now() + std::chrono::seconds(max_wait.seconds) +
                        std::chrono::nanoseconds(max_wait.nanosec);
  bool all = true;
  for (auto& w : writers_) {
    const auto left = std::max(Clock::duration::zero(), deadline - Clock::now());
    const auto ns = std::chrono::duration_cast<std::chrono::nanoseconds>(left).count();
    const eprosima::fastrtps::Duration_t wait(static_cast<std::int32_t>(ns / 1'000'000'000),
                                              static_cast<std::uint32_t>(ns % 1'000'000'000));
    if (w.get()->wait_for_acknowledgments(wait) != ReturnCode_t::RETCODE_OK) all = false;
  }
  return all;
}

bool LocationsWriters::assert_liveliness() {
  bool all = true;
  for (auto& w : writers_)
    if (w.get()->assert_liveliness() != ReturnCode_t::RETCODE_OK) all = false;
  return all;
}

std::vector<failover::WriterKey> LocationsWriters::keys() const {
  std::vector<failover::WriterKey> out;
  for (const auto& w : writers_) out.push_back(writer_key(w.get()->get_instance_handle()));
  return out;
}

}  // namespace landmarc::locator_service
