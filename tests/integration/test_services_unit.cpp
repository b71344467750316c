// Unit tests of the services' DDS-free parts: TCP ingest decoding, the
// aggregator's event-time windows, the locator's shard hash.

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <CLI/CLI.hpp>

#include "landmarc/aggregator/aggregator.hpp"
#include "landmarc/aggregator/windows.hpp"
#include "landmarc/gateway/ingest.hpp"
#include "landmarc/locator_service/locator_service.hpp"
#include "landmarc/signals.hpp"

namespace landmarc {
namespace {

Site two_reader_site() {
  Site s;
  s.name = "unit";
  s.signal = SignalKind::PowerLevel;
  s.missing_value = 9;
  s.readers = {{"R1", std::nullopt}, {"R2", std::nullopt}};
  s.reference_tags = {{"REF1", Vec3(0, 0, 0), {}, 0}, {"REF2", Vec3(1, 0, 0), {}, 0}};
  s.index();
  return s;
}

TEST(TextLine, ParsesFieldsAndDefaultsTheTime) {
  const Site site = two_reader_site();
  gateway::RawDetection d;
  EXPECT_EQ(gateway::parse_text_line("R2, T7 ,3,12.5", site, 99, d), gateway::Reject::None);
  EXPECT_EQ(d.reader, 1u);
  EXPECT_EQ(d.tag_id, "T7");
  EXPECT_EQ(d.value, 3);
  EXPECT_EQ(d.time_s, 12.5);
  EXPECT_EQ(gateway::parse_text_line("R1,T7,4", site, 99, d), gateway::Reject::None);
  EXPECT_EQ(d.time_s, 99);
}

TEST(TextLine, RejectsEachKindOfBadLine) {
  const Site site = two_reader_site();
  gateway::RawDetection d;
  std::string unknown;
  using gateway::Reject;
  EXPECT_EQ(gateway::parse_text_line("R1,T1", site, 0, d), Reject::MissingField);
  EXPECT_EQ(gateway::parse_text_line("R1,T1,1,2,3", site, 0, d), Reject::MissingField);
  EXPECT_EQ(gateway::parse_text_line("R1,T1,nan", site, 0, d), Reject::BadValue);
  EXPECT_EQ(gateway::parse_text_line("R1,T1,1,inf", site, 0, d), Reject::BadTime);
  EXPECT_EQ(gateway::parse_text_line("R1,,1", site, 0, d), Reject::EmptyId);
  EXPECT_EQ(gateway::parse_text_line("R1," + std::string(65, 'x') + ",1", site, 0, d),
            Reject::EmptyId);
  EXPECT_EQ(gateway::parse_text_line("RX,T1,1", site, 0, d, &unknown), Reject::UnknownReader);
  EXPECT_EQ(unknown, "RX");
}

TEST(Frames, SplitsVarintFramesAcrossArbitraryChunks) {
  ingest::ReaderReport a, b;
  a.set_reader_id("R1");
  b.set_reader_id(std::string(200, 'y'));  // a two-byte length prefix
  std::string stream;
  gateway::append_frame(a, stream);
  gateway::append_frame(b, stream);
  gateway::FrameSplitter split(4096);
  std::vector<std::string> frames;
  std::string f;
  for (char c : stream) {
    split.append(std::string_view(&c, 1));
    while (split.next(f) == gateway::FrameSplitter::Status::Frame) frames.push_back(f);
  }
  ASSERT_EQ(frames.size(), 2u);
  ingest::ReaderReport back;
  ASSERT_TRUE(back.ParseFromString(frames[1]));
  EXPECT_EQ(back.reader_id(), b.reader_id());
  EXPECT_EQ(split.buffered(), 0u);
}

TEST(Frames, OversizedAndBadPrefixesAreFinal) {
  gateway::FrameSplitter split(100);
  std::string f;
  split.append(std::string("\x65", 1));  // 101
  EXPECT_EQ(split.next(f), gateway::FrameSplitter::Status::Oversized);
  gateway::FrameSplitter bad(100);
  bad.append(std::string(6, '\xff'));
  EXPECT_EQ(bad.next(f), gateway::FrameSplitter::Status::BadLength);
}

TEST(Lines, OversizedLineIsDetectedBeforeItsEnd) {
  gateway::LineSplitter split(8);
  std::string line;
  split.append("abc\r\n12345");
  EXPECT_EQ(split.next(line), gateway::LineSplitter::Status::Line);
  EXPECT_EQ(line, "abc");
  EXPECT_EQ(split.next(line), gateway::LineSplitter::Status::NeedMore);
  split.append("6789");
  EXPECT_EQ(split.next(line), gateway::LineSplitter::Status::Oversized);
}

TEST(PowerScan, EachTagGetsTheShortestRangeThatHeardIt) {
  const Site site = two_reader_site();
  ingest::ReaderReport r;
  r.set_reader_id("R2");
  r.set_time_s(30);
  for (std::uint32_t level : {5u, 3u, 8u}) {
    auto* s = r.add_scan();
    s->set_power_level(level);
    s->add_tag_ids("A");
    if (level == 8) s->add_tag_ids("B");
  }
  std::vector<gateway::RawDetection> out;
  ASSERT_EQ(gateway::decode_report(r, site, 0, out), gateway::Reject::None);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(out[0].tag_id, "A");
  EXPECT_EQ(out[0].value, 3);
  EXPECT_EQ(out[1].tag_id, "B");
  EXPECT_EQ(out[1].value, 8);
  EXPECT_EQ(out[0].time_s, 30);
  r.mutable_scan(0)->set_power_level(9);
  out.clear();
  EXPECT_EQ(gateway::decode_report(r, site, 0, out), gateway::Reject::BadPowerLevel);
  EXPECT_TRUE(out.empty());
}

TEST(TumblingWindows, MatchesTheOfflineWindowsAndCountsLateReadings) {
  std::vector<Reading> readings{
      {0.5, 0, 0, 2}, {1.5, 1, 2, 4}, {0.7, 0, 0, 3}, {2.2, 0, 1, 5}, {3.9, 1, 2, 1}};
  // In event-time order, as the gateway replays them.
  std::stable_sort(readings.begin(), readings.end(),
                   [](const Reading& a, const Reading& b) { return a.time_s < b.time_s; });
  aggregator::TumblingWindows tw(2, 9, 1.0, 0.0);
  std::vector<WindowSignals> online;
  for (const auto& r : readings) {
    tw.add(r.tag, r.reader, r.value, r.time_s);
    for (auto& w : tw.close()) online.push_back(std::move(w));
  }
  EXPECT_FALSE(tw.add(0, 0, 1, 0.2));  // window 0 closed long ago
  EXPECT_EQ(tw.late(), 1u);
  for (auto& w : tw.close(true)) online.push_back(std::move(w));
  const auto offline = window_signals(readings, 2, 9, 1.0);
  ASSERT_EQ(online.size(), offline.size());
  for (std::size_t i = 0; i < online.size(); ++i) {
    EXPECT_EQ(online[i].index, offline[i].index);
    EXPECT_EQ(online[i].start_s, offline[i].start_s);
    EXPECT_EQ(online[i].tags, offline[i].tags);
    EXPECT_EQ(online[i].vectors, offline[i].vectors);
  }
}

TEST(TumblingWindows, ReusedWindowStorageGivesTheOfflineBitsOverManyWindows) {
  // Two windows open at a time (grace), tags in any order and reused
  // storage of closed windows: still the offline means, bit for bit.
  std::vector<Reading> readings;
  std::uint64_t x = 12345;
  auto next = [&x] { return x = x * 6364136223846793005ull + 1442695040888963407ull; };
  for (int i = 0; i < 4000; ++i) {
    const double t = i * 0.0025 + static_cast<double>(next() >> 40) * 1e-9;
    readings.push_back({t, static_cast<std::uint32_t>(next() % 3),
                        static_cast<std::uint32_t>(next() % 50),
                        -40.0 - static_cast<double>(next() % 1000) / 7.0});
  }
  std::stable_sort(readings.begin(), readings.end(),
                   [](const Reading& a, const Reading& b) { return a.time_s < b.time_s; });
  aggregator::TumblingWindows tw(3, -110, 0.5, 0.3);
  std::vector<WindowSignals> online;
  for (const auto& r : readings) {
    ASSERT_TRUE(tw.add(r.tag, r.reader, r.value, r.time_s));
    for (auto& w : tw.close()) online.push_back(std::move(w));
  }
  for (auto& w : tw.close(true)) online.push_back(std::move(w));
  const auto offline = window_signals(readings, 3, -110, 0.5);
  ASSERT_EQ(online.size(), offline.size());
  ASSERT_GT(online.size(), 10u);
  for (std::size_t i = 0; i < online.size(); ++i) {
    EXPECT_EQ(online[i].index, offline[i].index);
    EXPECT_EQ(online[i].tags, offline[i].tags);
    EXPECT_EQ(online[i].vectors, offline[i].vectors);
  }
}

TEST(TumblingWindows, TimesWithoutAWindowNumberAreRejectedAndCounted) {
  aggregator::TumblingWindows tw(1, 9, 1.0, 0.0);
  EXPECT_TRUE(tw.add(0, 0, 2, 0.5));
  EXPECT_FALSE(tw.add(0, 0, 2, 1e308));
  EXPECT_FALSE(tw.add(0, 0, 2, -1e300));
  EXPECT_EQ(tw.out_of_range(), 2u);
  EXPECT_EQ(tw.late(), 0u);
  // The rejected times did not move the watermark: window 0 is still open.
  EXPECT_TRUE(tw.close().empty());
  EXPECT_TRUE(tw.add(0, 0, 4, 1.5));
  const auto closed = tw.close();
  ASSERT_EQ(closed.size(), 1u);
  EXPECT_EQ(closed[0].index, 0);
  EXPECT_EQ(closed[0].vectors(0, 0), 2.0);
}

TEST(AggregatorOptions, RangeErrorsNameTheRuleNotTheLargestDouble) {
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"--window", "0"}, {"--grace", "-1"}}) {
    CLI::App app;
    aggregator::AggregatorOptions o;
    aggregator::add_aggregator_options(app, o);
    std::vector<std::string> reversed(args.rbegin(), args.rend());  // CLI11 parses back to front
    try {
      app.parse(reversed);
      FAIL() << "accepted " << args[0] << " " << args[1];
    } catch (const CLI::ValidationError& e) {
      const std::string what = e.what();
      EXPECT_LT(what.size(), 120u) << what;
      EXPECT_NE(what.find("got " + args[1]), std::string::npos) << what;
    }
  }
}

