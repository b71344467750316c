#pragma once
// The whole pipeline behind a live source, for the MQTT and HTTP tests:
// aggregator, locator and a recorder of the estimates, and the answer
// `landmarc locate` gives offline on the same detections as a CSV. The
// detections carry exact event times (the LANDMARC JSON format), so window
// assignment does not depend on when they arrive.

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <fstream>
#include <string>
#include <vector>

#include "pipeline_support.hpp"

namespace landmarc::test {

struct Row {
  double time_s;
  std::string reader, tag;
  double value;
};

// Every tag at every reader of the small BLE site, twice in each of two
// 10 s windows; then one detection at 45 s that moves the watermark past
// both (sent last, on its own).
inline std::vector<Row> pipeline_rows() {
  std::vector<Row> rows;
  const char* readers[] = {"R1", "R2", "R3", "R4"};
  const char* tags[] = {"REF1", "REF2", "REF3", "REF4", "T1", "T2", "T3", "T4"};
  for (double t : {1.5, 4.25, 11.5, 14.75})
    for (int r = 0; r < 4; ++r)
      for (int g = 0; g < 8; ++g)
        rows.push_back({t + r * 0.01, readers[r], tags[g],
                        -45.0 - ((static_cast<int>(t * 4) * 7 + r * 13 + g * 5) % 41) - 0.5 * r});
  rows.push_back({45.0, "R1", "REF1", -50});
  return rows;
}

// `rows` as LANDMARC JSON arrays of up to `per_message` detections.
inline std::vector<std::string> landmarc_json(const std::vector<Row>& rows,
                                              std::size_t per_message) {
  std::vector<std::string> out;
  std::string m;
  std::size_t n = 0;
  for (const auto& r : rows) {
    m += fmt::format(R"({}{{"reader_id":"{}","tag_id":"{}","value":{},"time_s":{}}})",
                     n ? "," : "[", r.reader, r.tag, r.value, r.time_s);
    if (++n == per_message) {
      out.push_back(m + "]");
      m.clear();
      n = 0;
    }
  }
  if (n) out.push_back(m + "]");
  return out;
}

class Pipeline {
 public:
  Pipeline(const std::filesystem::path& dir, const std::string& site, const std::vector<Row>& rows)
      : dir_(dir), site_(site) {
    {
      std::ofstream csv(dir / "sent.csv");
      csv << "time_s,reader_id,tag_id,value\n";
      for (const auto& r : rows)
        csv << fmt::format("{},{},{},{}\n", r.time_s, r.reader, r.tag, r.value);
    }
    offline_ok = run(LANDMARC_CLI,
                     {"locate", "--site", site, "--readings", (dir / "sent.csv").string(),
                      "--window", "10", "--out", (dir / "offline.csv").string()},
                     dir / "locate.log") == 0;
    if (!offline_ok) return;
    expected = read_estimates(dir / "offline.csv").estimates.size();
    aggregator_ = Process(service("landmarc-aggregator"), with(common("agg"), {"--window", "10"}),
                          dir / "agg.log");
    locator_ = Process(service("landmarc-locator"), common("loc"), dir / "loc.log");
    recorder_ = Process(
        LANDMARC_RECORDER,
        {"--domain", std::to_string(own_domain()), "--qos-profiles", LANDMARC_QOS_FILE, "--out",
         (dir / "online.csv").string(), "--expect", std::to_string(expected), "--timeout", "60"},
        dir / "recorder.log");
  }
  // The arguments every service of the pipeline takes.
  std::vector<std::string> common(const std::string& id) const {
    return {"--site", site_, "--domain",       std::to_string(own_domain()),
            "--id",   id,    "--qos-profiles", LANDMARC_QOS_FILE};
  }
  static std::vector<std::string> with(std::vector<std::string> a,
                                       const std::vector<std::string>& b) {
    a.insert(a.end(), b.begin(), b.end());
    return a;
  }
  // Waits for the recorder, then compares online with offline.
  void expect_offline_answer(Process& gateway) {
    ASSERT_EQ(recorder_.wait(std::chrono::seconds(60)), std::optional<int>(0))
        << recorder_.log() << gateway.log() << aggregator_.log();
    expect_same_estimates(dir_ / "offline.csv", dir_ / "online.csv");
  }

  bool offline_ok = false;
  std::size_t expected = 0;

 private:
  std::filesystem::path dir_;
  std::string site_;
  Process aggregator_, locator_, recorder_;
};

}  // namespace landmarc::test
