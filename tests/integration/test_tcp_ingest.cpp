// The gateway's TCP ingest as real readers would use it: text lines and
// Protobuf ReaderReport frames on two ports, with malformed, oversized and
// half-sent input from misbehaving clients, which must be rejected or
// disconnected alone while the well-behaved clients' data flows through to
// estimates equal to the offline ones.

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <fstream>
#include <regex>

#include "landmarc/gateway/ingest.hpp"
#include "pipeline_support.hpp"
#include "tcp_support.hpp"

namespace landmarc::test {
namespace {

TEST(TcpIngest, BothFramingsWithMisbehavingClients) {
  namespace fs = std::filesystem;
  const auto dir = scratch_dir("tcp");
  const std::string domain = std::to_string(own_domain());
  const std::string site = LANDMARC_FIXTURES "/small-power.json";
  auto common = [&](const std::string& id) {
    return std::vector<std::string>{"--site", site, "--domain",       domain,
                                    "--id",   id,   "--qos-profiles", LANDMARC_QOS_FILE};
  };
  auto with = [](std::vector<std::string> a, std::vector<std::string> b) {
    a.insert(a.end(), b.begin(), b.end());
    return a;
  };
  const int text_port = free_port(), proto_port = free_port(), http_port = free_port();

  // The detections the good clients send, also written as a CSV for the
  // offline answer. Reader R4 reports as a power-level scan.
  std::vector<std::tuple<double, std::string, std::string, int>> rows;
  const char* readers[] = {"R1", "R2", "R3"};
  const char* tags[] = {"REF1", "REF2", "REF3", "REF4", "REF5", "REF6",
                        "REF7", "REF8", "REF9", "T1",   "T2"};
  for (int t = 0; t < 11; ++t)
    for (int r = 0; r < 3; ++r)
      for (int rep = 0; rep < 2; ++rep)
        rows.emplace_back(1.0 + rep * 3 + r * 0.1, readers[r], tags[t],
                          1 + (t * 3 + r * 5 + rep) % 8);
  // The scan of R4 at t = 5: REF1 and T1 heard from range 2 up, the rest from 5 up.
  ingest::ReaderReport scan_report;
  scan_report.set_reader_id("R4");
  scan_report.set_time_s(5.0);
  for (std::uint32_t level = 2; level <= 8; ++level) {
    auto* s = scan_report.add_scan();
    s->set_power_level(level);
    s->add_tag_ids("REF1");
    s->add_tag_ids("T1");
    if (level >= 5)
      for (const char* t : {"REF2", "REF3", "REF4", "REF5", "REF6", "REF7", "REF8", "REF9", "T2"})
        s->add_tag_ids(t);
  }
  for (const char* t : {"REF1", "T1"}) rows.emplace_back(5.0, "R4", t, 2);
  for (const char* t : {"REF2", "REF3", "REF4", "REF5", "REF6", "REF7", "REF8", "REF9", "T2"})
    rows.emplace_back(5.0, "R4", t, 5);
  rows.emplace_back(25.0, "R1", "REF1", 1);  // moves the watermark past window 0
  {
    std::ofstream csv(dir / "sent.csv");
    csv << "time_s,reader_id,tag_id,value\n";
    for (const auto& [t, r, tag, v] : rows) csv << fmt::format("{},{},{},{}\n", t, r, tag, v);
  }
  ASSERT_EQ(run(LANDMARC_CLI,
                {"locate", "--site", site, "--readings", (dir / "sent.csv").string(), "--window",
                 "10", "--out", (dir / "offline.csv").string()},
                dir / "locate.log"),
            0);
  const auto expected = read_estimates(dir / "offline.csv").estimates.size();
  ASSERT_EQ(expected, 2u);

  Process aggregator(service("landmarc-aggregator"), with(common("agg"), {"--window", "10"}),
                     dir / "agg.log");
  Process locator(service("landmarc-locator"), common("loc"), dir / "loc.log");
  Process recorder(
      LANDMARC_RECORDER,
      {"--domain", domain, "--qos-profiles", LANDMARC_QOS_FILE, "--out",
       (dir / "online.csv").string(), "--expect", std::to_string(expected), "--timeout", "60"},
      dir / "recorder.log");
  Process gateway(
      service("landmarc-gateway"),
      with(common("gw"),
           {"--source", "tcp", "--listen", fmt::format("127.0.0.1:{}", text_port), "--listen-proto",
            fmt::format("127.0.0.1:{}", proto_port), "--stall-timeout", "1", "--max-frame-bytes",
            "4096", "--max-line-bytes", "256", "--log-level", "debug",
            // The detections carry the CSV's times, far from the wall clock.
            "--max-clock-skew", "1e10", "--http-port", std::to_string(http_port)}),
      dir / "gw.log");
  ASSERT_TRUE(wait_for_log(gateway, fmt::format("port {}", proto_port), 20)) << gateway.log();
  // Readings are VOLATILE: what is sent before the aggregator has matched
  // is lost, and the windows it reaches are withheld.
  ASSERT_TRUE(wait_healthy(http_port, 30)) << gateway.log();

  Client text(text_port), proto(proto_port);
  ASSERT_TRUE(text.connected());
  ASSERT_TRUE(proto.connected());

  // Misbehaving clients first; each is dealt with alone.
  Client oversized_frame(proto_port);
  oversized_frame.send(std::string("\xa0\x8d\x06", 3));  // length 100000 > 4096
  EXPECT_TRUE(oversized_frame.closed_by_server(5));
  Client oversized_line(text_port);
  oversized_line.send(std::string(300, 'x'));
  EXPECT_TRUE(oversized_line.closed_by_server(5));
  Client stalled(proto_port);
  stalled.send(std::string("\x32", 1) + std::string(10, '\x0a'));  // 10 of 50 bytes, then nothing
  Client half_then_gone(text_port);
  half_then_gone.send("R1,T1,");
  half_then_gone.close();

  // Good clients, with some bad input mixed in on the same connections.
  std::string lines, frames;
  std::size_t n = 0;
  for (const auto& [t, r, tag, v] : rows) {
    if (t > 20) continue;
    if (r == "R4") continue;  // sent as the scan below
    if (n++ % 2 == 0) {
      lines += fmt::format("{},{},{},{}\r\n", r, tag, v, t);
    } else {
      ingest::ReaderReport report;
      report.set_reader_id(r);
      auto* d = report.add_detections();
      d->set_tag_id(tag);
      d->set_value(v);
      d->set_time_s(t);
      gateway::append_frame(report, frames);
    }
  }
  text.send("garbage\nR1,T1,notanumber,1\nR9,T1,3,1\nR9,T2,3,1\nR1,,3,1\n# a comment\n\n");
  std::string bad_frame("\x0a\xff\xff\xff\xff\x0f", 6);  // field 1 claims more bytes than exist
  proto.send(std::string(1, static_cast<char>(bad_frame.size())) + bad_frame);
  // Split mid-frame and mid-line: half-sent input that is completed later.
  text.send(lines.substr(0, lines.size() / 2 + 3));
  proto.send(frames.substr(0, frames.size() / 2 + 1));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  text.send(lines.substr(lines.size() / 2 + 3));
  proto.send(frames.substr(frames.size() / 2 + 1));
  std::string scan_frame;
  gateway::append_frame(scan_report, scan_frame);
  proto.send(scan_frame);
  EXPECT_TRUE(stalled.closed_by_server(10)) << "a stalled half frame must close its connection";
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  text.send("R1,REF1,1,25\n");

  ASSERT_EQ(recorder.wait(std::chrono::seconds(60)), std::optional<int>(0))
      << recorder.log() << gateway.log() << aggregator.log();
  expect_same_estimates(dir / "offline.csv", dir / "online.csv");

  text.close();
  proto.close();
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_EQ(gateway.stop(), 0);
  const auto log = gateway.log();
  EXPECT_EQ(count(log, "reader 'R9' is not in site"), 1u) << log;
  EXPECT_NE(log.find("frame larger than 4096 bytes"), std::string::npos) << log;
  EXPECT_NE(log.find("line longer than 256 bytes"), std::string::npos) << log;
  EXPECT_NE(log.find("a frame or line not complete within 1 s"), std::string::npos) << log;
  EXPECT_NE(log.find("closed by peer in the middle of a frame"), std::string::npos) << log;
  // Per-connection tallies of the two good clients.
  EXPECT_NE(log.find("rejected: 1 missing field, 1 bad value, 1 bad id, 2 unknown reader"),
            std::string::npos)
      << log;
  EXPECT_NE(log.find("rejected: 1 malformed frame"), std::string::npos) << log;
}

}  // namespace
}  // namespace landmarc::test