TEST(TumblingWindows, GraceKeepsAWindowOpenForSlightlyLateData) {
  aggregator::TumblingWindows tw(1, 9, 1.0, 0.5);
  tw.add(0, 0, 2, 0.5);
  tw.add(0, 0, 2, 1.2);
  EXPECT_TRUE(tw.close().empty());  // watermark 0.7 < 1
  EXPECT_TRUE(tw.add(0, 0, 4, 0.9));
  tw.add(0, 0, 2, 1.6);
  auto closed = tw.close();
  ASSERT_EQ(closed.size(), 1u);
  EXPECT_EQ(closed[0].vectors(0, 0), 3.0);
}

TEST(SlidingWindows, MeanOverTheLastWSecondsOfEventTime) {
  aggregator::SlidingWindows sw(2, -110, 10.0);
  Eigen::VectorXd v(2);
  sw.add(0, 0, -50, 1);
  sw.add(0, 0, -60, 5);
  ASSERT_TRUE(sw.vector(0, v));
  EXPECT_EQ(v[0], -55);
  EXPECT_EQ(v[1], -110);
  sw.add(1, 1, -70, 12);  // now = 12: the reading at 1 is out
  double newest = 0;
  ASSERT_TRUE(sw.vector(0, v, &newest));
  EXPECT_EQ(v[0], -60);
  EXPECT_EQ(newest, 5);
  sw.add(1, 1, -70, 30);
  EXPECT_FALSE(sw.vector(0, v));
}

