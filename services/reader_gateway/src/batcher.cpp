#include "batcher.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>

namespace landmarc::gateway {

Batcher::Batcher(dds::Node& node, const std::string& gateway_id, GatewayCounters& counters,
                 std::size_t batch_size, double flush_ms, const Site& site)
    : writer_(node.writer<bus::ReadingBatchPubSubType>(dds::kReadings)),
      counters_(counters),
      site_(site),
      batch_size_(batch_size),
      flush_after_(std::chrono::microseconds(static_cast<std::int64_t>(flush_ms * 1000))) {
  batch_.gateway_id(gateway_id);
  batch_.detections().reserve(batch_size_);
}

void Batcher::add(std::uint32_t reader, std::string_view tag, double value, double time_s,
                  dds::StopSource* stop) {
  auto& ds = batch_.detections();
  if (ds.empty()) {
    first_at_ = Clock::now();
    batch_.ingest_ns(dds::monotonic_ns());
  }
  ds.emplace_back();
  auto& d = ds.back();
  const auto& rid = site_.readers[reader].id;
  d.reader_id().assign(rid.data(), rid.size());
  d.tag_id().assign(tag.data(), tag.size());
  d.value(value);
  d.time_s(time_s);
  counters_.detections_in.fetch_add(1, std::memory_order_relaxed);
  if (ds.size() >= batch_size_) flush(stop);
}

void Batcher::maybe_flush(dds::StopSource* stop) {
  if (!batch_.detections().empty() && Clock::now() - first_at_ >= flush_after_) flush(stop);
}

Batcher::Clock::duration Batcher::time_to_flush() const {
  if (batch_.detections().empty()) return flush_after_;
  return std::max(Clock::duration::zero(), first_at_ + flush_after_ - Clock::now());
}

bool Batcher::flush(dds::StopSource* stop, bool end_of_stream) {
  if (batch_.detections().empty() && !end_of_stream) return true;
  batch_.sequence_number(++sequence_);
  batch_.end_of_stream(end_of_stream);
  const auto n = batch_.detections().size();
  const auto publish_from = Clock::now();
  if (n) counters_.stage_batch.add(publish_from - first_at_, n);
  if (batch_.detections().empty()) batch_.ingest_ns(dds::monotonic_ns());
  obs::StageTimer publishing(counters_.stage_publish, n);
  bool ok = writer_.write(batch_);
  while (!ok && stop && !stop->stop_requested()) {
    counters_.write_failures.fetch_add(1, std::memory_order_relaxed);
    ok = writer_.write(batch_);
  }
  if (ok) {
    counters_.detections_out.fetch_add(n, std::memory_order_relaxed);
    counters_.batches_out.fetch_add(1, std::memory_order_relaxed);
  } else {
    counters_.write_failures.fetch_add(1, std::memory_order_relaxed);
    spdlog::warn("batch {} of {} detections not published (readers not keeping up)", sequence_, n);
  }
  batch_.detections().clear();
  return ok;
}

}  // namespace landmarc::gateway
