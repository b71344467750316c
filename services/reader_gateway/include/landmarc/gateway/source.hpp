#pragma once
// The gateway's extension point: where detections come from. A source is
// one class in its own file (src/*_source.cpp) and one line in the table in
// src/sources.cpp; the batcher, the counters, the live-ingest checks, the
// access rules and the metrics are the gateway's and shared by all.

#include <memory>
#include <span>
#include <string_view>
#include <vector>

#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/gateway/counters.hpp"
#include "landmarc/gateway/live_ingest.hpp"
#include "landmarc/site.hpp"
#include "landmarc_internalPubSubTypes.h"

namespace landmarc::gateway {

struct GatewayOptions;
class Batcher;

// What the gateway offers a running source.
class SourceHost {
 public:
  virtual ~SourceHost() = default;
  // Batches detections onto landmarc/internal/readings.
  virtual Batcher& batcher() = 0;
  virtual dds::Writer<bus::TruthPosition>& truth_writer() = 0;
  // Publishes the gateway's heartbeat when one is due (or now with `force`).
  virtual void heartbeat(bool force = false) = 0;
  // Replay and sim: until --wait-readers subscribers are matched.
  virtual void wait_for_subscriber(dds::StopSource& stop) = 0;
  // Flushes, announces the end of the stream and waits for acknowledgment.
  virtual void finish_stream() = 0;
  // Flushes and gives reliable delivery a moment (a live source stopping).
  virtual void drain() = 0;
};

class Source {
 public:
  virtual ~Source() = default;
  // Runs until the source ends or `stop` is requested; the exit code.
  virtual int run(SourceHost& host, dds::StopSource& stop) = 0;
  // Bound TCP ports, once listening (tests using port 0).
  virtual std::vector<int> ports() const { return {}; }
};

// What a source is made from. Construction validates the source's options
// and opens what it listens on, before any DDS entity exists, so a bad
// configuration fails fast (dds::ConfigError, exit 2).
struct SourceContext {
  const GatewayOptions& options;
  const Site& site;
  GatewayCounters& counters;
  LiveIngest& ingest;  // live sources: range and clock checks, reject logging
  double speed;        // replay and sim: factor of real time, 0 = as fast as possible
};

struct SourceKind {
  std::string_view name;     // the --source value
  std::string_view summary;  // for --help
  bool network;              // --allow, --tokens and --tls-* apply
  std::unique_ptr<Source> (*make)(const SourceContext&);
};

std::span<const SourceKind> source_kinds();
const SourceKind* find_source(std::string_view name);

}  // namespace landmarc::gateway
