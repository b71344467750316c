#pragma once
// What the gateway counts, readable from any thread (heartbeats, /metrics).

#include <array>
#include <atomic>
#include <cstdint>
#include <string_view>

#include "landmarc/gateway/ingest.hpp"
#include "landmarc/observability/stage_metrics.hpp"

namespace landmarc::gateway {

// Why a connection was closed before it could deliver detections, or closed
// to make room for another.
enum class Refusal {
  NotAllowed,       // peer address not in --allow
  AddressLimit,     // --max-connections-per-address reached
  ConnectionLimit,  // --max-connections reached
  Unauthenticated,  // no, malformed or wrong AUTH / auth_token in time
  TlsFailed,        // TLS handshake failed or did not finish in time
  Idle,             // nothing complete received for --idle-timeout
  Evicted,          // closed so that a reader from a new address could connect
  kCount
};
// The Prometheus cause label: not_allowed, address_limit, ...
std::string_view cause_label(Refusal r);

struct GatewayCounters {
  std::atomic<std::uint64_t> detections_in{0};   // accepted from the source
  std::atomic<std::uint64_t> detections_out{0};  // published
  std::atomic<std::uint64_t> batches_out{0};
  std::atomic<std::uint64_t> rejected{0};  // every cause
  std::array<std::atomic<std::uint64_t>, static_cast<std::size_t>(Reject::kCount)> rejected_by{};
  std::atomic<std::uint64_t> write_failures{0};
  std::atomic<std::uint64_t> connections_open{0};
  std::atomic<std::uint64_t> connections_closed{0};
  std::array<std::atomic<std::uint64_t>, static_cast<std::size_t>(Refusal::kCount)> refused{};
  // Stages (landmarc_stage_*_total): decode = the replay's CSV parse and
  // event-time sort; batch = a batch's first detection to its publication;
  // publish = the DDS write, back-pressure included.
  obs::StageCounter stage_decode, stage_batch, stage_publish;

  void refuse(Refusal r) { refused[static_cast<std::size_t>(r)].fetch_add(1); }
  void reject(Reject r, std::uint64_t n = 1) {
    rejected.fetch_add(n, std::memory_order_relaxed);
    rejected_by[static_cast<std::size_t>(r)].fetch_add(n, std::memory_order_relaxed);
  }
  std::uint64_t rejected_for(Reject r) const {
    return rejected_by[static_cast<std::size_t>(r)].load(std::memory_order_relaxed);
  }
};

}  // namespace landmarc::gateway
