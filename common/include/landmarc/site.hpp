#pragma once
// Site model: readers, reference tags and tracking tags of one deployment,
// loaded from the JSON site file (CONTRACT section 1) and validated.

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "simulation.pb.h"

namespace landmarc {

using Vec3 = Eigen::Vector3d;

enum class SignalKind { RssiDbm, PowerLevel };

std::string_view to_string(SignalKind kind);

// Largest k accepted: the public LocationEstimate carries at most 32 neighbours.
inline constexpr int kMaxK = 32;

struct ReaderInfo {
  std::string id;
  std::optional<Vec3> position;
};

struct TagInfo {
  std::string id;
  std::optional<Vec3> position;  // known position (reference) or ground truth (tracking)
  std::vector<Vec3> path;        // waypoints of a moving tracking tag (simulator)
  double speed_mps = 0.0;
};

// A zone of the location hub (docs/hub.md): polygon or circle, site frame.
struct ZoneInfo {
  std::string id;
  std::string name;
  std::vector<Vec3> polygon;   // >= 3 vertices (z unused), or empty for a circle
  std::optional<Vec3> center;  // a circle, with radius_m
  double radius_m = 0.0;
  std::optional<double> z_min, z_max;
  std::optional<int> floor;
  double tolerance_m = 0.0;
  double exit_delay_s = 0.0;
  double min_dwell_s = 0.0;
  double timeout_s = 0.0;
};

// A site file could not be used. what() is one line naming the file and field.
class SiteError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Site {
  std::string name;
  std::string comment;
  SignalKind signal = SignalKind::RssiDbm;
  std::vector<ReaderInfo> readers;
  std::vector<TagInfo> reference_tags;  // site order = tie-break order
  std::vector<TagInfo> tracking_tags;
  int k = 4;
  double missing_value = -110.0;
  std::string algorithm = "landmarc";  // locator.algorithm: a registered algorithm name
  config::Simulation simulation;       // project-specific radio model parameters
  std::vector<ZoneInfo> zones;         // the location hub's zones (site file "zones")

  std::size_t reader_count() const { return readers.size(); }
  std::optional<std::uint32_t> reader_index(std::string_view id) const;
  std::optional<std::uint32_t> reference_index(std::string_view id) const;
  std::optional<std::uint32_t> tracking_index(std::string_view id) const;

  // Rebuilds the id lookups; called by the loaders, and by code that builds a
  // Site by hand.
  void index();

 private:
  struct Hash {
    using is_transparent = void;
    std::size_t operator()(std::string_view s) const { return std::hash<std::string_view>{}(s); }
  };
  using Lookup = std::unordered_map<std::string, std::uint32_t, Hash, std::equal_to<>>;
  Lookup reader_lookup_, reference_lookup_, tracking_lookup_;
};

// Parses and validates a site; `source` names the input in error messages.
// How tag lists are read: Scanned reads lists of plain elements with a
// scanner of its own (the fast way, same sites and errors); Protobuf leaves
// the whole file to protobuf's JSON parser (to compare the two).
enum class TagListReading { Scanned, Protobuf };
Site parse_site(std::string_view json, std::string_view source,
                TagListReading reading = TagListReading::Scanned);
Site load_site(const std::filesystem::path& path);

}  // namespace landmarc
