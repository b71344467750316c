#include "landmarc/dds/node.hpp"
#include "landmarc/dds/thread_id_cache.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/domain/qos/DomainParticipantQos.hpp>
#include <fastdds/dds/log/Log.hpp>
#include <fastdds/dds/topic/qos/TopicQos.hpp>

#include <algorithm>
#include <cstdlib>
#include <filesystem>

namespace landmarc::dds {

namespace fdds = eprosima::fastdds::dds;
using eprosima::fastrtps::types::ReturnCode_t;

namespace {

bool has_landmarc_profiles() {
  fdds::DomainParticipantQos qos;
  return fdds::DomainParticipantFactory::get_instance()->get_participant_qos_from_profile(
             std::string(kParticipantProfile), qos) == ReturnCode_t::RETCODE_OK;
}

void load_file(const std::string& path, const char* origin) {
  if (!std::filesystem::is_regular_file(path))
    throw ConfigError(fmt::format("QoS profiles file '{}' ({}) does not exist", path, origin));
  if (fdds::DomainParticipantFactory::get_instance()->load_XML_profiles_file(path) !=
      ReturnCode_t::RETCODE_OK)
    throw ConfigError(fmt::format("QoS profiles file '{}' ({}) could not be parsed", path, origin));
  if (!has_landmarc_profiles())
    throw ConfigError(fmt::format("QoS profiles file '{}' ({}) has no participant profile '{}'",
                                  path, origin, kParticipantProfile));
}

}  // namespace

std::string load_qos_profiles(const std::string& flag_path) {
  // Fast DDS reads FASTRTPS_DEFAULT_PROFILES_FILE itself, once; make it do so
  // now so that we can tell whether our profiles are present.
  fdds::DomainParticipantFactory::get_instance()->load_profiles();
  if (!flag_path.empty()) {
    load_file(flag_path, "--qos-profiles");
    return flag_path;
  }
  if (const char* env = std::getenv("FASTRTPS_DEFAULT_PROFILES_FILE"); env && *env) {
    if (!has_landmarc_profiles())
      throw ConfigError(fmt::format(
          "QoS profiles file '{}' (FASTRTPS_DEFAULT_PROFILES_FILE) is missing, unparsable or "
          "has no participant profile '{}'",
          env, kParticipantProfile));
    return env;
  }
#ifdef LANDMARC_DEFAULT_QOS_FILE
  load_file(LANDMARC_DEFAULT_QOS_FILE, "built-in default");
  return LANDMARC_DEFAULT_QOS_FILE;
#else
  throw ConfigError(
      "no QoS profiles: pass --qos-profiles FILE or set FASTRTPS_DEFAULT_PROFILES_FILE");
#endif
}

Node::Node(const NodeOptions& options) {
  spdlog::debug("gettid answered from a per-thread cache: {}",
                thread_id_cache_active() ? "yes" : "no (sanitizer build)");
  auto* factory = fdds::DomainParticipantFactory::get_instance();
  if (options.transport != "shm" && options.transport != "udp")
    throw ConfigError(fmt::format("--transport: '{}' is not shm or udp", options.transport));
  const std::string profile(options.transport == "udp" ? kParticipantProfileUdp
                                                       : kParticipantProfile);
  fdds::DomainParticipantQos qos;
  if (factory->get_participant_qos_from_profile(profile, qos) != ReturnCode_t::RETCODE_OK)
    throw ConfigError(fmt::format("QoS profile '{}' not found in the profiles file", profile));
  qos.name(options.name);
  if (options.lease_s > 0) {
    // How soon the others drop this participant (and its writers) when it
    // goes silent, e.g. after kill -9; announced four times per lease.
    double lease = options.lease_s;
    // Under DDS Security a peer must finish the authentication handshake
    // within the lease, or it drops this participant and starts over; on a
    // loaded host that can take longer than a fast-failover lease.
    const auto& props = qos.properties().properties();
    const bool secured = std::any_of(props.begin(), props.end(), [](const auto& p) {
      return p.name() == "dds.sec.auth.plugin";
    });
    if (secured && lease < kSecuredMinLeaseS) {
      spdlog::info("DDS Security is on: participant lease {} s raised to {} s", lease,
                   kSecuredMinLeaseS);
      lease = kSecuredMinLeaseS;
    }
    auto& discovery = qos.wire_protocol().builtin.discovery_config;
    discovery.leaseDuration = eprosima::fastrtps::Duration_t(lease);
    discovery.leaseDuration_announcementperiod = eprosima::fastrtps::Duration_t(lease / 4);
  }
  if (options.domain < 0 || options.domain > 232)
    throw ConfigError(fmt::format("--domain: {} is outside 0..232", options.domain));
  participant_ = factory->create_participant(static_cast<fdds::DomainId_t>(options.domain), qos);
  if (!participant_)
    throw DdsError(fmt::format("cannot create a DDS participant on domain {}", options.domain));
  publisher_ = participant_->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
  subscriber_ = participant_->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
  if (!publisher_ || !subscriber_) {
    participant_->delete_contained_entities();
    factory->delete_participant(participant_);
    throw DdsError("cannot create the DDS publisher/subscriber");
  }
  spdlog::debug("DDS participant '{}' on domain {} ({})", options.name, options.domain, profile);
}

Node::~Node() {
  if (!participant_) return;
  // Readers and writers first, then publisher/subscriber and topics.
  participant_->delete_contained_entities();
  fdds::DomainParticipantFactory::get_instance()->delete_participant(participant_);
}

fdds::Topic* Node::topic_for(const TopicSpec& spec,
                             const std::function<fdds::TopicDataType*()>& make) {
  if (auto it = topics_.find(spec.topic); it != topics_.end()) return it->second;
  fdds::TypeSupport type(make());
  const std::string type_name = type.get_type_name();
  if (type.register_type(participant_) != ReturnCode_t::RETCODE_OK)
    throw DdsError(fmt::format("cannot register type {}", type_name));
  auto* topic =
      participant_->create_topic(std::string(spec.topic), type_name, fdds::TOPIC_QOS_DEFAULT);
  if (!topic) throw DdsError(fmt::format("cannot create topic {}", spec.topic));
  topics_.emplace(std::string(spec.topic), topic);
  return topic;
}

fdds::DataWriter* Node::create_writer(fdds::Topic* topic, const TopicSpec& spec,
                                      const std::function<void(fdds::DataWriterQos&)>& adjust) {
  fdds::DataWriterQos qos;
  if (publisher_->get_datawriter_qos_from_profile(std::string(spec.writer_profile), qos) !=
      ReturnCode_t::RETCODE_OK)
    throw ConfigError(fmt::format("QoS profile '{}' (writer of {}) not found in the profiles file",
                                  spec.writer_profile, spec.topic));
  if (adjust) adjust(qos);
  auto* writer = publisher_->create_datawriter(topic, qos);
  if (!writer) throw DdsError(fmt::format("cannot create a writer for {}", spec.topic));
  return writer;
}

fdds::DataReader* Node::create_reader(fdds::Topic* topic, const TopicSpec& spec,
                                      const std::function<void(fdds::DataReaderQos&)>& adjust) {
  fdds::DataReaderQos qos;
  if (subscriber_->get_datareader_qos_from_profile(std::string(spec.reader_profile), qos) !=
      ReturnCode_t::RETCODE_OK)
    throw ConfigError(fmt::format("QoS profile '{}' (reader of {}) not found in the profiles file",
                                  spec.reader_profile, spec.topic));
  if (adjust) adjust(qos);
  auto* reader = subscriber_->create_datareader(topic, qos);
  if (!reader) throw DdsError(fmt::format("cannot create a reader for {}", spec.topic));
  return reader;
}

Dispatcher::Dispatcher() {
  if (waitset_.attach_condition(stop_condition_) != ReturnCode_t::RETCODE_OK)
    throw DdsError("cannot attach the stop condition to the worker's waitset");
}

Dispatcher::~Dispatcher() {
  for (auto& [condition, _] : handlers_) waitset_.detach_condition(*condition);
  waitset_.detach_condition(stop_condition_);
}

void Dispatcher::add(fdds::DataReader* reader, std::function<void()> drain) {
  auto& condition = reader->get_statuscondition();
  if (condition.set_enabled_statuses(fdds::StatusMask::data_available()) !=
          ReturnCode_t::RETCODE_OK ||
      waitset_.attach_condition(condition) != ReturnCode_t::RETCODE_OK)
    throw DdsError(
        fmt::format("cannot wait for data of {}", reader->get_topicdescription()->get_name()));
  handlers_.emplace_back(&condition, std::move(drain));
}

void Dispatcher::run(std::chrono::milliseconds tick_period, const std::function<void()>& tick) {
  using clock = std::chrono::steady_clock;
  auto next_tick = clock::now() + tick_period;
  fdds::ConditionSeq active;
  while (!stopping_) {
    const auto now = clock::now();
    if (now >= next_tick) {
      if (tick) tick();
      next_tick = now + tick_period;
    }
    const auto wait = std::chrono::duration_cast<std::chrono::nanoseconds>(next_tick - now);
    active.clear();
    const auto waited = waitset_.wait(
        active,
        eprosima::fastrtps::Duration_t(static_cast<std::int32_t>(wait.count() / 1000000000),
                                       static_cast<std::uint32_t>(wait.count() % 1000000000)));
    // TIMEOUT is the tick; anything else but OK means the waitset is broken
    // and the loop would spin, so it is a failure of the service.
    if (waited != ReturnCode_t::RETCODE_OK && waited != ReturnCode_t::RETCODE_TIMEOUT)
      throw DdsError(fmt::format("the worker's waitset failed (code {})", waited()));
    // Drain every reader each round, not only the triggered ones: the status
    // of a reader can be reset by a take in between, and draining is cheap.
    for (auto& [condition, drain] : handlers_) drain();
  }
}

void Dispatcher::stop() {
  stopping_ = true;
  stop_condition_.set_trigger_value(true);
}

}  // namespace landmarc::dds