TEST(Shards, HashIsStableAndSplitsTags) {
  // FNV-1a 64 of "T1": a fixed value, so every instance agrees.
  EXPECT_EQ(locator_service::shard_hash(""), 0xcbf29ce484222325ull);
  EXPECT_EQ(locator_service::shard_hash("a"), 0xaf63dc4c8601ec8cull);
  std::size_t per_shard[3] = {};
  for (int i = 0; i < 300; ++i)
    ++per_shard[locator_service::shard_hash("TAG" + std::to_string(i)) % 3];
  for (auto n : per_shard) EXPECT_GT(n, 60u);
  EXPECT_EQ(locator_service::parse_shard("2/3"), std::make_pair(2u, 3u));
  EXPECT_THROW(locator_service::parse_shard("3/3"), dds::ConfigError);
  EXPECT_THROW(locator_service::parse_shard("x"), dds::ConfigError);
}

// A big site's tags are spread over several locations writers, evenly also
// within one shard (whose tags agree on shard_hash modulo the shard count).
TEST(LocationsWriters, CountFollowsTheTagsAndEveryShardSpreadsEvenly) {
  using locator_service::LocationsWriters;
  EXPECT_EQ(LocationsWriters::count_for(8, 0), 1);
  EXPECT_EQ(LocationsWriters::count_for(0, 0), 1);
  EXPECT_EQ(LocationsWriters::count_for(12'500, 0), 1);
  EXPECT_EQ(LocationsWriters::count_for(12'501, 0), 2);
  EXPECT_EQ(LocationsWriters::count_for(100'000, 0), 8);
  EXPECT_EQ(LocationsWriters::count_for(10'000'000, 0), LocationsWriters::kMaxWriters);
  EXPECT_EQ(LocationsWriters::count_for(100'000, 3), 3);
  EXPECT_EQ(LocationsWriters::count_for(8, 99), LocationsWriters::kMaxWriters);
  for (std::uint64_t shards : {1u, 2u, 4u}) {
    std::size_t per_writer[8] = {};
    std::size_t in_shard = 0;
    for (int i = 0; i < 40'000; ++i) {
      const std::string id = fmt::format("pallet-{:06}", i);
      if (locator_service::shard_hash(id) % shards != 0) continue;
      ++in_shard;
      const auto w = LocationsWriters::writer_of(id, 8);
      ASSERT_LT(w, 8u);
      ASSERT_EQ(w, LocationsWriters::writer_of(id, 8));  // always the same writer
      ++per_writer[w];
    }
    for (auto n : per_writer)
      EXPECT_NEAR(static_cast<double>(n), in_shard / 8.0, in_shard / 40.0) << shards << " shard(s)";
  }
  EXPECT_EQ(LocationsWriters::writer_of("T1", 1), 0u);
}

}  // namespace
}  // namespace landmarc

TEST(Handover, BoundarySplitsTheSignalsStreamBetweenOldAndNew) {
  using landmarc::locator_service::HandoverBoundary;
  const HandoverBoundary b{77, 10};
  EXPECT_FALSE(b.belongs_to_new(77, 9));  // before the boundary: the old one's
  EXPECT_TRUE(b.belongs_to_new(77, 10));  // from it on: the new one's
  EXPECT_TRUE(b.belongs_to_new(77, 11));
  EXPECT_TRUE(b.belongs_to_new(78, 1));     // a restarted aggregator: the old one is leaving
  const HandoverBoundary everything{0, 0};  // the old one had seen nothing yet
  EXPECT_TRUE(everything.belongs_to_new(77, 1));
}
