#pragma once
// A subscriber of landmarc/internal/readings inside a test: what gateways
// published, read from the bus itself.

#include <chrono>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "landmarc/dds/node.hpp"
#include "landmarc/dds/topics.hpp"
#include "landmarc_internalPubSubTypes.h"

namespace landmarc::test {

// (reader_id, tag_id, value) of one published detection.
using Published = std::tuple<std::string, std::string, double>;
using PublishedSet = std::multiset<Published>;

// A subscriber of landmarc/internal/readings inside the test: what the
// gateways published, taken from the bus itself, per gateway id.
class ReadingsProbe {
 public:
  explicit ReadingsProbe(int domain) {
    static const auto qos = dds::load_qos_profiles(LANDMARC_QOS_FILE);
    node_ = std::make_unique<dds::Node>(dds::NodeOptions{domain, "tcp-access-test", "shm"});
    reader_ = node_->reader<bus::ReadingBatchPubSubType>(dds::kReadings);
  }
  // Waits until `gateway_id` has published `n` detections or `timeout_s`
  // passed; returns what it published.
  PublishedSet wait_for(const std::string& gateway_id, std::size_t n, double timeout_s = 20) {
    const auto deadline =
        std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (true) {
      reader_.drain([this](const bus::ReadingBatch& b, const auto&) {
        for (const auto& d : b.detections()) {
          received_[b.gateway_id().to_string()].emplace(d.reader_id().to_string(),
                                                        d.tag_id().to_string(), d.value());
          times_[b.gateway_id().to_string()].push_back(d.time_s());
        }
      });
      if (received_[gateway_id].size() >= n || std::chrono::steady_clock::now() > deadline) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return received_[gateway_id];
  }
  int matched() const { return reader_.matched(); }
  // Event times of what `gateway_id` published, in order of arrival.
  const std::vector<double>& times(const std::string& gateway_id) { return times_[gateway_id]; }

 private:
  std::unique_ptr<dds::Node> node_;
  dds::Reader<bus::ReadingBatch> reader_;
  std::map<std::string, PublishedSet> received_;
  std::map<std::string, std::vector<double>> times_;
};

}  // namespace landmarc::test
