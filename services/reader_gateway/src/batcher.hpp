#pragma once
// Collects detections into ReadingBatch samples and writes them on
// landmarc/internal/readings.

#include <chrono>
#include <cstdint>
#include <string>

#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/gateway/counters.hpp"
#include "landmarc/gateway/live_ingest.hpp"
#include "landmarc/site.hpp"
#include "landmarc_internalPubSubTypes.h"

namespace landmarc::gateway {

class Batcher final : public DetectionSink {
 public:
  using Clock = std::chrono::steady_clock;
  Batcher(dds::Node& node, const std::string& gateway_id, GatewayCounters& counters,
          std::size_t batch_size, double flush_ms, const Site& site);

  dds::Writer<bus::ReadingBatch>& writer() { return writer_; }

  // With `stop`, a full batch is retried on back-pressure until it is
  // written or the service stops (zero loss); without, see flush().
  void add(std::uint32_t reader, std::string_view tag, double value, double time_s,
           dds::StopSource* stop);
  // Live sources: never blocks the source on a slow subscriber.
  void add(std::uint32_t reader, std::string_view tag, double value, double time_s) override {
    add(reader, tag, value, time_s, nullptr);
  }
  // Publishes a partial batch whose first detection waited long enough.
  void maybe_flush(dds::StopSource* stop);
  Clock::duration time_to_flush() const;
  // With `stop`, retries a write that timed out on back-pressure until it
  // succeeds or the service stops; without, a timeout drops the batch and
  // counts it.
  bool flush(dds::StopSource* stop, bool end_of_stream = false);

 private:
  dds::Writer<bus::ReadingBatch> writer_;
  GatewayCounters& counters_;
  const Site& site_;
  std::size_t batch_size_;
  Clock::duration flush_after_;
  bus::ReadingBatch batch_;
  Clock::time_point first_at_;
  std::uint64_t sequence_ = 0;
};

}  // namespace landmarc::gateway
