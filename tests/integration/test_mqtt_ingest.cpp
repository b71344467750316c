// The gateway's MQTT source against a real broker: Debian's mosquitto,
// started by the test on a free loopback port. Messages are published with
// libmosquitto at QoS 1; what the gateway took is read back from DDS, what
// it refused from /metrics.

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <mosquitto.h>
#include <pwd.h>
#include <signal.h>

#include <algorithm>
#include <atomic>
#include <fstream>
#include <set>

#include "gateway_probe.hpp"
#include "ingest_metrics.hpp"
#include "ingest_pipeline.hpp"
#include "landmarc/dds/service.hpp"
#include "pipeline_support.hpp"
#include "tcp_support.hpp"
#include "test_pki.hpp"

namespace landmarc::test {
namespace {

namespace fs = std::filesystem;

const std::string kSite = LANDMARC_FIXTURES "/small-rssi-ble.json";

// mosquitto on a free loopback port, with persistence in `dir`.
class Broker {
 public:
  // `more`: further configuration (another listener, ...).
  explicit Broker(const fs::path& dir, const std::string& more = {}) : dir_(dir) {
    std::ofstream(dir / "mosquitto.conf") << fmt::format(
        "allow_anonymous true\npersistence true\n"
        "persistence_location {}/\n"
        // Started as root, mosquitto would become user mosquitto and could
        // not write its persistence file here.
        "user {}\nlistener {} 127.0.0.1\n{}",
        dir.string(), ::getpwuid(::geteuid())->pw_name, port, more);
    start();
  }
  void start() {
    process_ = Process("/usr/sbin/mosquitto", {"-c", (dir_ / "mosquitto.conf").string()},
                       dir_ / fmt::format("mosquitto-{}.log", ++starts_));
    for (int i = 0; i < 100 && !Client(port).connected(); ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  int stop() { return process_.stop(); }
  std::string log() const { return process_.log(); }
  const int port = free_port();

 private:
  fs::path dir_;
  int starts_ = 0;
  Process process_;
};

// A QoS 1 publisher; publish() returns once the broker acknowledged.
class Publisher {
 public:
  explicit Publisher(int port, const std::string& username = {}, const std::string& password = {}) {
    mosquitto_lib_init();
    m_ = mosquitto_new(nullptr, true, this);
    if (!username.empty()) mosquitto_username_pw_set(m_, username.c_str(), password.c_str());
    mosquitto_publish_callback_set(m_, [](mosquitto*, void* self, int) {
      static_cast<Publisher*>(self)->acked_.fetch_add(1);
    });
    ok_ = mosquitto_connect(m_, "127.0.0.1", port, 30) == MOSQ_ERR_SUCCESS &&
          mosquitto_loop_start(m_) == MOSQ_ERR_SUCCESS;
  }
  ~Publisher() {
    mosquitto_disconnect(m_);
    mosquitto_loop_stop(m_, false);
    mosquitto_destroy(m_);
    mosquitto_lib_cleanup();
  }
  bool ok() const { return ok_; }
  bool publish(const std::string& topic, const std::string& payload) {
    const int before = sent_++;
    if (mosquitto_publish(m_, nullptr, topic.c_str(), static_cast<int>(payload.size()),
                          payload.data(), 1, false) != MOSQ_ERR_SUCCESS)
      return false;
    for (int i = 0; i < 500 && acked_.load() <= before; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    return acked_.load() > before;
  }

 private:
  mosquitto* m_ = nullptr;
  bool ok_ = false;
  int sent_ = 0;
  std::atomic<int> acked_{0};
};

class GatewayProcess {
 public:
  GatewayProcess(const fs::path& dir, int broker_port, const std::string& log,
                 std::vector<std::string> extra = {}) {
    std::vector<std::string> args{"--site",
                                  kSite,
                                  "--domain",
                                  std::to_string(own_domain()),
                                  "--id",
                                  "gw",
                                  "--qos-profiles",
                                  LANDMARC_QOS_FILE,
                                  "--source",
                                  "mqtt",
                                  "--mqtt-subscribe",
                                  "espresense/devices/#=espresense",
                                  "--mqtt-subscribe",
                                  "ruuvi/#=ruuvi",
                                  "--mqtt-subscribe",
                                  "landmarc/#=landmarc",
                                  "--mqtt-client-id",
                                  fmt::format("landmarc-test-{}", ::getpid()),
                                  "--id-map",
                                  (dir / "ids.csv").string(),
                                  "--http-port",
                                  std::to_string(http_port),
                                  "--log-level",
                                  "debug"};
    if (std::find(extra.begin(), extra.end(), "--mqtt-url") == extra.end())
      args.insert(args.end(), {"--mqtt-url", fmt::format("mqtt://127.0.0.1:{}", broker_port)});
    args.insert(args.end(), extra.begin(), extra.end());
    process = Process(service("landmarc-gateway"), args, dir / log);
  }
  bool subscribed() { return wait_for_log(process, "mqtt: connected", 20); }
  const int http_port = free_port();
  Process process;
};

class MqttIngest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / fmt::format("mqtt-{}-{}", ::getpid(), ++n_);
    fs::create_directories(dir_);
    // ESPresense node names and Ruuvi MACs to the site's readers and tags.
    std::ofstream(dir_ / "ids.csv") << "# external,site\nkitchen,R1\nhall,R2\n"
                                       "AA:BB:CC:DD:EE:01,R3\nphone-anna,T1\n"
                                       "C4:7C:8D:00:00:01,T2\n";
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }
  fs::path dir_;
  static inline int n_ = 0;
};

TEST_F(MqttIngest, EachFormatArrivesAndBadMessagesAreCountedByCause) {
  Broker broker(dir_);
  ReadingsProbe probe(own_domain());
  GatewayProcess gw(dir_, broker.port, "gw.log");
  ASSERT_TRUE(gw.subscribed()) << gw.process.log() << broker.log();
  Publisher pub(broker.port);
  ASSERT_TRUE(pub.ok());
  ASSERT_TRUE(pub.publish("espresense/devices/phone-anna/kitchen",
                          R"({"id":"phone-anna","rssi":-71.5,"rssi@1m":-59,"distance":2.1})"));
  ASSERT_TRUE(pub.publish("espresense/devices/REF1/hall", R"({"rssi":-60})"));
  ASSERT_TRUE(pub.publish("ruuvi/AA:BB:CC:DD:EE:01/C4:7C:8D:00:00:01",
                          fmt::format(R"({{"gw_mac":"AA:BB:CC:DD:EE:01","rssi":-80,"ts":"{}",)"
                                      R"("data":"0201061BFF9904"}})",
                                      static_cast<long>(dds::wall_ns() / 1000000000))));
  ASSERT_TRUE(pub.publish("landmarc/site", R"([{"reader_id":"R4","tag_id":"T3","value":-55},)"
                                           R"({"reader_id":"R4","tag_id":"T4","value":-56}])"));
  // Bad ones: each counted by its cause, the gateway keeps serving.
  ASSERT_TRUE(pub.publish("espresense/devices/phone-anna/kitchen", "{not json"));
  ASSERT_TRUE(pub.publish("espresense/devices/phone-anna/kitchen", R"({"rssi":"-70"})"));
  ASSERT_TRUE(pub.publish("espresense/devices/phone-anna/kitchen", std::string(1 << 20, ' ')));
  ASSERT_TRUE(pub.publish("espresense/devices/phone-anna/garage", R"({"rssi":-70})"));
  ASSERT_TRUE(pub.publish("espresense/devices/stranger/kitchen", R"({"rssi":-70})"));
  ASSERT_TRUE(pub.publish("espresense/devices/phone-anna/kitchen", R"({"rssi":1e308})"));
  ASSERT_TRUE(pub.publish("landmarc/site", R"({"reader_id":"R1","tag_id":"T1","value":-50,)"
                                           R"("time_s":1e15})"));
  ASSERT_TRUE(pub.publish("espresense/devices/REF2/hall", R"({"rssi":-61})"));

  EXPECT_EQ(probe.wait_for("gw", 6), (PublishedSet{{"R1", "T1", -71.5},
                                                   {"R2", "REF1", -60},
                                                   {"R3", "T2", -80},
                                                   {"R4", "T3", -55},
                                                   {"R4", "T4", -56},
                                                   {"R2", "REF2", -61}}));
  EXPECT_EQ(wait_metric(gw.http_port, rejected("malformed_json"), 1), 1);
  EXPECT_EQ(wait_metric(gw.http_port, rejected("wrong_type"), 1), 1);
  EXPECT_EQ(wait_metric(gw.http_port, rejected("oversized"), 1), 1);
  EXPECT_EQ(wait_metric(gw.http_port, rejected("unknown_reader"), 1), 1);
  EXPECT_EQ(wait_metric(gw.http_port, rejected("unknown_tag"), 1), 1);
  EXPECT_EQ(wait_metric(gw.http_port, rejected("out_of_range"), 1), 1);
  EXPECT_EQ(wait_metric(gw.http_port, rejected("clock_skew"), 1), 1);
  const auto log = gw.process.log();
  EXPECT_NE(log.find("reader 'garage' is not in site"), std::string::npos) << log;
  EXPECT_EQ(gw.process.stop(), 0);
}

// MQTT -> gateway -> aggregator -> locator gives what `landmarc locate`
// gives on the same detections as a CSV.
TEST_F(MqttIngest, EstimatesEqualTheOfflineAnswer) {
  Broker broker(dir_);
  const auto rows = pipeline_rows();
  Pipeline pipeline(dir_, kSite, rows);
  ASSERT_TRUE(pipeline.offline_ok);
  ASSERT_GE(pipeline.expected, 8u);
  // The detections carry the test's times, far from the wall clock.
  GatewayProcess gw(dir_, broker.port, "gw.log", {"--max-clock-skew", "1e10"});
  ASSERT_TRUE(gw.subscribed()) << gw.process.log();
  std::this_thread::sleep_for(std::chrono::seconds(1));  // DDS discovery of the locator
  Publisher pub(broker.port);
  ASSERT_TRUE(pub.ok());
  for (const auto& m : landmarc_json({rows.begin(), rows.end() - 1}, 10))
    ASSERT_TRUE(pub.publish("landmarc/site", m));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ASSERT_TRUE(pub.publish("landmarc/site", landmarc_json({rows.back()}, 1).front()));
  pipeline.expect_offline_answer(gw.process);
  EXPECT_EQ(gw.process.stop(), 0);
}

// mqtts: a gateway whose --mqtt-ca did not sign the broker's certificate
// does not connect; with the right CA it does and detections flow.
TEST_F(MqttIngest, TlsWithAWrongCaIsRefused) {
  Pki pki;
  ASSERT_TRUE(make_pki(dir_, pki));
  const int tls_port = free_port();
  Broker broker(dir_,
                fmt::format("listener {} 127.0.0.1\ncafile {}\ncertfile {}\nkeyfile {}\n", tls_port,
                            pki.ca.string(), pki.server_cert.string(), pki.server_key.string()));
  ReadingsProbe probe(own_domain());
  const auto url = fmt::format("mqtts://127.0.0.1:{}", tls_port);
  GatewayProcess wrong(dir_, broker.port, "gw-wrong.log",
                       {"--mqtt-url", url, "--mqtt-ca", pki.rogue_cert.string()});
  GatewayProcess right(dir_, broker.port, "gw-right.log",
                       {"--mqtt-url", url, "--mqtt-ca", pki.ca.string()});
  ASSERT_TRUE(right.subscribed()) << right.process.log() << broker.log();
  ASSERT_TRUE(wait_for_log(wrong.process, "cannot connect", 20)) << wrong.process.log();
  Publisher pub(broker.port);  // the plain listener
  ASSERT_TRUE(pub.publish("espresense/devices/REF1/kitchen", R"({"rssi":-40})"));
  // From the right one: the wrong one never connected.
  EXPECT_EQ(probe.wait_for("gw", 1), (PublishedSet{{"R1", "REF1", -40}}));
  EXPECT_EQ(wrong.process.log().find("mqtt: connected"), std::string::npos) << wrong.process.log();
}

TEST_F(MqttIngest, ALoginIsSentAndAWrongOrMissingOneIsRefused) {
  // mosquitto_passwd writes the broker's user file; the later
  // allow_anonymous overrides the Broker's default.
  const auto users = dir_ / "users";
  ASSERT_EQ(
      process::run({"/usr/bin/mosquitto_passwd", "-b", "-c", users.string(), "gw", "right horse"})
          .shell_code(),
      0);
  std::ofstream(dir_ / "right.secret") << "right horse\n";
  std::ofstream(dir_ / "wrong.secret") << "battery staple\n";
  Broker broker(dir_, fmt::format("allow_anonymous false\npassword_file {}\n", users.string()));
  ReadingsProbe probe(own_domain());
  GatewayProcess right(
      dir_, broker.port, "gw-right.log",
      {"--mqtt-username", "gw", "--mqtt-password-file", (dir_ / "right.secret").string()});
  GatewayProcess wrong(
      dir_, broker.port, "gw-wrong.log",
      {"--mqtt-username", "gw", "--mqtt-password-file", (dir_ / "wrong.secret").string()});
  // Refused before a session exists, so they may share the client id.
  GatewayProcess anonymous(dir_, broker.port, "gw-anonymous.log");
  ASSERT_TRUE(right.subscribed()) << right.process.log() << broker.log();
  for (auto* refused : {&wrong, &anonymous}) {
    ASSERT_TRUE(wait_for_log(refused->process, "refused the connection", 20))
        << refused->process.log();
    EXPECT_NE(refused->process.log().find("not authorised"), std::string::npos)
        << refused->process.log();
    EXPECT_EQ(refused->process.log().find("mqtt: connected"), std::string::npos);
  }
  EXPECT_EQ(right.process.log().find("right horse"), std::string::npos);
  Publisher pub(broker.port, "gw", "right horse");
  ASSERT_TRUE(pub.ok());
  ASSERT_TRUE(pub.publish("espresense/devices/REF1/kitchen", R"({"rssi":-40})"));
  EXPECT_EQ(probe.wait_for("gw", 1), (PublishedSet{{"R1", "REF1", -40}}));
}

TEST_F(MqttIngest, APasswordWithoutAUserOrAnUnreadableFileExitsWithStatus2) {
  Broker broker(dir_);
  std::ofstream(dir_ / "right.secret") << "right horse\n";
  GatewayProcess no_user(dir_, broker.port, "gw-no-user.log",
                         {"--mqtt-password-file", (dir_ / "right.secret").string()});
  EXPECT_EQ(no_user.process.wait(std::chrono::seconds(30)), 2);
  EXPECT_NE(no_user.process.log().find("--mqtt-password-file needs --mqtt-username"),
            std::string::npos)
      << no_user.process.log();
  GatewayProcess unreadable(
      dir_, broker.port, "gw-unreadable.log",
      {"--mqtt-username", "gw", "--mqtt-password-file", (dir_ / "no-such.secret").string()});
  EXPECT_EQ(unreadable.process.wait(std::chrono::seconds(30)), 2);
  EXPECT_NE(unreadable.process.log().find("--mqtt-password-file: cannot read"), std::string::npos)
      << unreadable.process.log();
}

TEST_F(MqttIngest, WhatTheBrokerQueuedWhileTheGatewayWasKilledArrives) {
  Broker broker(dir_);
  ReadingsProbe probe(own_domain());
  Publisher pub(broker.port);
  ASSERT_TRUE(pub.ok());
  {
    GatewayProcess first(dir_, broker.port, "gw1.log");
    ASSERT_TRUE(first.subscribed()) << first.process.log();
    ASSERT_TRUE(pub.publish("espresense/devices/REF1/kitchen", R"({"rssi":-40})"));
    ASSERT_EQ(probe.wait_for("gw", 1).size(), 1u);
    ::kill(first.process.pid(), SIGKILL);
    first.process.wait(std::chrono::seconds(10));
  }
  // The gateway is gone; its session lives on in the broker.
  for (int i = 0; i < 20; ++i)
    ASSERT_TRUE(
        pub.publish("espresense/devices/REF1/kitchen", fmt::format(R"({{"rssi":{}}})", -41 - i)));
  // Restarted after a crash on UDP, as docs/services.md ("Restarts and
  // shared memory") prescribes: the dead one's shared-memory port is left
  // behind, and a new process on it may never match the probe.
  GatewayProcess second(dir_, broker.port, "gw2.log", {"--transport", "udp"});
  const auto got = probe.wait_for("gw", 21);
  EXPECT_EQ(got.size(), 21u) << second.process.log();
  for (int i = 0; i < 20; ++i) EXPECT_EQ(got.count({"R1", "REF1", -41.0 - i}), 1u) << i;
  EXPECT_NE(second.process.log().find("session resumed"), std::string::npos);
}

// The broker stopped and started again while detections stream in: every
// detection a publisher had acknowledged arrives (QoS 1: perhaps twice,
// never not at all), those queued for the gateway from the broker's
// persistence, those not acknowledged yet resent by the publisher.
TEST_F(MqttIngest, NoDetectionIsLostWhenTheBrokerRestartsMidStream) {
  Broker broker(dir_);
  ReadingsProbe probe(own_domain());
  GatewayProcess gw(dir_, broker.port, "gw.log");
  ASSERT_TRUE(gw.subscribed()) << gw.process.log();
  constexpr int kMessages = 300;
  std::atomic<int> acknowledged{0};
  std::thread publisher([&] {
    auto pub = std::make_unique<Publisher>(broker.port);
    for (int i = 0; i < kMessages; ++i) {
      const auto payload = fmt::format(R"({{"rssi":{}}})", -40 - i * 0.25);
      // Until the broker acknowledged it, through its restart.
      for (int attempt = 0; !pub->ok() || !pub->publish("espresense/devices/REF1/kitchen", payload);
           ++attempt) {
        if (attempt > 300) return;
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
        pub = std::make_unique<Publisher>(broker.port);
      }
      acknowledged = i + 1;
    }
  });
  while (acknowledged < kMessages / 3) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  broker.stop();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  broker.start();
  publisher.join();
  ASSERT_EQ(acknowledged.load(), kMessages) << broker.log();
  std::set<double> values;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (values.size() < kMessages && std::chrono::steady_clock::now() < deadline)
    for (const auto& [r, t, v] : probe.wait_for("gw", kMessages, 0.5)) values.insert(v);
  EXPECT_EQ(values.size(), static_cast<std::size_t>(kMessages)) << gw.process.log();
  for (int i = 0; i < kMessages; ++i) EXPECT_EQ(values.count(-40 - i * 0.25), 1u) << i;
  // The broker kept the gateway's session (and its queue) across the restart.
  EXPECT_NE(gw.process.log().find("session resumed"), std::string::npos) << gw.process.log();
  EXPECT_EQ(gw.process.stop(), 0);
}

TEST_F(MqttIngest, TheGatewayReconnectsWhenTheBrokerComesBack) {
  Broker broker(dir_);
  ReadingsProbe probe(own_domain());
  GatewayProcess gw(dir_, broker.port, "gw.log");
  ASSERT_TRUE(gw.subscribed()) << gw.process.log();
  {
    Publisher pub(broker.port);
    ASSERT_TRUE(pub.publish("espresense/devices/REF1/kitchen", R"({"rssi":-40})"));
    ASSERT_EQ(probe.wait_for("gw", 1).size(), 1u);
  }
  broker.stop();
  ASSERT_TRUE(wait_for_log(gw.process, "connection to", 20)) << gw.process.log();
  broker.start();
  // Reconnected, with back-off, to the new broker.
  for (int i = 0; i < 600 && count(gw.process.log(), "mqtt: connected to") < 2; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  ASSERT_EQ(count(gw.process.log(), "mqtt: connected to"), 2u) << gw.process.log();
  Publisher pub(broker.port);
  for (int i = 0; i < 10; ++i)
    ASSERT_TRUE(
        pub.publish("espresense/devices/REF2/hall", fmt::format(R"({{"rssi":{}}})", -50 - i)));
  EXPECT_EQ(probe.wait_for("gw", 11).size(), 11u) << gw.process.log();
  EXPECT_EQ(gw.process.stop(), 0);
}

}  // namespace
}  // namespace landmarc::test
