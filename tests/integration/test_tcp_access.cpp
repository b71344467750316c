// Access control on the gateway's TCP ingest, against real gateway processes
// over real sockets: the address allow-list, connection limits, per-reader
// tokens, TLS and mutual TLS. What a gateway accepted is read back from DDS
// by a readings subscriber in this test, and what it refused from its
// /metrics and its log.

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <openssl/err.h>
#include <openssl/ssl.h>
#include <signal.h>
#include <sys/socket.h>

#include <fstream>
#include <map>
#include <set>
#include <tuple>

#include "gateway_probe.hpp"
#include "landmarc/dds/node.hpp"
#include "landmarc/gateway/access.hpp"
#include "landmarc/gateway/ingest.hpp"
#include "landmarc_internalPubSubTypes.h"
#include "pipeline_support.hpp"
#include "tcp_support.hpp"
#include "test_pki.hpp"

namespace landmarc::test {
namespace {

namespace fs = std::filesystem;

const std::string kSite = LANDMARC_FIXTURES "/small-power.json";

void write_file(const fs::path& path, const std::string& text) { std::ofstream(path) << text; }
std::string read_text(const fs::path& path) {
  std::ifstream f(path);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

// A landmarc-gateway --source tcp on fresh ports, text and Protobuf, with
// /metrics and a stall timeout of 1 s.
class GatewayProcess {
 public:
  GatewayProcess(const fs::path& dir, const std::string& id, std::vector<std::string> extra)
      : id_(id) {
    std::vector<std::string> args{"--site", kSite, "--domain", std::to_string(own_domain()), "--id",
                                  id, "--qos-profiles", LANDMARC_QOS_FILE, "--source", "tcp",
                                  "--listen", fmt::format("127.0.0.1:{}", text_port),
                                  "--listen-proto", fmt::format("127.0.0.1:{}", proto_port),
                                  "--http-port", std::to_string(http_port_), "--stall-timeout", "1",
                                  // Access, not event time, is tested here:
                                  // the lines carry small times.
                                  "--max-clock-skew", "1e10", "--log-level", "debug"};
    args.insert(args.end(), extra.begin(), extra.end());
    process_ = Process(service("landmarc-gateway"), args, dir / (id + ".log"));
  }

  // Listening, serving /metrics, and its readings writer matched with the
  // test's subscriber (readings are VOLATILE: nothing is sent before).
  ::testing::AssertionResult ready() {
    if (!wait_for_log(process_, fmt::format("port {}", proto_port), 20))
      return ::testing::AssertionFailure() << "not listening:\n" << log();
    if (wait_metric(
            R"(landmarc_dds_matched_endpoints{service="gateway",role="writer",topic="landmarc/internal/readings"})",
            1) != 1)
      return ::testing::AssertionFailure() << "readings writer not matched:\n" << log();
    return ::testing::AssertionSuccess();
  }

  // The value of one series on /metrics, -1 when it is absent.
  double metric(const std::string& series) {
    const auto text = http_get(http_port_, "/metrics");
    const auto at = text.find("\n" + series + " ");
    if (at == std::string::npos) return -1;
    return std::stod(text.substr(at + series.size() + 2));
  }
  // Polls until the series has `expected`, or 10 s passed; the last value.
  double wait_metric(const std::string& series, double expected) {
    double v = -1;
    for (int i = 0; i < 200 && (v = metric(series)) != expected; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    return v;
  }
  static std::string refused(const std::string& cause) {
    return fmt::format(R"(landmarc_connections_rejected_total{{service="gateway",cause="{}"}})",
                       cause);
  }
  static std::string rejected(const std::string& cause) {
    return fmt::format(R"(landmarc_detections_rejected_total{{service="gateway",cause="{}"}})",
                       cause);
  }
  static std::string open_connections() {
    return R"(landmarc_queue_depth{service="gateway",queue="connections"})";
  }

  const std::string& id() const { return id_; }
  std::string log() const { return process_.log(); }
  Process& process() { return process_; }
  int stop() { return process_.stop(); }

  const int text_port = free_port();
  const int proto_port = free_port();

 private:
  std::string id_;
  int http_port_ = free_port();
  Process process_;
};

std::string frame(const std::string& reader, const std::string& tag, double value,
                  const std::string& token = {}) {
  ingest::ReaderReport report;
  report.set_reader_id(reader);
  report.set_time_s(1.0);
  auto* d = report.add_detections();
  d->set_tag_id(tag);
  d->set_value(value);
  if (!token.empty()) report.set_auth_token(token);
  std::string out;
  gateway::append_frame(report, out);
  return out;
}

// --- TLS material and a blocking OpenSSL client ------------------------------

std::string openssl_errors() {
  std::string out;
  while (const unsigned long e = ERR_get_error()) {
    char buf[256];
    ERR_error_string_n(e, buf, sizeof buf);
    out += std::string(buf) + "\n";
  }
  return out;
}

// A blocking TLS client that checks the gateway's certificate against the
// test CA, optionally presenting a client certificate.
class TlsClient {
 public:
  // `cert` and `key`: a client certificate, if any; `max_version` e.g.
  // TLS1_2_VERSION, 0 for the newest.
  TlsClient(int port, const fs::path& ca, const fs::path& cert = {}, const fs::path& key = {},
            int max_version = 0) {
    // A write after the server closed must fail, not kill the test.
    struct sigaction ignore {};
    ignore.sa_handler = SIG_IGN;
    ::sigaction(SIGPIPE, &ignore, nullptr);
    ctx_ = SSL_CTX_new(TLS_client_method());
    SSL_CTX_set_min_proto_version(ctx_, TLS1_2_VERSION);
    if (max_version) SSL_CTX_set_max_proto_version(ctx_, max_version);
    SSL_CTX_load_verify_locations(ctx_, ca.c_str(), nullptr);
    SSL_CTX_set_verify(ctx_, SSL_VERIFY_PEER, nullptr);
    if (!cert.empty()) {
      SSL_CTX_use_certificate_file(ctx_, cert.c_str(), SSL_FILETYPE_PEM);
      SSL_CTX_use_PrivateKey_file(ctx_, key.c_str(), SSL_FILETYPE_PEM);
    }
    tcp_ = std::make_unique<Client>(port);
    timeval tv{10, 0};  // so that no test can hang on a read
    ::setsockopt(tcp_->fd(), SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    ssl_ = SSL_new(ctx_);
    SSL_set_fd(ssl_, tcp_->fd());
    SSL_set1_host(ssl_, "localhost");
    handshake_ok_ = tcp_->connected() && SSL_connect(ssl_) == 1;
    if (!handshake_ok_) error_ = openssl_errors();
  }
  ~TlsClient() {
    SSL_free(ssl_);
    SSL_CTX_free(ctx_);
  }
  TlsClient(const TlsClient&) = delete;
  TlsClient& operator=(const TlsClient&) = delete;

  bool handshake_ok() const { return handshake_ok_; }
  const std::string& error() const { return error_; }
  std::string version() const { return SSL_get_version(ssl_); }
  // Bytes straight onto the socket, past TLS (e.g. a TLS record cut short).
  void send_raw(const std::string& bytes) { tcp_->send(bytes); }
  bool send(const std::string& bytes) {
    std::size_t written = 0;
    return SSL_write_ex(ssl_, bytes.data(), bytes.size(), &written) == 1 && written == bytes.size();
  }
  // True once the server ended the session or the connection.
  bool closed_by_server(double timeout_s) {
    const auto deadline =
        std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < deadline) {
      pollfd p{tcp_->fd(), POLLIN, 0};
      if (SSL_pending(ssl_) == 0 && ::poll(&p, 1, 50) <= 0) continue;
      char c;
      std::size_t got = 0;
      if (SSL_read_ex(ssl_, &c, 1, &got) == 1) continue;  // the gateway never sends data
      if (SSL_get_error(ssl_, 0) == SSL_ERROR_WANT_READ) continue;
      ERR_clear_error();
      return true;
    }
    return false;
  }

 private:
  SSL_CTX* ctx_ = nullptr;
  SSL* ssl_ = nullptr;
  std::unique_ptr<Client> tcp_;
  bool handshake_ok_ = false;
  std::string error_;
};

// --- address allow-list and connection limits ---------------------------------

TEST(TcpIngestAccess, CidrRangesAndAuthLines) {
  auto in = [](const char* cidr, const char* address) {
    sockaddr_storage s{};
    if (std::string(address).find(':') != std::string::npos) {
      auto* a = reinterpret_cast<sockaddr_in6*>(&s);
      a->sin6_family = AF_INET6;
      inet_pton(AF_INET6, address, &a->sin6_addr);
    } else {
      auto* a = reinterpret_cast<sockaddr_in*>(&s);
      a->sin_family = AF_INET;
      inet_pton(AF_INET, address, &a->sin_addr);
    }
    return gateway::AllowList({cidr}).allows(reinterpret_cast<sockaddr*>(&s));
  };
  EXPECT_TRUE(in("10.0.0.0/8", "10.255.1.2"));
  EXPECT_FALSE(in("10.0.0.0/8", "11.0.0.1"));
  EXPECT_FALSE(in("10.0.0.0/8", "127.0.0.1"));
  EXPECT_TRUE(in("127.0.0.1/32", "127.0.0.1"));
  EXPECT_FALSE(in("127.0.0.1/32", "127.0.0.2"));
  EXPECT_TRUE(in("127.0.0.1", "127.0.0.1"));  // a bare address is one host
  EXPECT_TRUE(in("192.168.4.0/22", "192.168.7.255"));
  EXPECT_FALSE(in("192.168.4.0/22", "192.168.8.0"));
  EXPECT_TRUE(in("0.0.0.0/0", "203.0.113.9"));
  EXPECT_TRUE(in("::1/128", "::1"));
  EXPECT_FALSE(in("::1/128", "::2"));
  EXPECT_TRUE(in("fd00::/8", "fd12:3456::1"));
  EXPECT_FALSE(in("::1/128", "127.0.0.1"));            // families differ
  EXPECT_TRUE(in("127.0.0.0/8", "::ffff:127.0.0.5"));  // dual-stack peer
  for (const char* bad : {"10.0.0.0/33", "10.1.0.0/8", "::1/129", "10.0.0/8", "host", "10.0.0.0/",
                          "10.0.0.0/x", "fe80::1%eth0/128", ""}) {
    std::string why;
    EXPECT_FALSE(gateway::parse_cidr(bad, &why)) << bad;
    EXPECT_FALSE(why.empty()) << bad;
  }
  std::string why;
  EXPECT_FALSE(gateway::parse_cidr("10.1.0.0/8", &why));
  EXPECT_NE(why.find("did you mean 10.0.0.0/8"), std::string::npos) << why;

  std::string_view reader, token;
  EXPECT_TRUE(gateway::parse_auth_line("AUTH R1 0123456789abcdef", reader, token));
  EXPECT_EQ(reader, "R1");
  EXPECT_EQ(token, "0123456789abcdef");
  EXPECT_TRUE(gateway::parse_auth_line("AUTH \tR2   tok", reader, token));
  EXPECT_EQ(reader, "R2");
  EXPECT_EQ(token, "tok");
  EXPECT_FALSE(gateway::parse_auth_line("AUTH R1", reader, token));
  EXPECT_FALSE(gateway::parse_auth_line("AUTH R1 a b", reader, token));
  EXPECT_FALSE(gateway::parse_auth_line("AUTHR1 abc", reader, token));
  EXPECT_TRUE(gateway::is_auth_line("AUTH"));
  EXPECT_FALSE(gateway::is_auth_line("AUTHOR,T1,3"));
}

TEST(TcpIngestAccess, AllowListRefusesOtherAddresses) {
  const auto dir = scratch_dir("tcp-allow");
  ReadingsProbe probe(own_domain());
  GatewayProcess ten(dir, "gw-ten", {"--allow", "10.0.0.0/8", "--allow", "::1/128"});
  GatewayProcess loopback(dir, "gw-loopback", {"--allow", "127.0.0.0/8"});
  GatewayProcess host(dir, "gw-host", {"--allow", "127.0.0.2/32"});
  ASSERT_TRUE(ten.ready());
  ASSERT_TRUE(loopback.ready());
  ASSERT_TRUE(host.ready());

  // 127.0.0.1 is outside 10.0.0.0/8 and ::1/128: refused at accept, on both ports.
  for (int i = 0; i < 5; ++i) {
    Client c(ten.text_port);
    ASSERT_TRUE(c.connected());
    c.send("R1,T1,3,1\n");
    EXPECT_TRUE(c.closed_by_server(5)) << i;
  }
  {
    Client c(ten.proto_port);
    c.send(frame("R1", "T1", 3));
    EXPECT_TRUE(c.closed_by_server(5));
  }
  EXPECT_EQ(ten.wait_metric(GatewayProcess::refused("not_allowed"), 6), 6);

  // 127.0.0.0/8 takes both loopback addresses.
  Client a(loopback.text_port), b(loopback.proto_port, "127.0.0.2");
  a.send("R1,T1,3,1\n");
  b.send(frame("R2", "T2", 4));
  EXPECT_EQ(probe.wait_for(loopback.id(), 2), (PublishedSet{{"R1", "T1", 3.0}, {"R2", "T2", 4.0}}));

  // 127.0.0.2/32 takes 127.0.0.2 only.
  Client from1(host.text_port), from2(host.text_port, "127.0.0.2");
  EXPECT_TRUE(from1.closed_by_server(5));
  from2.send("R3,T1,5,1\n");
  EXPECT_EQ(probe.wait_for(host.id(), 1), (PublishedSet{{"R3", "T1", 5.0}}));

  EXPECT_EQ(host.wait_metric(GatewayProcess::refused("not_allowed"), 1), 1);
  EXPECT_EQ(loopback.metric(GatewayProcess::refused("not_allowed")), 0);
  EXPECT_TRUE(probe.wait_for(ten.id(), 1, 0.5).empty());
  EXPECT_EQ(ten.metric("landmarc_detections_in_total{service=\"gateway\"}"), 0);

  // Logged for the first three refusals of an address only.
  const auto log = ten.log();
  EXPECT_EQ(count(log, "refused: address not in --allow"), 3u) << log;
  EXPECT_NE(log.find("further not_allowed refusals from 127.0.0.1 are counted, not logged"),
            std::string::npos)
      << log;
  EXPECT_EQ(ten.stop(), 0);
}

TEST(TcpIngestAccess, ConnectionLimitsPerAddressAndInTotal) {
  const auto dir = scratch_dir("tcp-limits");
  ReadingsProbe probe(own_domain());
  GatewayProcess gw(dir, "gw", {"--max-connections-per-address", "2", "--max-connections", "3"});
  ASSERT_TRUE(gw.ready());
  const auto open = GatewayProcess::open_connections();

  auto a = std::make_unique<Client>(gw.text_port);
  Client b(gw.text_port);
  ASSERT_EQ(gw.wait_metric(open, 2), 2);
  Client third_from_1(gw.text_port);  // a third from 127.0.0.1
  EXPECT_TRUE(third_from_1.closed_by_server(5));
  EXPECT_EQ(gw.wait_metric(GatewayProcess::refused("address_limit"), 1), 1);

  Client c(gw.text_port, "127.0.0.2");  // another address: allowed
  ASSERT_EQ(gw.wait_metric(open, 3), 3);
  // Full, but a reader from a fresh address still gets in: the least
  // recently active connection of the busiest address (a) makes room.
  Client d(gw.text_port, "127.0.0.3");
  EXPECT_TRUE(a->closed_by_server(5));
  EXPECT_EQ(gw.wait_metric(GatewayProcess::refused("evicted"), 1), 1);
  // Now no address holds more than another: a further one is refused.
  Client e(gw.text_port, "127.0.0.2");
  EXPECT_TRUE(e.closed_by_server(5));
  EXPECT_EQ(gw.wait_metric(GatewayProcess::refused("connection_limit"), 1), 1);

  // The connections let in work, and a closed one frees its place.
  b.send("R1,T2,2,1\n");
  c.send("R2,T1,3,1\n");
  d.send("R3,T1,5,1\n");
  EXPECT_EQ(probe.wait_for(gw.id(), 3),
            (PublishedSet{{"R1", "T2", 2.0}, {"R2", "T1", 3.0}, {"R3", "T1", 5.0}}));
  c.close();
  ASSERT_EQ(gw.wait_metric(open, 2), 2);
  Client f(gw.text_port, "127.0.0.2");
  f.send("R1,REF1,4,1\n");
  EXPECT_EQ(probe.wait_for(gw.id(), 4).count({"R1", "REF1", 4.0}), 1u);
  EXPECT_EQ(gw.metric(GatewayProcess::refused("address_limit")), 1);
  EXPECT_EQ(gw.metric(GatewayProcess::refused("connection_limit")), 1);
  EXPECT_EQ(gw.stop(), 0);
}

TEST(TcpIngestAccess, BadConfigurationExitsWithStatus2) {
  const auto dir = scratch_dir("tcp-badconfig");
  Pki pki;
  ASSERT_TRUE(make_pki(dir, pki));
  const std::string secret = "s3cret-token-0123456789";
  struct Case {
    std::string name;
    std::vector<std::string> args;
    std::string expected;  // in the log
  };
  auto tokens = [&](const std::string& name, const std::string& text) {
    write_file(dir / name, text);
    return (dir / name).string();
  };
  const std::vector<Case> cases{
      {"prefix", {"--allow", "10.0.0.0/33"}, "--allow: '10.0.0.0/33' is not a CIDR range"},
      {"hostbits", {"--allow", "10.1.0.0/8"}, "did you mean 10.0.0.0/8"},
      {"address", {"--allow", "127.0.0.1/32", "--allow", "readers"}, "--allow: 'readers'"},
      {"tokens-line",
       {"--tokens", tokens("t1.txt", "# readers\nR1," + secret + "\nR2 " + secret + "\n")},
       "t1.txt:3: expected reader_id,token"},
      {"tokens-short",
       {"--tokens", tokens("t2.txt", "\nR1,short-token\n")},
       "t2.txt:2: the token of reader 'R1' is shorter than 16 characters"},
      {"tokens-reader",
       {"--tokens", tokens("t3.txt", "R9," + secret + "\n")},
       "t3.txt:1: reader 'R9' is not in site"},
      {"tokens-twice",
       {"--tokens", tokens("t4.txt", "R1," + secret + "\nR1," + secret + "x\n")},
       "t4.txt:2: reader 'R1' is listed twice"},
      {"tokens-space",
       {"--tokens", tokens("t5.txt", "R1,s3cret token 0123456789\n")},
       "t5.txt:1: the token of reader 'R1' contains a space"},
      {"tokens-empty", {"--tokens", tokens("t6.txt", "# nobody\n")}, "lists no reader"},
      {"tokens-missing",
       {"--tokens", (dir / "absent.txt").string()},
       "--tokens: cannot read '" + (dir / "absent.txt").string() + "'"},
      {"cert-missing",
       {"--tls-cert", (dir / "absent.pem").string(), "--tls-key", pki.server_key.string()},
       "--tls-cert: cannot read '" + (dir / "absent.pem").string() + "'"},
      {"cert-not-pem",
       {"--tls-cert", (dir / "t1.txt").string(), "--tls-key", pki.server_key.string()},
       "--tls-cert: '" + (dir / "t1.txt").string() + "' is not a usable PEM certificate"},
      {"key-mismatch",
       {"--tls-cert", pki.server_cert.string(), "--tls-key", pki.client_key.string()},
       "--tls-key: '" + pki.client_key.string() + "' does not match the certificate in '" +
           pki.server_cert.string() + "'"},
      {"ca-missing",
       {"--tls-cert", pki.server_cert.string(), "--tls-key", pki.server_key.string(),
        "--tls-client-ca", (dir / "absent-ca.pem").string()},
       "--tls-client-ca: cannot read"},
      {"cert-alone", {"--tls-cert", pki.server_cert.string()}, "--tls-cert and --tls-key"},
  };
  for (const auto& c : cases) {
    std::vector<std::string> args{"--site",         kSite,
                                  "--domain",       std::to_string(own_domain()),
                                  "--qos-profiles", LANDMARC_QOS_FILE,
                                  "--source",       "tcp",
                                  "--listen",       fmt::format("127.0.0.1:{}", free_port())};
    args.insert(args.end(), c.args.begin(), c.args.end());
    const auto log = dir / (c.name + ".log");
    EXPECT_EQ(run(service("landmarc-gateway"), args, log), 2) << c.name;
    const auto text = read_text(log);
    EXPECT_NE(text.find(c.expected), std::string::npos) << c.name << ":\n" << text;
    EXPECT_EQ(text.find(secret), std::string::npos) << c.name << " logged a token:\n" << text;
  }
  const auto log = dir / "not-tcp.log";
  EXPECT_EQ(
      run(service("landmarc-gateway"),
          {"--site", kSite, "--qos-profiles", LANDMARC_QOS_FILE, "--source", "replay", "--readings",
           LANDMARC_FIXTURES "/small-power-readings.csv", "--allow", "10.0.0.0/8"},
          log),
      2);
  EXPECT_NE(read_text(log).find("are not used with --source replay"), std::string::npos)
      << read_text(log);
}

// --- per-reader tokens --------------------------------------------------------

const std::string kTokenR1 = "r1-Secret-0123456789";
const std::string kTokenR3 = "r3-Secret-abcdefghij";

std::string tokens_file(const fs::path& dir) {
  const auto path = dir / "tokens.txt";
  write_file(path, "# reader_id,token\n\nR1, " + kTokenR1 + "\nR3," + kTokenR3 + "\n");
  return path.string();
}

TEST(TcpIngestAuth, TextConnectionsAuthenticateAsOneReader) {
  const auto dir = scratch_dir("tcp-auth-text");
  ReadingsProbe probe(own_domain());
  GatewayProcess gw(dir, "gw", {"--tokens", tokens_file(dir)});
  ASSERT_TRUE(gw.ready());

  Client r1(gw.text_port);
  r1.send("# a comment first\nAUTH R1 " + kTokenR1 + "\nR1,T1,3,1\nR3,T1,4,1\nR1,T2,5,1\n");

  Client wrong_token(gw.text_port), other_readers_token(gw.text_port), no_auth(gw.text_port),
      malformed(gw.text_port), silent(gw.text_port), untokened_reader(gw.text_port);
  wrong_token.send("AUTH R1 " + kTokenR1 + "x\nR1,T1,6,1\n");
  other_readers_token.send("AUTH R3 " + kTokenR1 + "\nR3,T1,6,1\n");
  no_auth.send("R1,T1,7,1\n");
  malformed.send("AUTH R1\nR1,T1,8,1\n");
  untokened_reader.send("AUTH R2 " + kTokenR1 + "\nR2,T1,9,1\n");
  EXPECT_TRUE(wrong_token.closed_by_server(5));
  EXPECT_TRUE(other_readers_token.closed_by_server(5));
  EXPECT_TRUE(no_auth.closed_by_server(5));
  EXPECT_TRUE(malformed.closed_by_server(5));
  EXPECT_TRUE(untokened_reader.closed_by_server(5));
  EXPECT_TRUE(silent.closed_by_server(10)) << "no AUTH within the stall timeout";
  EXPECT_EQ(gw.wait_metric(GatewayProcess::refused("unauthenticated"), 6), 6);

  // The authenticated connection is unaffected, and keeps to its reader.
  r1.send("AUTH R3 " + kTokenR3 + "\nR3,T2,1,1\nR1,REF1,2,1\n");  // a second AUTH changes nothing
  EXPECT_EQ(probe.wait_for(gw.id(), 3),
            (PublishedSet{{"R1", "T1", 3.0}, {"R1", "T2", 5.0}, {"R1", "REF1", 2.0}}));
  EXPECT_EQ(gw.wait_metric(GatewayProcess::rejected("wrong_reader"), 2), 2);
  r1.close();
  EXPECT_EQ(gw.wait_metric(GatewayProcess::open_connections(), 0), 0);  // its tally is logged

  EXPECT_EQ(gw.stop(), 0);
  const auto log = gw.log();
  EXPECT_NE(log.find("authenticated as reader 'R1'"), std::string::npos) << log;
  EXPECT_NE(log.find("authentication not finished within 1 s"), std::string::npos) << log;
  EXPECT_NE(log.find("rejected: 2 wrong reader"), std::string::npos) << log;
  EXPECT_EQ(log.find("Secret-"), std::string::npos) << "a token in the log:\n" << log;
}

TEST(TcpIngestAuth, ProtobufFirstFrameCarriesTheToken) {
  const auto dir = scratch_dir("tcp-auth-proto");
  ReadingsProbe probe(own_domain());
  GatewayProcess gw(dir, "gw", {"--tokens", tokens_file(dir)});
  ASSERT_TRUE(gw.ready());

  Client r3(gw.proto_port);
  r3.send(frame("R3", "T1", 2, kTokenR3) + frame("R3", "T2", 3) + frame("R1", "T2", 4));
  Client no_token(gw.proto_port), wrong_token(gw.proto_port), garbage(gw.proto_port);
  no_token.send(frame("R1", "T1", 5));
  wrong_token.send(frame("R1", "T1", 6, kTokenR3));
  garbage.send(std::string("\x06\x0a\xff\xff\xff\xff\x0f", 7));
  EXPECT_TRUE(no_token.closed_by_server(5));
  EXPECT_TRUE(wrong_token.closed_by_server(5));
  EXPECT_TRUE(garbage.closed_by_server(5));
  EXPECT_EQ(gw.wait_metric(GatewayProcess::refused("unauthenticated"), 3), 3);

  r3.send(frame("R3", "REF2", 7, "a token on a later frame is ignored"));
  EXPECT_EQ(probe.wait_for(gw.id(), 3),
            (PublishedSet{{"R3", "T1", 2.0}, {"R3", "T2", 3.0}, {"R3", "REF2", 7.0}}));
  EXPECT_EQ(gw.wait_metric(GatewayProcess::rejected("wrong_reader"), 1), 1);
  EXPECT_EQ(gw.stop(), 0);
  EXPECT_EQ(gw.log().find("Secret-"), std::string::npos) << gw.log();
}

TEST(TcpIngestAuth, WithoutTokensAuthIsIgnored) {
  // Readers can be given tokens before their gateway checks them.
  const auto dir = scratch_dir("tcp-auth-off");
  ReadingsProbe probe(own_domain());
  GatewayProcess gw(dir, "gw", {});
  ASSERT_TRUE(gw.ready());
  Client text(gw.text_port), proto(gw.proto_port);
  text.send("AUTH R1 " + kTokenR1 + "\nR1,T1,3,1\nR2,T1,4,1\n");
  proto.send(frame("R3", "T2", 5, kTokenR3) + frame("R4", "T2", 6));
  EXPECT_EQ(
      probe.wait_for(gw.id(), 4),
      (PublishedSet{{"R1", "T1", 3.0}, {"R2", "T1", 4.0}, {"R3", "T2", 5.0}, {"R4", "T2", 6.0}}));
  EXPECT_EQ(
      gw.metric("landmarc_detections_rejected_total{service=\"gateway\",cause=\"bad_input\"}"), 0);
  EXPECT_EQ(gw.stop(), 0);
}

// --- TLS -----------------------------------------------------------------------

TEST(TcpIngestTls, BothFramingsOverTlsBesideFailingClients) {
  const auto dir = scratch_dir("tcp-tls");
  Pki pki;
  ASSERT_TRUE(make_pki(dir, pki));
  ReadingsProbe probe(own_domain());
  GatewayProcess gw(dir, "gw",
                    {"--tls-cert", pki.server_cert.string(), "--tls-key", pki.server_key.string()});
  ASSERT_TRUE(gw.ready());

  TlsClient text(gw.text_port, pki.ca);
  ASSERT_TRUE(text.handshake_ok()) << text.error() << gw.log();
  EXPECT_EQ(text.version(), "TLSv1.3");
  TlsClient proto(gw.proto_port, pki.ca, {}, {}, TLS1_2_VERSION);
  ASSERT_TRUE(proto.handshake_ok()) << proto.error() << gw.log();
  EXPECT_EQ(proto.version(), "TLSv1.2");
  ASSERT_TRUE(text.send("R1,T1,3,1\nR1,T2,4,"));  // the line ends in the next record
  ASSERT_TRUE(proto.send(frame("R2", "T2", 4)));

  // Beside them: plain TCP to a TLS port, and a handshake that stops half-way.
  Client plain(gw.text_port), half(gw.proto_port);
  plain.send("R1,T1,9,1\n");
  half.send(std::string("\x16\x03\x01\x00\xc8\x01\x00", 7));  // start of a ClientHello
  EXPECT_TRUE(plain.closed_by_server(5));
  EXPECT_TRUE(half.closed_by_server(10))
      << "a half handshake must be closed after the stall timeout";

  ASSERT_TRUE(text.send("1\nR1,REF1,5,1\n"));
  ASSERT_TRUE(proto.send(frame("R2", "REF1", 6)));
  EXPECT_EQ(probe.wait_for(gw.id(), 5), (PublishedSet{{"R1", "T1", 3.0},
                                                      {"R1", "T2", 4.0},
                                                      {"R1", "REF1", 5.0},
                                                      {"R2", "T2", 4.0},
                                                      {"R2", "REF1", 6.0}}));
  EXPECT_EQ(gw.wait_metric(GatewayProcess::refused("tls_failed"), 2), 2);
  EXPECT_FALSE(text.closed_by_server(0.2));
  EXPECT_FALSE(proto.closed_by_server(0.2));

  // A session that stops in the middle of a TLS record has stalled too.
  TlsClient cut(gw.text_port, pki.ca);
  ASSERT_TRUE(cut.handshake_ok()) << cut.error();
  cut.send_raw(std::string("\x17\x03\x03\x00\x40\x01\x02", 7));
  EXPECT_TRUE(cut.closed_by_server(10)) << "a TLS record cut short must be closed when stalled";

  EXPECT_EQ(gw.stop(), 0);
  const auto log = gw.log();
  EXPECT_NE(log.find("TLS handshake failed"), std::string::npos) << log;
  EXPECT_NE(log.find("TLS handshake not finished within 1 s"), std::string::npos) << log;
  EXPECT_NE(log.find("text lines over TLS"), std::string::npos) << log;
}

TEST(TcpIngestTls, MutualTlsRequiresAClientCertificateFromItsCa) {
  const auto dir = scratch_dir("tcp-mtls");
  Pki pki;
  ASSERT_TRUE(make_pki(dir, pki));
  ReadingsProbe probe(own_domain());
  GatewayProcess gw(dir, "gw",
                    {"--tls-cert", pki.server_cert.string(), "--tls-key", pki.server_key.string(),
                     "--tls-client-ca", pki.ca.string(), "--tokens", tokens_file(dir)});
  ASSERT_TRUE(gw.ready());

  TlsClient good(gw.text_port, pki.ca, pki.client_cert, pki.client_key);
  ASSERT_TRUE(good.handshake_ok()) << good.error() << gw.log();
  ASSERT_TRUE(good.send("AUTH R1 " + kTokenR1 + "\nR1,T1,3,1\n"));

  // Without a certificate, and with one the CA did not sign. With TLS 1.3 the
  // client may finish its side before the gateway refuses it.
  for (const auto& [cert, key] : {std::pair<fs::path, fs::path>{},
                                  std::pair<fs::path, fs::path>{pki.rogue_cert, pki.rogue_key}}) {
    TlsClient bad(gw.text_port, pki.ca, cert, key);
    if (bad.handshake_ok()) {
      bad.send("AUTH R1 " + kTokenR1 + "\nR1,T1,8,1\n");
      EXPECT_TRUE(bad.closed_by_server(5)) << cert;
    }
  }
  EXPECT_EQ(gw.wait_metric(GatewayProcess::refused("tls_failed"), 2), 2);

  ASSERT_TRUE(good.send("R1,T2,4,1\n"));
  EXPECT_EQ(probe.wait_for(gw.id(), 2), (PublishedSet{{"R1", "T1", 3.0}, {"R1", "T2", 4.0}}));
  EXPECT_EQ(gw.stop(), 0);
  const auto log = gw.log();
  EXPECT_NE(log.find("client certificate /CN=R1"), std::string::npos) << log;
  EXPECT_NE(log.find("TLS handshake failed"), std::string::npos) << log;
}

}  // namespace
}  // namespace landmarc::test
