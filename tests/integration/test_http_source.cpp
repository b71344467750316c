// The gateway's HTTP source over real sockets: each JSON format POSTed end
// to end onto DDS, each refusal with its status code and its counter on
// /metrics, and HTTPS where a client trusting another CA, or a client
// certificate from another CA, is refused.

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <csignal>
#include <fstream>

#include "gateway_probe.hpp"
#include "ingest_metrics.hpp"
#include "ingest_pipeline.hpp"
#include "landmarc/dds/service.hpp"
#include "pipeline_support.hpp"
#include "tcp_support.hpp"
#include "test_pki.hpp"
// Last: <resolv.h>, which httplib pulls in, defines a macro `_res`.
#include <httplib.h>

namespace landmarc::test {
namespace {

namespace fs = std::filesystem;

const std::string kSite = LANDMARC_FIXTURES "/small-rssi-ble.json";

struct Reply {
  int status = 0;
  std::string body;
};

// One HTTP/1.1 POST over a plain socket, from `source` when given (another
// loopback address, for the allow-list).
Reply post(int port, const std::string& path, const std::string& body,
           const std::string& headers = {}, const char* source = nullptr) {
  Client c(port, source);
  if (!c.connected()) return {};
  c.send(fmt::format("POST {} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                     "Content-Length: {}\r\nConnection: close\r\n{}\r\n",
                     path, body.size(), headers) +
         body);
  const auto out = read_until_closed(c, 10000);
  Reply r;
  if (out.rfind("HTTP/1.1 ", 0) == 0) r.status = std::stoi(out.substr(9, 3));
  if (const auto at = out.find("\r\n\r\n"); at != std::string::npos) r.body = out.substr(at + 4);
  return r;
}

std::string bearer(const std::string& token) { return "Authorization: Bearer " + token + "\r\n"; }

long now_s() { return static_cast<long>(dds::wall_ns() / 1000000000); }

class GatewayProcess {
 public:
  GatewayProcess(const fs::path& dir, const std::string& log, std::vector<std::string> extra = {})
      : port(free_port()) {
    std::vector<std::string> args{"--site",         kSite,
                                  "--domain",       std::to_string(own_domain()),
                                  "--id",           "gw",
                                  "--qos-profiles", LANDMARC_QOS_FILE,
                                  "--source",       "http",
                                  "--listen",       fmt::format("127.0.0.1:{}", port),
                                  "--id-map",       (dir / "ids.csv").string(),
                                  "--http-port",    std::to_string(http_port),
                                  "--log-level",    "debug"};
    args.insert(args.end(), extra.begin(), extra.end());
    process = Process(service("landmarc-gateway"), args, dir / log);
  }
  // Until a matched subscriber lets requests through (503 before).
  bool ready(const std::string& headers = {}) {
    for (int i = 0; i < 400; ++i) {
      const auto r = post(port, "/ingest/landmarc", "[]", headers);
      if (r.status == 200) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  }
  const int port;
  const int http_port = free_port();
  Process process;
};

class HttpIngest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / fmt::format("http-{}-{}", ::getpid(), ++n_);
    fs::create_directories(dir_);
    std::ofstream(dir_ / "ids.csv") << "AA:BB:CC:DD:EE:01,R3\nC4:7C:8D:00:00:01,T2\n"
                                       "AC:23:3F:00:00:01,REF3\nminew-gw-1,R4\n";
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
  static inline int n_ = 0;
};

TEST_F(HttpIngest, EachFormatArrivesOnTheBus) {
  ReadingsProbe probe(own_domain());
  GatewayProcess gw(dir_, "gw.log");
  ASSERT_TRUE(gw.ready()) << gw.process.log();
  const auto t = now_s();
  auto r = post(gw.port, "/ingest/landmarc",
                fmt::format(R"([{{"reader_id":"R1","tag_id":"T1","value":-50,"time_s":{}}},)"
                            R"({{"reader_id":"R2","tag_id":"REF1","value":-60}}])",
                            t));
  EXPECT_EQ(r.status, 200) << r.body;
  EXPECT_NE(r.body.find(R"("accepted": 2)"), std::string::npos) << r.body;
  // Ruuvi Gateway's batch; a neighbour's tag is counted, the rest published.
  r = post(
      gw.port, "/ingest/ruuvi",
      fmt::format(R"({{"data":{{"coordinates":"","timestamp":"{0}","gw_mac":)"
                  R"("AA:BB:CC:DD:EE:01","tags":{{"C4:7C:8D:00:00:01":{{"rssi":-70,)"
                  R"("timestamp":"{0}","data":"0201061BFF99040512FC5394C37C0004FFFC040CAC36"}},)"
                  R"("DE:AD:BE:EF:00:00":{{"rssi":-71,"timestamp":"{0}"}}}}}}}})",
                  t));
  EXPECT_EQ(r.status, 200) << r.body;
  EXPECT_NE(r.body.find(R"("accepted": 1, "rejected": 1)"), std::string::npos) << r.body;
  r = post(
      gw.port, "/ingest/minew?reader=minew-gw-1",
      fmt::format(R"([{{"mac":"AC:23:3F:00:00:01","rssi":-65,"timestamp":{}}},)"
                  R"({{"mac":"AC:23:3F:00:00:01","rssi":-66,"timestamp":"2024-01-01T00:00:00Z"}}])",
                  t));
  EXPECT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(probe.wait_for("gw", 5), (PublishedSet{{"R1", "T1", -50},
                                                   {"R2", "REF1", -60},
                                                   {"R3", "T2", -70},
                                                   {"R4", "REF3", -65},
                                                   {"R4", "REF3", -66}}));
  EXPECT_EQ(wait_metric(gw.http_port, rejected("unknown_tag"), 1), 1);
  EXPECT_EQ(gw.process.stop(), 0);
}

// POSTs -> gateway -> aggregator -> locator gives what `landmarc locate`
// gives on the same detections as a CSV.
TEST_F(HttpIngest, EstimatesEqualTheOfflineAnswer) {
  const auto rows = pipeline_rows();
  Pipeline pipeline(dir_, kSite, rows);
  ASSERT_TRUE(pipeline.offline_ok);
  ASSERT_GE(pipeline.expected, 8u);
  GatewayProcess gw(dir_, "gw.log", {"--max-clock-skew", "1e10"});
  ASSERT_TRUE(gw.ready()) << gw.process.log();
  std::this_thread::sleep_for(std::chrono::seconds(1));  // DDS discovery of the locator
  for (const auto& m : landmarc_json({rows.begin(), rows.end() - 1}, 10))
    ASSERT_EQ(post(gw.port, "/ingest/landmarc", m).status, 200);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ASSERT_EQ(post(gw.port, "/ingest/landmarc", landmarc_json({rows.back()}, 1).front()).status, 200);
  pipeline.expect_offline_answer(gw.process);
  EXPECT_EQ(gw.process.stop(), 0);
}

TEST_F(HttpIngest, EachRefusalHasItsStatusAndItsCounter) {
  std::ofstream(dir_ / "tokens.csv") << "R1,token-of-reader-one-0001\nR4,token-of-reader-four-04\n";
  ReadingsProbe probe(own_domain());
  GatewayProcess gw(dir_, "gw.log",
                    {"--tokens", (dir_ / "tokens.csv").string(), "--allow", "127.0.0.1/32",
                     "--max-body-bytes", "65536"});
  const auto r1 = bearer("token-of-reader-one-0001");
  ASSERT_TRUE(gw.ready(r1)) << gw.process.log();
  const std::string good = R"({"reader_id":"R1","tag_id":"T1","value":-50})";
  // Address, then token: before the body is read.
  EXPECT_EQ(post(gw.port, "/ingest/landmarc", good, r1, "127.0.0.2").status, 403);
  EXPECT_EQ(post(gw.port, "/ingest/landmarc", good).status, 401);
  EXPECT_EQ(post(gw.port, "/ingest/landmarc", good, bearer("token-of-reader-one-0002")).status,
            401);
  // A token speaks for its own reader only.
  EXPECT_EQ(post(gw.port, "/ingest/landmarc", R"({"reader_id":"R2","tag_id":"T1","value":-50})", r1)
                .status,
            403);
  auto r = post(gw.port, "/ingest/landmarc", "{not json", r1);
  EXPECT_EQ(r.status, 400);
  EXPECT_NE(r.body.find("malformed json"), std::string::npos) << r.body;
  r = post(gw.port, "/ingest/landmarc", R"({"reader_id":"R1","tag_id":"T1","value":"-50"})", r1);
  EXPECT_EQ(r.status, 400);
  EXPECT_NE(r.body.find("wrong type"), std::string::npos) << r.body;
  EXPECT_EQ(post(gw.port, "/ingest/landmarc", std::string(1 << 20, ' '), r1).status, 413);
  EXPECT_EQ(post(gw.port, "/ingest/minew", "[]").status, 401);
  // Kept: within the clock bound; counted: far from it, and a stranger tag.
  r = post(gw.port, "/ingest/landmarc",
           fmt::format(R"([{{"reader_id":"R1","tag_id":"T1","value":-51,"time_s":1e15}},)"
                       R"({{"reader_id":"R1","tag_id":"T1","value":-52,"time_s":{}}}])",
                       now_s()),
           r1);
  EXPECT_EQ(r.status, 200) << r.body;
  EXPECT_NE(r.body.find(R"("accepted": 1, "rejected": 1)"), std::string::npos) << r.body;
  // Minew names no reader in its body: the token's reader it is.
  r = post(gw.port, "/ingest/minew", R"([{"mac":"AC:23:3F:00:00:01","rssi":-65}])",
           bearer("token-of-reader-four-04"));
  EXPECT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(post(gw.port, "/ingest/landmarc", good, r1).status, 200);
  EXPECT_EQ(probe.wait_for("gw", 3),
            (PublishedSet{{"R1", "T1", -52}, {"R4", "REF3", -65}, {"R1", "T1", -50}}));
  EXPECT_EQ(wait_metric(gw.http_port, refused("not_allowed"), 1), 1);
  EXPECT_EQ(wait_metric(gw.http_port, refused("unauthenticated"), 3), 3);
  EXPECT_EQ(wait_metric(gw.http_port, rejected("wrong_reader"), 1), 1);
  EXPECT_EQ(wait_metric(gw.http_port, rejected("malformed_json"), 1), 1);
  EXPECT_EQ(wait_metric(gw.http_port, rejected("wrong_type"), 1), 1);
  EXPECT_EQ(wait_metric(gw.http_port, rejected("oversized"), 1), 1);
  EXPECT_EQ(wait_metric(gw.http_port, rejected("clock_skew"), 1), 1);
  // Served on after all that; what clients sent is escaped in the log.
  r = post(gw.port, "/ingest/landmarc", R"({"reader_id":"R\u001b[2J","tag_id":"T1","value":-50})",
           r1);
  EXPECT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(wait_metric(gw.http_port, rejected("unknown_reader"), 1), 1);
  const auto log = gw.process.log();
  EXPECT_NE(log.find("is not in site"), std::string::npos) << log;
  EXPECT_EQ(log.find('\x1b'), std::string::npos);
  EXPECT_EQ(gw.process.stop(), 0);
}

TEST_F(HttpIngest, HttpsRefusesAWrongCaOnEitherSide) {
  std::signal(SIGPIPE, SIG_IGN);  // the refused client's writes
  Pki pki;
  ASSERT_TRUE(make_pki(dir_, pki));
  ReadingsProbe probe(own_domain());
  GatewayProcess gw(dir_, "gw.log",
                    {"--tls-cert", pki.server_cert.string(), "--tls-key", pki.server_key.string(),
                     "--tls-client-ca", pki.ca.string()});
  ASSERT_TRUE(wait_for_log(gw.process, "http ingest on port", 20)) << gw.process.log();
  const std::string body = R"({"reader_id":"R1","tag_id":"T1","value":-50})";
  auto client = [&](const fs::path& ca, const fs::path& cert, const fs::path& key) {
    auto c =
        std::make_unique<httplib::SSLClient>("127.0.0.1", gw.port, cert.string(), key.string());
    c->set_ca_cert_path(ca.string().c_str());
    c->enable_server_certificate_verification(true);
    c->set_connection_timeout(5);
    c->set_read_timeout(5);
    return c;
  };
  // The right CA and a client certificate it signed: through.
  int status = 0;
  for (int i = 0; i < 200 && status != 200; ++i) {
    auto c = client(pki.ca, pki.client_cert, pki.client_key);
    const auto res = c->Post("/ingest/landmarc", body, "application/json");
    status = res ? res->status : -1;
    if (status != 200) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_EQ(status, 200) << gw.process.log();
  {
    // The client trusts another CA: it refuses the gateway.
    auto c = client(pki.rogue_cert, pki.client_cert, pki.client_key);
    const auto res = c->Post("/ingest/landmarc", body, "application/json");
    EXPECT_FALSE(res);
    EXPECT_EQ(res.error(), httplib::Error::SSLServerVerification);
  }
  {
    // A client certificate from another CA: the gateway refuses it.
    auto c = client(pki.ca, pki.rogue_cert, pki.rogue_key);
    const auto res = c->Post("/ingest/landmarc", body, "application/json");
    EXPECT_FALSE(res && res->status == 200);
  }
  EXPECT_EQ(probe.wait_for("gw", 1), (PublishedSet{{"R1", "T1", -50}}));
  EXPECT_EQ(gw.process.stop(), 0);
}

}  // namespace
}  // namespace landmarc::test
