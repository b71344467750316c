// The table of sources --source chooses from. Adding a source: its class in
// its own file with a make_*_source function, and one declaration and one
// line here.
#include "landmarc/gateway/source.hpp"

namespace landmarc::gateway {

std::unique_ptr<Source> make_sim_source(const SourceContext&);
std::unique_ptr<Source> make_replay_source(const SourceContext&);
std::unique_ptr<Source> make_tcp_source(const SourceContext&);
std::unique_ptr<Source> make_mqtt_source(const SourceContext&);
std::unique_ptr<Source> make_http_source(const SourceContext&);

namespace {
constexpr SourceKind kSources[] = {
    {"sim", "the built-in radio simulator on the site", false, make_sim_source},
    {"replay", "a readings CSV file (--readings)", false, make_replay_source},
    {"tcp", "readers over TCP: text lines and/or Protobuf frames (--listen, --listen-proto)", true,
     make_tcp_source},
    {"mqtt", "an MQTT broker (--mqtt-url, --mqtt-subscribe)", false, make_mqtt_source},
    {"http", "readers POSTing JSON (--listen; LANDMARC, Ruuvi, Minew formats)", true,
     make_http_source},
};
}  // namespace

std::span<const SourceKind> source_kinds() { return kSources; }

const SourceKind* find_source(std::string_view name) {
  for (const auto& k : kSources)
    if (k.name == name) return &k;
  return nullptr;
}

}  // namespace landmarc::gateway
