#pragma once
// A thin layer over Fast DDS shared by every service: one participant with
// one publisher and one subscriber, typed writers and readers created from
// the XML profiles, and a WaitSet dispatcher so that samples are taken and
// handled on the service's own worker thread (no work in DDS callbacks).

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <fastdds/dds/core/LoanableSequence.hpp>
#include <fastdds/dds/core/condition/GuardCondition.hpp>
#include <fastdds/dds/core/condition/WaitSet.hpp>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include "landmarc/dds/topics.hpp"

namespace landmarc::dds {

// Configuration the operator can fix (bad QoS file, unknown profile): exit 2.
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};
// A DDS entity could not be created at run time: exit 1.
class DdsError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Loads the LANDMARC profiles: `flag_path` if given, else the file named by
// FASTRTPS_DEFAULT_PROFILES_FILE, else the copy in the source tree. Returns
// the file used. Throws ConfigError naming the file when none is usable.
std::string load_qos_profiles(const std::string& flag_path);

struct NodeOptions {
  int domain = 0;
  std::string name;               // participant name, e.g. "landmarc-gateway/gw1"
  std::string transport = "shm";  // "shm" (built-in: shared memory + UDP) or "udp"
  double lease_s = 0;             // participant lease duration; 0: the profile's
};

// The shortest participant lease used when the profile turns DDS Security
// on: authentication must complete within it.
inline constexpr double kSecuredMinLeaseS = 3.0;

class Node;

template <class T>
class Writer {
 public:
  Writer() = default;
  bool write(const T& sample) { return writer_->write(const_cast<T*>(&sample)); }
  eprosima::fastdds::dds::DataWriter* get() const { return writer_; }
  // Readers currently matched (publication_matched_status.current_count).
  int matched() const {
    eprosima::fastdds::dds::PublicationMatchedStatus s;
    writer_->get_publication_matched_status(s);
    return s.current_count;
  }

 private:
  friend class Node;
  explicit Writer(eprosima::fastdds::dds::DataWriter* w) : writer_(w) {}
  eprosima::fastdds::dds::DataWriter* writer_ = nullptr;
};

template <class T>
class Reader {
 public:
  Reader() = default;
  // Takes the available samples, at most `max` of them (default: all),
  // calling `handle` for each valid one; returns how many were handled. Up
  // to the topic's samples_per_take per take(): Fast DDS 2.9 searches the
  // reader's instances (one per tag on a keyed topic) on every take, so
  // taking one sample per call costs one search per sample, and a fast
  // stream of per-tag samples is never drained.
  template <class F>
  std::size_t drain(F&& handle, std::size_t max = SIZE_MAX) {
    namespace fdds = eprosima::fastdds::dds;
    std::size_t handled = 0, taken = 0;
    fdds::LoanableSequence<T> samples;
    fdds::SampleInfoSeq infos;
    while (taken < max) {
      const auto want = static_cast<std::int32_t>(
          std::min<std::size_t>(static_cast<std::size_t>(per_take_), max - taken));
      if (reader_->take(samples, infos, want) != ReturnCode_t::RETCODE_OK) break;
      // The loan goes back even when `handle` throws.
      struct Loan {
        fdds::DataReader* reader;
        fdds::LoanableSequence<T>& samples;
        fdds::SampleInfoSeq& infos;
        ~Loan() { reader->return_loan(samples, infos); }
      } loan{reader_, samples, infos};
      for (fdds::LoanableCollection::size_type i = 0; i < samples.length(); ++i) {
        if (!infos[i].valid_data) continue;
        handle(samples[i], infos[i]);
        ++handled;
      }
      taken += static_cast<std::size_t>(samples.length());
    }
    return handled;
  }
  eprosima::fastdds::dds::DataReader* get() const { return reader_; }
  int matched() const {
    eprosima::fastdds::dds::SubscriptionMatchedStatus s;
    reader_->get_subscription_matched_status(s);
    return s.current_count;
  }

