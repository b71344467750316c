// dds-probe: a small DDS participant for the deployment tests. It plays a
// subscriber of landmarc/locations in another namespace or host, an
// authorised or unauthorised writer of forged estimates, and a forger of
// reader detections. It loads the same Fast DDS XML profiles file as the
// services and takes its participant and topic QoS from named profiles in it.
//
// Exit codes: 0 done (listen: every expected tag seen), 1 runtime failure
// (e.g. the participant could not be created), 2 usage, 3 listen timed out,
// 4 the local access control refused the reader or writer, 5 listen
// received an estimate from a forbidden locator id or of a forbidden tag.

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/domain/qos/DomainParticipantQos.hpp>
#include <fastdds/dds/log/Log.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>

#include <CLI/CLI.hpp>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "landmarcPubSubTypes.h"
#include "landmarc_internalPubSubTypes.h"

namespace fdds = eprosima::fastdds::dds;
using eprosima::fastrtps::types::ReturnCode_t;
using Clock = std::chrono::steady_clock;

namespace {

constexpr int kDone = 0;
constexpr int kFailure = 1;
constexpr int kUsage = 2;
constexpr int kTimeout = 3;
constexpr int kDenied = 4;
constexpr int kForbidden = 5;

std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }

std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream in(s);
  std::string item;
  while (std::getline(in, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

struct Options {
  std::string mode;
  std::string profiles;
  std::string participant_profile = "landmarc_participant_udp";
  std::string name = "dds-probe";
  int domain = 0;
  double timeout_s = 30;
  double duration_s = 5;
  std::string expect;
  std::string require_locator;
  std::string forbid_locators;
  std::string forbid_tags;
  double hold_s = 0;
  std::string tags;
  std::string locator_id = "forger";
  int strength = 1000;
  double x = 99, y = 99;
  std::string gateway_id = "forger";
  std::string reader_id = "R1";
  double value = 1;
  double clock_rate = 1;
  double clock_lead = 0;
  bool follow_time = false;
};

// One participant with a publisher and a subscriber, torn down in order.
class Participant {
 public:
  explicit Participant(const Options& o) {
    auto* factory = fdds::DomainParticipantFactory::get_instance();
    fdds::DomainParticipantQos qos;
    if (factory->get_participant_qos_from_profile(o.participant_profile, qos) !=
        ReturnCode_t::RETCODE_OK)
      throw std::invalid_argument("participant profile '" + o.participant_profile +
                                  "' not found in " + o.profiles);
    qos.name(o.name);
    participant_ = factory->create_participant(static_cast<fdds::DomainId_t>(o.domain), qos);
    if (!participant_) throw std::runtime_error("cannot create the DDS participant");
    publisher_ = participant_->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
    subscriber_ = participant_->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
    if (!publisher_ || !subscriber_) throw std::runtime_error("cannot create publisher/subscriber");
  }
  ~Participant() {
    if (!participant_) return;
    participant_->delete_contained_entities();
    fdds::DomainParticipantFactory::get_instance()->delete_participant(participant_);
  }
  Participant(const Participant&) = delete;
  Participant& operator=(const Participant&) = delete;

  fdds::Topic* topic(const std::string& name, fdds::TopicDataType* type) {
    fdds::TypeSupport ts(type);
    ts.register_type(participant_);
    auto* t = participant_->create_topic(name, ts.get_type_name(), fdds::TOPIC_QOS_DEFAULT);
    if (!t) throw std::runtime_error("cannot create topic " + name);
    return t;
  }
  fdds::DataWriter* writer(fdds::Topic* topic, const std::string& profile, int strength = -1) {
    fdds::DataWriterQos qos;
    if (publisher_->get_datawriter_qos_from_profile(profile, qos) != ReturnCode_t::RETCODE_OK)
      throw std::invalid_argument("writer profile '" + profile + "' not found");
    if (strength >= 0) qos.ownership_strength().value = static_cast<std::uint32_t>(strength);
    return publisher_->create_datawriter(topic, qos);
  }
  fdds::DataReader* reader(fdds::Topic* topic, const std::string& profile) {
    fdds::DataReaderQos qos;
    if (subscriber_->get_datareader_qos_from_profile(profile, qos) != ReturnCode_t::RETCODE_OK)
      throw std::invalid_argument("reader profile '" + profile + "' not found");
    return subscriber_->create_datareader(topic, qos);
  }

 private:
  fdds::DomainParticipant* participant_ = nullptr;
  fdds::Publisher* publisher_ = nullptr;
  fdds::Subscriber* subscriber_ = nullptr;
};

// Prints one line per (tag, locator) pair the first time it is seen; exits
// once every expected tag has been seen (from the required locator, if one
// is named) and `hold` more seconds have passed, or at once with kForbidden
// when a sample from a forbidden locator id or of a forbidden tag arrives.
int listen_locations(const Options& o) {
  Participant p(o);
  auto* topic = p.topic("landmarc/locations", new landmarc::LocationEstimatePubSubType());
  auto* reader = p.reader(topic, "locations_reader");
  if (!reader) {
    std::cout << "denied: cannot create a reader of landmarc/locations" << std::endl;
    return kDenied;
  }
  const auto expected_list = split(o.expect);
  const auto forbidden_list = split(o.forbid_locators);
  const std::set<std::string> forbidden(forbidden_list.begin(), forbidden_list.end());
  const auto forbidden_tag_list = split(o.forbid_tags);
  const std::set<std::string> forbidden_tags(forbidden_tag_list.begin(), forbidden_tag_list.end());
  std::set<std::string> missing(expected_list.begin(), expected_list.end());
  std::set<std::pair<std::string, std::string>> seen;
  auto deadline = Clock::now() + std::chrono::duration<double>(o.timeout_s);
  bool complete = false;
  landmarc::LocationEstimate sample;
  fdds::SampleInfo info;
  while (!g_stop && Clock::now() < deadline) {
    bool any = false;
    while (reader->take_next_sample(&sample, &info) == ReturnCode_t::RETCODE_OK) {
      any = true;
      if (!info.valid_data) continue;
      const std::string tag = sample.tag_id().to_string();
      const std::string locator = sample.locator_id().to_string();
      if (seen.emplace(tag, locator).second)
        std::cout << "location " << tag << " " << locator << " " << sample.position().x() << " "
                  << sample.position().y() << std::endl;
      if (forbidden.count(locator) || forbidden_tags.count(tag)) {
        std::cout << "forbidden: accepted an estimate of " << tag << " from " << locator
                  << std::endl;
        return kForbidden;
      }
      if (o.require_locator.empty() || locator == o.require_locator) missing.erase(tag);
    }
    if (!complete && !expected_list.empty() && missing.empty()) {
      std::cout << "all " << expected_list.size() << " expected tags seen" << std::endl;
      complete = true;
      deadline = Clock::now() + std::chrono::duration<double>(o.hold_s);
    }
    if (!any) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (complete || expected_list.empty()) return kDone;
  std::cout << "timeout: " << missing.size() << " expected tags not seen:";
  for (const auto& t : missing) std::cout << " " << t;
  std::cout << std::endl;
  return kTimeout;
}

template <class F>
void repeat_for(const Options& o, F&& body) {
  const auto end = Clock::now() + std::chrono::duration<double>(o.duration_s);
  while (!g_stop && Clock::now() < end) {
    body();
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
}

int write_locations(const Options& o) {
  Participant p(o);
  auto* topic = p.topic("landmarc/locations", new landmarc::LocationEstimatePubSubType());
  auto* writer = p.writer(topic, "locations_writer", o.strength);
  if (!writer) {
    std::cout << "denied: cannot create a writer of landmarc/locations" << std::endl;
    return kDenied;
  }
  const auto tags = split(o.tags);
  int max_matched = 0;
  std::uint64_t written = 0;
  repeat_for(o, [&] {
    fdds::PublicationMatchedStatus st;
    writer->get_publication_matched_status(st);
    max_matched = std::max(max_matched, st.current_count);
    for (const auto& tag : tags) {
      landmarc::LocationEstimate e;
      e.tag_id(tag);
      e.position().x(o.x);
      e.position().y(o.y);
      e.stamp_ns(static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                                std::chrono::system_clock::now().time_since_epoch())
                                                .count()));
      e.locator_id(o.locator_id);
      e.algorithm("landmarc");
      if (writer->write(&e)) ++written;
    }
  });
  std::cout << "written " << written << " matched_max " << max_matched << std::endl;
  return kDone;
}

int write_readings(const Options& o) {
  Participant p(o);
  auto* topic = p.topic("landmarc/internal/readings", new landmarc::bus::ReadingBatchPubSubType());
  auto* writer = p.writer(topic, "readings_writer");
  if (!writer) {
    std::cout << "denied: cannot create a writer of landmarc/internal/readings" << std::endl;
    return kDenied;
  }
  // follow_time: stamp the forged detections with the newest event time of
  // the other gateways' detections, as a forger that can read the topic would,
  // so that they fall into the window being collected. Without read access
  // (or before anything was read) the clock below is used.
  fdds::DataReader* reader = nullptr;
  if (o.follow_time) reader = p.reader(topic, "readings_reader");
  double newest = -1;
  landmarc::bus::ReadingBatch seen;
  fdds::SampleInfo info;
  const auto tags = split(o.tags);
  std::uint64_t seq = 0;
  int max_matched = 0;
  const auto t0 = Clock::now();
  repeat_for(o, [&] {
    fdds::PublicationMatchedStatus st;
    writer->get_publication_matched_status(st);
    max_matched = std::max(max_matched, st.current_count);
    while (reader && reader->take_next_sample(&seen, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data || seen.gateway_id() == o.gateway_id) continue;
      for (const auto& d : seen.detections()) newest = std::max(newest, d.time_s());
    }
    landmarc::bus::ReadingBatch batch;
    batch.gateway_id(o.gateway_id);
    batch.sequence_number(++seq);
    batch.end_of_stream(false);
    // Event time of a gateway started with this probe at --speed clock_rate,
    // plus a lead: the forged detections fall into a window still open.
    const double t =
        newest >= 0 ? newest
                    : o.clock_lead +
                          o.clock_rate * std::chrono::duration<double>(Clock::now() - t0).count();
    for (const auto& tag : tags) {
      landmarc::bus::Detection d;
      d.reader_id(o.reader_id);
      d.tag_id(tag);
      d.value(o.value);
      d.time_s(t);
      batch.detections().push_back(d);
    }
    writer->write(&batch);
  });
  std::cout << "batches " << seq << " matched_max " << max_matched << std::endl;
  return kDone;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"dds-probe: subscriber and forger of LANDMARC topics for the deployment tests"};
  Options o;
  app.add_option("mode", o.mode, "listen-locations | write-locations | write-readings")
      ->required()
      ->check(CLI::IsMember({"listen-locations", "write-locations", "write-readings"}));
  app.add_option("--profiles", o.profiles, "Fast DDS XML profiles file")->required();
  app.add_option("--participant-profile", o.participant_profile, "participant profile name")
      ->capture_default_str();
  app.add_option("--name", o.name, "participant name")->capture_default_str();
  app.add_option("--domain", o.domain, "DDS domain id")->check(CLI::Range(0, 232));
  app.add_option("--timeout", o.timeout_s, "listen: give up after this many seconds")
      ->capture_default_str();
  app.add_option("--duration", o.duration_s, "write: keep writing this many seconds")
      ->capture_default_str();
  app.add_option("--expect", o.expect, "listen: comma-separated tag ids to wait for");
  app.add_option("--require-locator", o.require_locator,
                 "listen: count only estimates from this locator id");
  app.add_option("--forbid-locators", o.forbid_locators,
                 "listen: comma-separated locator ids whose estimates are an error");
  app.add_option("--forbid-tags", o.forbid_tags,
                 "listen: comma-separated tag ids whose estimates are an error");
  app.add_option("--hold", o.hold_s, "listen: keep listening this long after the last tag");
  app.add_option("--tags", o.tags, "write: comma-separated tag ids");
  app.add_option("--locator-id", o.locator_id, "write-locations: locator_id field");
  app.add_option("--strength", o.strength, "write-locations: ownership strength");
  app.add_option("--x", o.x, "write-locations: x");
  app.add_option("--y", o.y, "write-locations: y");
  app.add_option("--gateway-id", o.gateway_id, "write-readings: gateway_id field");
  app.add_option("--reader-id", o.reader_id, "write-readings: reader id of the detections");
  app.add_option("--value", o.value, "write-readings: signal value");
  app.add_option("--clock-rate", o.clock_rate,
                 "write-readings: event seconds per real second since the start")
      ->capture_default_str();
  app.add_option("--clock-lead", o.clock_lead, "write-readings: event seconds added")
      ->capture_default_str();
  app.add_flag("--follow-time", o.follow_time,
               "write-readings: stamp with the newest event time read on the topic");
  if (const char* env = std::getenv("LANDMARC_DOMAIN_ID"); env && *env) o.domain = std::atoi(env);
  CLI11_PARSE(app, argc, argv);

  std::signal(SIGTERM, on_signal);
  std::signal(SIGINT, on_signal);
  auto* factory = fdds::DomainParticipantFactory::get_instance();
  if (factory->load_XML_profiles_file(o.profiles) != ReturnCode_t::RETCODE_OK) {
    std::cerr << "dds-probe: cannot load profiles file " << o.profiles << "\n";
    return kUsage;
  }
  try {
    if (o.mode == "listen-locations") return listen_locations(o);
    if (o.mode == "write-locations") return write_locations(o);
    return write_readings(o);
  } catch (const std::invalid_argument& e) {
    std::cerr << "dds-probe: " << e.what() << "\n";
    return kUsage;
  } catch (const std::exception& e) {
    std::cout << "failure: " << e.what() << std::endl;
    return kFailure;
  }
}
