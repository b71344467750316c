// The TCP ingest's security boundary without sockets: one connection over an
// in-memory transport (authentication, framing, timeouts, the live-ingest
// checks) and the listener's admission rules. Time is passed in; no sleeps.

#include <arpa/inet.h>
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>

#include <deque>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "landmarc/gateway/admission.hpp"
#include "landmarc/gateway/tcp_connection.hpp"

namespace landmarc::gateway {
namespace {

using namespace std::chrono_literals;

Site power_site() {
  Site s;
  s.name = "unit";
  s.signal = SignalKind::PowerLevel;
  s.missing_value = 9;
  s.readers = {{"R1", std::nullopt}, {"R2", std::nullopt}};
  s.reference_tags = {{"REF1", Vec3(0, 0, 0), {}, 0}, {"REF2", Vec3(1, 0, 0), {}, 0}};
  s.index();
  return s;
}

// Bytes a test queues for the connection to read; `closed` once the peer
// has gone.
struct Wire {
  std::deque<std::string> chunks;
  bool closed = false;
  int handshake_waits = 0;  // WantRead this many times before the handshake is done
};

class MemoryTransport final : public Transport {
 public:
  explicit MemoryTransport(Wire& wire) : wire_(wire) {}
  Status handshake() override {
    if (wire_.handshake_waits > 0) return --wire_.handshake_waits, Status::WantRead;
    return Status::Ok;
  }
  Status read(char* buf, std::size_t size, std::size_t& got) override {
    if (wire_.chunks.empty()) return wire_.closed ? Status::Closed : Status::WantRead;
    auto& front = wire_.chunks.front();
    got = std::min(size, front.size());
    std::copy_n(front.data(), got, buf);
    front.erase(0, got);
    if (front.empty()) wire_.chunks.pop_front();
    return Status::Ok;
  }
  const std::string& error() const override { return error_; }
  std::string describe() const override { return "memory"; }

 private:
  Wire& wire_;
  std::string error_;
};

struct Collected final : DetectionSink {
  std::vector<RawDetection> got;
  void add(std::uint32_t reader, std::string_view tag, double value, double time_s) override {
    got.push_back({reader, std::string(tag), value, time_s});
  }
};

constexpr double kWall = 1'700'000'000.0;  // the receive clock in these tests

class ConnectionTest : public ::testing::Test {
 protected:
  ConnectionTest() : site_(power_site()), ingest_(site_, counters_, 10.0) {
    policy_.stall_timeout = 5s;
    policy_.idle_timeout = 60s;
  }
  TcpConnection& open(bool proto = false) {
    connection_ = std::make_unique<TcpConnection>(std::make_unique<MemoryTransport>(wire_), proto,
                                                  "10.0.0.9:5000", policy_, ingest_, t0_);
    return *connection_;
  }
  TcpConnection::Next send(const std::string& bytes, Clock::duration at = 0s) {
    wire_.chunks.push_back(bytes);
    return connection_->service(sink_, t0_ + at, kWall);
  }
  std::uint64_t rejected(Reject r) const { return counters_.rejected_for(r); }

