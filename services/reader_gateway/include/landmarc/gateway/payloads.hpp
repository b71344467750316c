#pragma once
// JSON payloads of BLE and RFID hardware, as MQTT messages or HTTP bodies,
// decoded into detections. Pure functions: no network, no clock (the
// receive time is passed in), so every format has deterministic tests and a
// fuzz target.
//
//   espresense  topic .../<device_id>/<node_id>, body {"rssi": -71, ...}:
//               reader = node id, tag = device id, value = rssi, time = receive
//   ruuvi       topic .../<gateway_mac>/<tag_mac>, body {"rssi": -62,
//               "ts": "1700000000", ...}: reader = gateway MAC, tag = tag MAC,
//               time = ts when present; over HTTP the gateway's batch
//               {"data": {"gw_mac": G, "timestamp": T, "tags": {MAC: {"rssi",
//               "timestamp"}}}}
//   minew       an array of {"mac", "rssi", "timestamp"} (HTTP; the reader is
//               the gateway named in the request)
//   landmarc    {"reader_id", "tag_id", "value", "time_s"?} or an array of
//               them: the format to use when event time must be exact

#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <unordered_set>
#include <utility>
#include <vector>

#include "landmarc/gateway/ingest.hpp"
#include "landmarc/site.hpp"

namespace landmarc::gateway {

enum class PayloadFormat { Espresense, Ruuvi, Minew, Landmarc };
std::optional<PayloadFormat> parse_payload_format(std::string_view name);
std::string_view to_string(PayloadFormat f);

// External ids (MACs, node names) to the site's reader and tag ids, from a
// file of `external_id,site_id` lines (# comments, blank lines). An id that
// is not mapped is used as it is only when the site has it; anything else is
// counted as unknown_reader / unknown_tag, never used.
class IdMap {
 public:
  IdMap() = default;
  // Throws dds::ConfigError naming file:line (a line without a comma, an
  // empty id, an external id twice).
  static IdMap load(const std::string& path);
  void add(std::string external, std::string site_id);
  std::string_view map(std::string_view external) const;
  std::size_t size() const { return ids_.size(); }
  // The site's reference and tracking tags, which need no mapping.
  void learn_site(const Site& site);
  bool known_tag(std::string_view site_id) const;

 private:
  struct Hash {
    using is_transparent = void;
    std::size_t operator()(std::string_view s) const { return std::hash<std::string_view>{}(s); }
  };
  std::unordered_map<std::string, std::string, Hash, std::equal_to<>> ids_;
  std::unordered_set<std::string, Hash, std::equal_to<>> site_tags_;
};

struct DecodeResult {
  std::vector<RawDetection> detections;
  // Per rejected detection (or the whole payload): the reason and, for
  // unknown ids, the id.
  std::vector<std::pair<Reject, std::string>> rejects;
};

// Decodes one payload. `topic` is the MQTT topic (empty over HTTP);
// `default_reader` names the reader for formats whose body does not (minew).
void decode_payload(PayloadFormat format, std::string_view topic, std::string_view payload,
                    std::string_view default_reader, const Site& site, const IdMap& ids,
                    double receive_s, DecodeResult& out);

}  // namespace landmarc::gateway
