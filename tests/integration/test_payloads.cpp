// The MQTT/HTTP payload formats, decoded without a network: each format,
// the id map, and each kind of bad payload with its cause.

#include <gtest/gtest.h>

#include <cmath>

#include "landmarc/gateway/payloads.hpp"

namespace landmarc::gateway {
namespace {

Site ble_site() {
  Site s;
  s.name = "unit";
  s.signal = SignalKind::RssiDbm;
  s.missing_value = -110;
  s.readers = {{"R1", std::nullopt}, {"R2", std::nullopt}};
  s.reference_tags = {{"REF1", Vec3(0, 0, 0), {}, 0}};
  s.tracking_tags.push_back({});
  s.tracking_tags.back().id = "T1";
  s.index();
  return s;
}

class Payloads : public ::testing::Test {
 protected:
  Payloads() : site_(ble_site()) {
    ids_.add("kitchen", "R1");
    ids_.add("AA:BB:CC:DD:EE:FF", "R2");
    ids_.add("phone", "T1");
    ids_.learn_site(site_);
  }
  DecodeResult decode(PayloadFormat f, std::string_view topic, std::string_view body,
                      std::string_view reader = {}) {
    DecodeResult r;
    decode_payload(f, topic, body, reader, site_, ids_, 1000.0, r);
    return r;
  }
  static Reject only_reject(const DecodeResult& r) {
    EXPECT_TRUE(r.detections.empty());
    EXPECT_EQ(r.rejects.size(), 1u);
    return r.rejects.empty() ? Reject::None : r.rejects[0].first;
  }
  Site site_;
  IdMap ids_;
};

TEST_F(Payloads, EspresenseTakesReaderAndTagFromTheTopic) {
  auto r = decode(PayloadFormat::Espresense, "espresense/devices/phone/kitchen",
                  R"({"id":"phone","rssi":-71.25,"rssi@1m":-59,"distance":2.3})");
  ASSERT_EQ(r.detections.size(), 1u);
  EXPECT_EQ(r.detections[0].reader, 0u);
  EXPECT_EQ(r.detections[0].tag_id, "T1");
  EXPECT_EQ(r.detections[0].value, -71.25);
  EXPECT_EQ(r.detections[0].time_s, 1000.0);
  // A site tag needs no mapping; an unmapped, unknown device is refused.
  EXPECT_EQ(decode(PayloadFormat::Espresense, "espresense/devices/REF1/kitchen", R"({"rssi":-1})")
                .detections.size(),
            1u);
  const auto unknown =
      decode(PayloadFormat::Espresense, "espresense/devices/stranger/kitchen", R"({"rssi":-1})");
  EXPECT_EQ(only_reject(unknown), Reject::UnknownTag);
  EXPECT_EQ(unknown.rejects[0].second, "stranger");
  EXPECT_EQ(only_reject(decode(PayloadFormat::Espresense, "espresense/devices/phone/garage",
                               R"({"rssi":-1})")),
            Reject::UnknownReader);
  EXPECT_EQ(only_reject(decode(PayloadFormat::Espresense, "phone", R"({"rssi":-1})")),
            Reject::BadTopic);
}

TEST_F(Payloads, RuuviMqttAndHttpBatch) {
  auto r = decode(PayloadFormat::Ruuvi, "ruuvi/AA:BB:CC:DD:EE:FF/phone",
                  R"({"gw_mac":"AA:BB:CC:DD:EE:FF","rssi":-80,"ts":"990","data":"02"})");
  ASSERT_EQ(r.detections.size(), 1u);
  EXPECT_EQ(r.detections[0].reader, 1u);
  EXPECT_EQ(r.detections[0].time_s, 990.0);
  r = decode(PayloadFormat::Ruuvi, "",
             R"({"data":{"gw_mac":"AA:BB:CC:DD:EE:FF","timestamp":"995","tags":{)"
             R"("phone":{"rssi":-70,"timestamp":"996"},"REF1":{"rssi":-60},"x":{"rssi":-1}}}})");
  ASSERT_EQ(r.detections.size(), 2u);
  // Keys in order: REF1 (no time of its own: the receive time), then phone.
  EXPECT_EQ(r.detections[0].tag_id, "REF1");
  EXPECT_EQ(r.detections[0].time_s, 1000.0);
  EXPECT_EQ(r.detections[1].tag_id, "T1");
  EXPECT_EQ(r.detections[1].time_s, 996.0);
  ASSERT_EQ(r.rejects.size(), 1u);
  EXPECT_EQ(r.rejects[0].first, Reject::UnknownTag);
}

TEST_F(Payloads, MinewArrayNamesItsReaderOutside) {
  auto r = decode(PayloadFormat::Minew, "",
                  R"([{"mac":"phone","rssi":-60,"timestamp":"2024-01-01T00:00:00Z"},)"
                  R"({"mac":"REF1","rssi":-61,"timestamp":999},{"rssi":-1},7])",
                  "kitchen");
  ASSERT_EQ(r.detections.size(), 2u);
  EXPECT_EQ(r.detections[0].time_s, 1000.0);  // ISO strings: the receive time
  EXPECT_EQ(r.detections[1].time_s, 999.0);
  ASSERT_EQ(r.rejects.size(), 2u);
  EXPECT_EQ(r.rejects[0].first, Reject::MissingField);
  EXPECT_EQ(r.rejects[1].first, Reject::WrongType);
}

TEST_F(Payloads, LandmarcFormatOneOrMany) {
  auto r = decode(PayloadFormat::Landmarc, "t",
                  R"([{"reader_id":"R1","tag_id":"ANY","value":-50,"time_s":999.5},)"
                  R"({"reader_id":"R2","tag_id":"T1","value":-51}])");
  ASSERT_EQ(r.detections.size(), 2u);
  EXPECT_EQ(r.detections[0].tag_id, "ANY");  // tracking tags need not be listed
  EXPECT_EQ(r.detections[0].time_s, 999.5);
  EXPECT_EQ(r.detections[1].time_s, 1000.0);
  EXPECT_EQ(decode(PayloadFormat::Landmarc, "t", R"({"reader_id":"R1","tag_id":"A","value":1})")
                .detections.size(),
            1u);
}

// The LANDMARC array's fast scanner and the general JSON parser agree: the
// same bodies with a member that only the general parser takes (an escaped
// string) decode to the same detections and rejects.
TEST_F(Payloads, LandmarcFastScanAgreesWithTheJsonParser) {
  const std::vector<std::string> objects{
      R"("reader_id":"R1","tag_id":"T1","value":-50,"time_s":999.5)",
      R"("tag_id":"REF1", "value" : -51.25e0 ,"reader_id":"kitchen")",
      R"("reader_id":"R9","tag_id":"T1","value":-52)",
      R"("reader_id":"R2","tag_id":"","value":-53)",
      R"("reader_id":"R2","tag_id":"T2","value":-0,"time_s":1E3,"rssi@1m":-59,"name":"x")",
      R"("reader_id":"R1","tag_id":"T1","value":12345678901234567890,"time_s":0.1)",
      R"("reader_id":"R1","tag_id":"T1","value":-60.0000000000000001)",
  };
  auto same = [&](const std::string& fast, const std::string& general) {
    const auto a = decode(PayloadFormat::Landmarc, "t", fast);
    const auto b = decode(PayloadFormat::Landmarc, "t", general);
    ASSERT_EQ(a.detections.size(), b.detections.size()) << fast;
    for (std::size_t i = 0; i < a.detections.size(); ++i) {
      EXPECT_EQ(a.detections[i].reader, b.detections[i].reader) << fast;
      EXPECT_EQ(a.detections[i].tag_id, b.detections[i].tag_id) << fast;
      EXPECT_EQ(std::signbit(a.detections[i].value), std::signbit(b.detections[i].value)) << fast;
      EXPECT_EQ(a.detections[i].value, b.detections[i].value) << fast;
      EXPECT_EQ(a.detections[i].time_s, b.detections[i].time_s) << fast;
    }
    EXPECT_EQ(a.rejects, b.rejects) << fast;
  };
  std::string fast = "[", general = "[";
  for (const auto& o : objects) {
    same("{" + o + "}", "{" + o + R"(,"pad":"\u0020"})");
    fast += (fast.size() > 1 ? ",{" : "{") + o + "}";
    general += (general.size() > 1 ? ",{" : "{") + o + R"(,"pad":"\u0020"})";
  }
  same(fast + "]", general + "]");
  same(" [ ] ", "[]");
  // Not taken by the scanner, decided by the parser as before.
  auto first_reject = [&](const char* body) {
    const auto r = decode(PayloadFormat::Landmarc, "t", body);
    return r.rejects.empty() ? Reject::None : r.rejects.front().first;
  };
  EXPECT_EQ(first_reject(R"({"reader_id":"R1","tag_id":"T1","value":"-50"})"), Reject::WrongType);
  EXPECT_EQ(first_reject(R"({"reader_id":"R1","tag_id":"T1","value":1e999})"),
            Reject::MalformedJson);
  EXPECT_EQ(first_reject(R"([{"reader_id":"R1","tag_id":"T1","value":-50},])"),
            Reject::MalformedJson);
  EXPECT_EQ(first_reject(R"({})"), Reject::MissingField);
  EXPECT_EQ(first_reject("[1]"), Reject::WrongType);
  // A repeated member: the JSON parser keeps the last.
  const auto twice = decode(PayloadFormat::Landmarc, "t",
                            R"({"reader_id":"R1","tag_id":"T1","value":-50,"value":-1})");
  ASSERT_EQ(twice.detections.size(), 1u);
  EXPECT_EQ(twice.detections[0].value, -1);
}

TEST_F(Payloads, EachKindOfBadPayloadHasItsCause) {
  using F = PayloadFormat;
  EXPECT_EQ(only_reject(decode(F::Espresense, "a/phone/kitchen", "{not json")),
            Reject::MalformedJson);
  EXPECT_EQ(only_reject(decode(F::Espresense, "a/phone/kitchen", "[1]")), Reject::MalformedJson);
  EXPECT_EQ(only_reject(decode(F::Espresense, "a/phone/kitchen", R"({"rssi":"-70"})")),
            Reject::WrongType);
  EXPECT_EQ(only_reject(decode(F::Espresense, "a/phone/kitchen", R"({"distance":1})")),
            Reject::MissingField);
  EXPECT_EQ(only_reject(decode(F::Landmarc, "t", R"({"reader_id":1,"tag_id":"A","value":1})")),
            Reject::WrongType);
  EXPECT_EQ(only_reject(decode(F::Landmarc, "t",
                               R"({"reader_id":"R1","tag_id":"A","value":1,"time_s":"x"})")),
            Reject::BadTime);
  EXPECT_EQ(only_reject(decode(F::Landmarc, "t",
                               R"({"reader_id":"R1","tag_id":"A","value":1,"time_s":[]})")),
            Reject::WrongType);
  EXPECT_EQ(only_reject(decode(F::Landmarc, "t", R"("just a string")")), Reject::MalformedJson);
  EXPECT_EQ(only_reject(decode(
                F::Landmarc, "t",
                R"({"reader_id":"R1","tag_id":")" + std::string(65, 'x') + R"(","value":1})")),
            Reject::EmptyId);
  // Deep nesting is a payload like any other.
  EXPECT_EQ(
      only_reject(decode(F::Landmarc, "t", std::string(10000, '[') + std::string(10000, ']'))),
      Reject::WrongType);
}

}  // namespace
}  // namespace landmarc::gateway