  Site site_;
  GatewayCounters counters_;
  LiveIngest ingest_;
  ConnectionPolicy policy_;
  Wire wire_;
  Collected sink_;
  Clock::time_point t0_ = Clock::now();
  std::unique_ptr<TcpConnection> connection_;
};

TEST_F(ConnectionTest, TextLinesInPiecesAndTheReceiveTimeWhenNoneIsSent) {
  open();
  EXPECT_EQ(send("R1,T1,3,1700000000.5\nR2,T"), TcpConnection::Next::Read);
  EXPECT_EQ(send("2,4\r\n"), TcpConnection::Next::Read);
  ASSERT_EQ(sink_.got.size(), 2u);
  EXPECT_EQ(sink_.got[0].time_s, 1700000000.5);
  EXPECT_EQ(sink_.got[1].reader, 1u);
  EXPECT_EQ(sink_.got[1].tag_id, "T2");
  EXPECT_EQ(sink_.got[1].time_s, kWall);
  EXPECT_EQ(connection_->accepted(), 2u);
}

TEST_F(ConnectionTest, EventTimesBeyondTheClockSkewAreRejectedBothWays) {
  open();
  send(fmt::format("R1,T1,3,1e15\nR1,T1,3,-1e300\nR1,T1,3,{}\nR1,T1,3,{}\nR1,T1,3,{}\n", kWall + 11,
                   kWall - 11, kWall + 9.5));
  ASSERT_EQ(sink_.got.size(), 1u);
  EXPECT_EQ(sink_.got[0].time_s, kWall + 9.5);
  EXPECT_EQ(rejected(Reject::ClockSkew), 4u);
  EXPECT_EQ(counters_.rejected.load(), 4u);
}

TEST_F(ConnectionTest, ValuesOutsideThePhysicalRangeAreRejected) {
  open();
  send("R1,T1,1e308\nR1,T1,0\nR1,T1,9\nR1,T1,-3\nR1,T1,8\nR1,T1,1\n");
  EXPECT_EQ(sink_.got.size(), 2u);
  EXPECT_EQ(rejected(Reject::OutOfRange), 4u);
}

TEST_F(ConnectionTest, ProtobufReportsKeepTheGoodDetectionsOfAReport) {
  open(/*proto=*/true);
  ingest::ReaderReport report;
  report.set_reader_id("R2");
  report.set_time_s(kWall);
  for (double v : {3.0, 1e308, 5.0}) {
    auto* d = report.add_detections();
    d->set_tag_id("T1");
    d->set_value(v);
  }
  report.add_detections()->set_tag_id("T9");
  report.mutable_detections(3)->set_value(2);
  report.mutable_detections(3)->set_time_s(1e15);
  std::string bytes;
  append_frame(report, bytes);
  send(bytes);
  ASSERT_EQ(sink_.got.size(), 2u);
  EXPECT_EQ(sink_.got[1].value, 5.0);
  EXPECT_EQ(rejected(Reject::OutOfRange), 1u);
  EXPECT_EQ(rejected(Reject::ClockSkew), 1u);
}

TEST_F(ConnectionTest, AHalfLineIsClosedAfterTheStallTimeout) {
  open();
  send("R1,T1,3");
  EXPECT_FALSE(connection_->check_timeouts(t0_ + 5s));
  EXPECT_TRUE(connection_->check_timeouts(t0_ + 5s + 1ms));
  EXPECT_EQ(rejected(Reject::Truncated), 1u);
  EXPECT_FALSE(connection_->refusal());
}

TEST_F(ConnectionTest, ADripOfOneByteASecondIsClosedThoughItKeepsSending) {
  open();
  const std::string line = "R1,T1,3,1700000000\n";
  bool closed = false;
  for (std::size_t i = 0; i < line.size() && !closed; ++i) {
    send(line.substr(i, 1), std::chrono::seconds(i));
    closed = connection_->check_timeouts(t0_ + std::chrono::seconds(i) + 500ms);
  }
  EXPECT_TRUE(closed);
  EXPECT_TRUE(sink_.got.empty());
}

TEST_F(ConnectionTest, CompleteLinesKeepAConnectionOpenAndSilenceClosesIt) {
  open();
  send("R1,T1,3\n", 50s);
  EXPECT_FALSE(connection_->check_timeouts(t0_ + 100s));
  EXPECT_TRUE(connection_->check_timeouts(t0_ + 110s + 1ms));
  ASSERT_TRUE(connection_->refusal());
  EXPECT_EQ(*connection_->refusal(), Refusal::Idle);
}

TEST_F(ConnectionTest, AConnectionThatNeverSendsIsClosedAsIdle) {
  open();
  EXPECT_FALSE(connection_->check_timeouts(t0_ + 60s));
  EXPECT_TRUE(connection_->check_timeouts(t0_ + 61s));
  EXPECT_EQ(*connection_->refusal(), Refusal::Idle);
}

TEST_F(ConnectionTest, APeerThatLeavesMidLineIsCountedTruncated) {
  open();
  wire_.closed = true;
  EXPECT_EQ(send("R1,T1"), TcpConnection::Next::Closed);
  EXPECT_EQ(rejected(Reject::Truncated), 1u);
  EXPECT_EQ(connection_->why(), "closed by peer in the middle of a frame");
}

TEST_F(ConnectionTest, AnOversizedLineClosesTheConnection) {
  policy_.max_line_bytes = 16;
  open();
  EXPECT_EQ(send(std::string(17, 'x')), TcpConnection::Next::Closed);
  EXPECT_EQ(connection_->why(), "line longer than 16 bytes");
}

class AuthTest : public ConnectionTest {
 protected:
  AuthTest() {
    const auto path =
        std::filesystem::temp_directory_path() / fmt::format("landmarc-tokens-{}.csv", ::getpid());
    std::ofstream(path) << "R1,token-of-reader-one\nR2,token-of-reader-two\n";
    tokens_ = TokenTable::load(path.string(), site_);
    std::filesystem::remove(path);
    policy_.tokens = &tokens_;
  }
  TokenTable tokens_;
};

TEST_F(AuthTest, ADetectionBeforeAuthIsRefused) {
  open();
  EXPECT_EQ(send("R1,T1,3\n"), TcpConnection::Next::Closed);
  EXPECT_EQ(*connection_->refusal(), Refusal::Unauthenticated);
  EXPECT_TRUE(sink_.got.empty());
}

TEST_F(AuthTest, AWrongTokenIsRefused) {
  open();
  EXPECT_EQ(send("AUTH R1 token-of-reader-two\n"), TcpConnection::Next::Closed);
  EXPECT_EQ(*connection_->refusal(), Refusal::Unauthenticated);
}

TEST_F(AuthTest, AnAuthenticatedConnectionReportsOnlyItsOwnReader) {
  open();
  send("AUTH R1 token-of-reader-one\nR1,T1,3\nR2,T1,3\n");
  EXPECT_EQ(sink_.got.size(), 1u);
  EXPECT_EQ(rejected(Reject::WrongReader), 1u);
  EXPECT_FALSE(connection_->closed());
}

TEST_F(AuthTest, NoAuthWithinTheStallTimeoutIsRefused) {
  open();
  EXPECT_FALSE(connection_->check_timeouts(t0_ + 5s));
  EXPECT_TRUE(connection_->check_timeouts(t0_ + 6s));
  EXPECT_EQ(*connection_->refusal(), Refusal::Unauthenticated);
}

TEST_F(ConnectionTest, AHandshakeThatNeverEndsIsRefusedAsTlsFailed) {
  policy_.tls = true;
  wire_.handshake_waits = 1000;
  open();
  EXPECT_EQ(send(""), TcpConnection::Next::Read);
  EXPECT_TRUE(connection_->check_timeouts(t0_ + 6s));
  EXPECT_EQ(*connection_->refusal(), Refusal::TlsFailed);
}

TEST_F(ConnectionTest, UnknownReaderIdsReachTheLogEscaped) {
  std::ostringstream log;
  auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(log);
  auto previous = spdlog::default_logger();
  spdlog::set_default_logger(std::make_shared<spdlog::logger>("capture", sink));
  open();
  send("R\x1b[2J\rX,T1,3\n");
  spdlog::set_default_logger(previous);
  EXPECT_EQ(rejected(Reject::UnknownReader), 1u);
  const auto text = log.str();
  EXPECT_NE(text.find("R\\x1b[2J\\x0dX"), std::string::npos) << text;
  EXPECT_EQ(text.find('\x1b'), std::string::npos);
}

// --- admission -----------------------------------------------------------------

sockaddr_in v4(const char* address) {
  sockaddr_in a{};
  a.sin_family = AF_INET;
  ::inet_pton(AF_INET, address, &a.sin_addr);
  return a;
}

TEST(Admission, PerAddressLimitThenTotalLimit) {
  Admission adm(AllowList{}, 4, 2);
  auto try_open = [&](const char* address) {
    const auto a = v4(address);
    auto d = adm.decide(reinterpret_cast<const sockaddr*>(&a), address);
    if (!d.refusal) {
      if (!d.evict_from.empty()) adm.closed(d.evict_from);
      adm.opened(address);
    }
    return d;
  };
  EXPECT_FALSE(try_open("10.0.0.1").refusal);
  EXPECT_FALSE(try_open("10.0.0.1").refusal);
  EXPECT_EQ(*try_open("10.0.0.1").refusal, Refusal::AddressLimit);
  EXPECT_FALSE(try_open("10.0.0.2").refusal);
  EXPECT_FALSE(try_open("10.0.0.2").refusal);
  // Full, with two addresses holding two each: a new address gets in, and
  // one of the busiest addresses' connections makes room.
  const auto d = try_open("10.0.0.3");
  EXPECT_FALSE(d.refusal);
  EXPECT_EQ(d.evict_from, "10.0.0.1");
  EXPECT_EQ(adm.open(), 4u);
  // Now 1, 2, 1 from .1, .2, .3: .2 is at its own limit, and .1 may push
  // out one of .2's.
  EXPECT_EQ(try_open("10.0.0.2").refusal, Refusal::AddressLimit);
  EXPECT_EQ(try_open("10.0.0.1").evict_from, "10.0.0.2");
  EXPECT_EQ(*try_open("10.0.0.1").refusal, Refusal::AddressLimit);
}

TEST(Admission, AFreshAddressAlwaysGetsIn) {
  // However the slots are spread over other addresses.
  for (std::size_t per : {1u, 2u, 16u}) {
    Admission adm(AllowList{}, 32, per);
    const std::size_t addresses = (32 + per - 1) / per;
    for (std::size_t i = 0; adm.open() < 32; ++i) {
      const auto name = fmt::format("10.1.0.{}", i % addresses);
      const auto a = v4(name.c_str());
      if (!adm.decide(reinterpret_cast<const sockaddr*>(&a), name).refusal) adm.opened(name);
    }
    const auto fresh = v4("192.168.7.7");
    const auto d = adm.decide(reinterpret_cast<const sockaddr*>(&fresh), "192.168.7.7");
    EXPECT_FALSE(d.refusal) << per;
    EXPECT_FALSE(d.evict_from.empty()) << per;
  }
}

TEST(Admission, TheAllowListComesFirst) {
  Admission adm(AllowList({"10.0.0.0/8"}), 4, 2);
  const auto a = v4("192.168.0.1");
  EXPECT_EQ(*adm.decide(reinterpret_cast<const sockaddr*>(&a), "192.168.0.1").refusal,
            Refusal::NotAllowed);
}

}  // namespace
}  // namespace landmarc::gateway
