// libFuzzer target: the MQTT/HTTP JSON payload decoders. The first byte
// picks the format, the bytes up to the first newline are the topic, the
// rest is the payload.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "landmarc/gateway/payloads.hpp"

namespace {

const landmarc::Site& site() {
  static const landmarc::Site s = [] {
    landmarc::Site x;
    x.name = "fuzz";
    x.signal = landmarc::SignalKind::RssiDbm;
    x.readers = {{"R1", std::nullopt}, {"R2", std::nullopt}};
    x.reference_tags = {{"REF1", landmarc::Vec3(0, 0, 0), {}, 0}};
    x.index();
    return x;
  }();
  return s;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using landmarc::gateway::PayloadFormat;
  if (size == 0) return 0;
  static const landmarc::gateway::IdMap ids = [] {
    landmarc::gateway::IdMap m;
    m.add("kitchen", "R1");
    m.add("AA:BB:CC:DD:EE:FF", "R2");
    m.learn_site(site());
    return m;
  }();
  const auto format = static_cast<PayloadFormat>(data[0] % 4);
  std::string_view rest(reinterpret_cast<const char*>(data + 1), size - 1);
  const auto nl = rest.find('\n');
  const auto topic = nl == rest.npos ? std::string_view{} : rest.substr(0, nl);
  const auto payload = nl == rest.npos ? rest : rest.substr(nl + 1);
  landmarc::gateway::DecodeResult out;
  landmarc::gateway::decode_payload(format, topic, payload, "kitchen", site(), ids, 1000.0, out);
  return 0;
}
