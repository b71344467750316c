#pragma once
// Names of every DDS topic and QoS profile the services use. The QoS itself
// lives in deploy/qos/landmarc_qos.xml under these profile names.

#include <algorithm>
#include <cstddef>
#include <string_view>

namespace landmarc::dds {

struct TopicSpec {
  std::string_view topic;
  std::string_view writer_profile;
  std::string_view reader_profile;
  // Most samples one take() of a reader returns (Reader::drain). Per-tag
  // topics take many at a time; a topic whose sample is already a batch of
  // thousands takes one, because each sample a take() lends stays allocated
  // in the reader's pool at the largest size it has held (256 readings
  // batches were 23 MB of the monitor's peak on the warehouse).
  int samples_per_take = 256;

  // The same topic read with another reader profile (the monitor's own QoS).
  constexpr TopicSpec with_reader_profile(std::string_view profile) const {
    TopicSpec spec = *this;
    spec.reader_profile = profile;
    return spec;
  }
};

// Public (CONTRACT section 8).
inline constexpr TopicSpec kLocations{"landmarc/locations", "locations_writer", "locations_reader"};
inline constexpr TopicSpec kAccuracy{"landmarc/accuracy", "accuracy_writer", "accuracy_reader"};
// Alarms of the accuracy monitor (idl/landmarc_alarms.idl): the same QoS as
// the accuracy reports, latest state per (kind, subject).
inline constexpr TopicSpec kAlarms{"landmarc/alarms", "accuracy_writer", "accuracy_reader"};
// Zone entries and exits of the location hub (docs/hub.md).
inline constexpr TopicSpec kFenceEvents{"landmarc/fence_events", "fence_events_writer",
                                        "fence_events_reader"};

// The project's own.
inline constexpr TopicSpec kReadings{"landmarc/internal/readings", "readings_writer",
                                     "readings_reader", 1};
inline constexpr TopicSpec kCalibration{"landmarc/internal/calibration", "calibration_writer",
                                        "calibration_reader", 1};
inline constexpr TopicSpec kSignals{"landmarc/internal/signals", "signals_writer", "signals_reader",
                                    1};
inline constexpr TopicSpec kTruth{"landmarc/internal/truth", "truth_writer", "truth_reader"};
inline constexpr TopicSpec kHandover{"landmarc/internal/handover", "handover_writer",
                                     "handover_reader"};
inline constexpr TopicSpec kHealth{"landmarc/internal/health", "health_writer", "health_reader"};

// Calibration snapshots kept, by memory: the aggregator's writer (for late
// locators and the burst of windows a resumed aggregator sends) and each
// locator (for the windows still queued) keep at most kCalibrationEpochs of
// them, and fewer where they would pass kCalibrationHistoryBytes. A paper
// testbed's snapshot is 500 bytes, the warehouse's 5.4 MB: 64 of those
// would hold 350 MB in the aggregator and 520 MB in the locator.
inline constexpr std::size_t kCalibrationEpochs = 64;
inline constexpr std::size_t kCalibrationHistoryBytes = std::size_t{64} << 20;
// History depth for snapshots of `snapshot_bytes` each (at least 2: the
// newest and the one a window in flight may still name).
constexpr int calibration_history_depth(std::size_t snapshot_bytes) {
  const std::size_t fit = kCalibrationHistoryBytes / std::max<std::size_t>(snapshot_bytes, 1);
  return static_cast<int>(std::clamp<std::size_t>(fit, 2, kCalibrationEpochs));
}

inline constexpr std::string_view kParticipantProfile = "landmarc_participant";
inline constexpr std::string_view kParticipantProfileUdp = "landmarc_participant_udp";

// --transport of landmarc-locator unless told otherwise: locators are the
// processes that get killed, replaced and restarted, and Fast DDS 2.9 peers
// keep writing into a killed participant's shared-memory port, so a successor
// that reopens it hears nothing (docs/services.md, "Restarts and shared
// memory"). The monitor defaults to udp too (below); every other service to shm.
inline constexpr const char* kLocatorTransport = "udp";
// --transport of landmarc-monitor unless told otherwise: a subscriber on
// shared memory maps every writing participant's segment (8 MiB each with
// the profiles' 4 MiB socket buffers) and touches all of it over time; over
// UDP loopback the monitor's peak RSS on the warehouse replay fell from
// 156-160 to 134-135 MB at the same end-to-end rate (README, Memory).
inline constexpr const char* kMonitorTransport = "udp";

}  // namespace landmarc::dds