 private:
  using ReturnCode_t = eprosima::fastrtps::types::ReturnCode_t;
  friend class Node;
  Reader(eprosima::fastdds::dds::DataReader* r, int per_take)
      : reader_(r), per_take_(std::max(1, per_take)) {}
  eprosima::fastdds::dds::DataReader* reader_ = nullptr;
  int per_take_ = 1;
};

// fastddsgen's getKey() serialises the key into a buffer and an MD5 state
// that are members of the type object, and a participant shares that object
// among all the endpoints of the type: a writer's write() on our thread and
// a reader's receive thread (or two receive threads, one per transport)
// computing keys at once give each other wrong instance handles, so a
// sample can replace another instance's (found by ThreadSanitizer in the
// locator, which writes and reads landmarc/locations). Locked here.
template <class PubSubType>
class KeyLockedType final : public PubSubType {
 public:
  bool getKey(void* data, eprosima::fastrtps::rtps::InstanceHandle_t* handle,
              bool force_md5 = false) override {
    std::lock_guard lock(key_mutex_);
    return PubSubType::getKey(data, handle, force_md5);
  }

 private:
  std::mutex key_mutex_;
};

class Node {
 public:
  // Creates the participant, publisher and subscriber; throws on failure.
  explicit Node(const NodeOptions& options);
  ~Node();
  Node(const Node&) = delete;
  Node& operator=(const Node&) = delete;

  template <class PubSubType>
  Writer<typename PubSubType::type> writer(
      const TopicSpec& spec,
      const std::function<void(eprosima::fastdds::dds::DataWriterQos&)>& adjust = {}) {
    auto* topic = topic_for(spec, [] { return new KeyLockedType<PubSubType>(); });
    return Writer<typename PubSubType::type>(create_writer(topic, spec, adjust));
  }
  template <class PubSubType>
  Reader<typename PubSubType::type> reader(
      const TopicSpec& spec,
      const std::function<void(eprosima::fastdds::dds::DataReaderQos&)>& adjust = {}) {
    auto* topic = topic_for(spec, [] { return new KeyLockedType<PubSubType>(); });
    return Reader<typename PubSubType::type>(create_reader(topic, spec, adjust),
                                             spec.samples_per_take);
  }

  eprosima::fastdds::dds::DomainParticipant* participant() const { return participant_; }

 private:
  eprosima::fastdds::dds::Topic* topic_for(
      const TopicSpec& spec, const std::function<eprosima::fastdds::dds::TopicDataType*()>& make);
  eprosima::fastdds::dds::DataWriter* create_writer(
      eprosima::fastdds::dds::Topic* topic, const TopicSpec& spec,
      const std::function<void(eprosima::fastdds::dds::DataWriterQos&)>& adjust);
  eprosima::fastdds::dds::DataReader* create_reader(
      eprosima::fastdds::dds::Topic* topic, const TopicSpec& spec,
      const std::function<void(eprosima::fastdds::dds::DataReaderQos&)>& adjust);

  eprosima::fastdds::dds::DomainParticipant* participant_ = nullptr;
  eprosima::fastdds::dds::Publisher* publisher_ = nullptr;
  eprosima::fastdds::dds::Subscriber* subscriber_ = nullptr;
  std::map<std::string, eprosima::fastdds::dds::Topic*, std::less<>> topics_;
};

// Runs the service's worker loop: waits on the readers' DATA_AVAILABLE
// conditions and a stop condition, drains whichever reader has data, and
// calls `tick` at least every `tick_period`. Single-threaded by design: every
// handler runs on the thread that called run().
class Dispatcher {
 public:
  Dispatcher();
  ~Dispatcher();
  void add(eprosima::fastdds::dds::DataReader* reader, std::function<void()> drain);
  void run(std::chrono::milliseconds tick_period, const std::function<void()>& tick);
  // Safe from any thread, including a signal-handling thread.
  void stop();
  bool stopping() const { return stopping_; }

 private:
  eprosima::fastdds::dds::WaitSet waitset_;
  eprosima::fastdds::dds::GuardCondition stop_condition_;
  std::vector<std::pair<eprosima::fastdds::dds::Condition*, std::function<void()>>> handlers_;
  std::atomic<bool> stopping_{false};
};

}  // namespace landmarc::dds
