// The accuracy observer's alarm metrics: a series per subject for readers,
// a count per kind for everything, and no series per reference tag.
#include <gtest/gtest.h>

#include <memory>
#include <string>

#include "landmarc/observability/accuracy_observer.hpp"
#include "landmarc/site.hpp"

using namespace landmarc;
using namespace landmarc::obs;

namespace {

std::shared_ptr<const Site> two_reader_site() {
  auto site = parse_site(R"({
    "name": "observer-test", "signal": "RSSI_DBM",
    "readers": [{"id": "R1", "position": {"x": 0, "y": 0}},
                {"id": "R2", "position": {"x": 4, "y": 3}}],
    "reference_tags": [{"id": "A", "position": {"x": 1, "y": 1}},
                       {"id": "B", "position": {"x": 3, "y": 1}}],
    "tracking_tags": [{"id": "T1", "position": {"x": 2, "y": 2}}]
  })",
                         "observer-test.json");
  site.index();
  return std::make_shared<const Site>(std::move(site));
}

// The value of the line that starts with `series`, or "" when there is none.
std::string value_of(const std::string& body, const std::string& series) {
  std::size_t pos = 0;
  while ((pos = body.find(series, pos)) != std::string::npos) {
    if (pos == 0 || body[pos - 1] == '\n') {
      const auto end = body.find('\n', pos);
      return body.substr(pos + series.size() + 1, end - pos - series.size() - 1);
    }
    pos += series.size();
  }
  return "";
}

}  // namespace

TEST(AccuracyObserver, ReferenceTagAlarmsAreCountedPerKindWithoutASeriesPerTag) {
  ObserverOptions options;
  options.reader_silent_s = 10;
  options.tag_silent_s = 10;
  AccuracyObserver observer(two_reader_site(), options, std::nullopt, [] {
    return Health{true, "ok"};
  });
  for (const char* reader : {"R1", "R2"})
    for (const char* tag : {"A", "B", "T1"}) observer.on_detection(reader, tag, 0);
  observer.tick();
  std::string text = observer.metrics().scrape();
  EXPECT_EQ(value_of(text, R"(landmarc_alarms_active{service="monitor",kind="reader_silent"})"),
            "0");
  EXPECT_EQ(
      value_of(text, R"(landmarc_alarms_active{service="monitor",kind="reference_tag_silent"})"),
      "0");

  // R2 and the reference tag B fall silent.
  for (double t : {5.0, 15.0, 30.0}) {
    observer.on_detection("R1", "A", t);
    observer.on_detection("R1", "T1", t);
  }
  const auto raised = observer.tick();
  ASSERT_EQ(raised.size(), 2u);
  text = observer.metrics().scrape();
  EXPECT_EQ(
      value_of(text,
               R"(landmarc_alarm_active{service="monitor",kind="reader_silent",subject="R2"})"),
      "1");
  EXPECT_EQ(value_of(text, R"(landmarc_alarms_active{service="monitor",kind="reader_silent"})"),
            "1");
  EXPECT_EQ(
      value_of(text, R"(landmarc_alarms_active{service="monitor",kind="reference_tag_silent"})"),
      "1");
  EXPECT_EQ(text.find(R"(subject="B")"), std::string::npos) << text;
  // The dashboard still names the tag.
  EXPECT_NE(observer.dashboard().alarms_json().dump().find(R"("subject":"B")"), std::string::npos);

  // Both heard again: the counts drop back to 0.
  observer.on_detection("R2", "B", 31);
  observer.tick();
  text = observer.metrics().scrape();
  EXPECT_EQ(value_of(text, R"(landmarc_alarms_active{service="monitor",kind="reader_silent"})"),
            "0");
  EXPECT_EQ(
      value_of(text, R"(landmarc_alarms_active{service="monitor",kind="reference_tag_silent"})"),
      "0");
  EXPECT_EQ(
      value_of(text,
               R"(landmarc_alarm_active{service="monitor",kind="reader_silent",subject="R2"})"),
      "0");
}
