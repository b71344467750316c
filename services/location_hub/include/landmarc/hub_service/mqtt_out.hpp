#pragma once
// The hub's optional MQTT output (--mqtt-url, docs/hub.md): omlox Location
// objects on PREFIX/location_updates/TAG (QoS 0) and FenceEvent objects on
// PREFIX/fence_events/ZONE (QoS 1), for consumers without DDS (Home
// Assistant, Node-RED). libmosquitto's network thread sends; publishing only
// queues, so the worker never waits on the broker.

#include <atomic>
#include <cstdint>
#include <string>

struct mosquitto;

namespace landmarc::hub {

struct MqttOutOptions {
  std::string url;                  // mqtt://HOST[:PORT] or mqtts://HOST[:PORT] (TLS)
  std::string ca_file;              // mqtts: PEM CA certificates the broker's must chain to
  std::string cert_file, key_file;  // mqtts: optional client certificate and key
  std::string username;             // the broker's user name, if it asks for one
  std::string password_file;        // its password: the file's first line (needs username)
  std::string prefix = "landmarc/hub";
  std::string client_id;
};

class MqttOut {
 public:
  // Throws std::invalid_argument for a bad URL, unusable TLS files or an
  // unreadable password file;
  // connects in the background and reconnects with back-off. A broker whose
  // certificate does not chain to the CA, or names another host, is refused
  // at every attempt, and the reason is logged.
  explicit MqttOut(const MqttOutOptions& options);
  ~MqttOut();
  MqttOut(const MqttOut&) = delete;
  MqttOut& operator=(const MqttOut&) = delete;

  void publish(const std::string& subtopic, const std::string& payload, int qos);
  bool connected() const { return connected_; }
  std::uint64_t published() const { return published_; }
  std::uint64_t failed() const { return failed_; }

 private:
  MqttOutOptions options_;
  mosquitto* mosq_ = nullptr;
  std::atomic<bool> connected_{false};
  std::atomic<std::uint64_t> log_errors_{0};
  std::atomic<std::uint64_t> published_{0}, failed_{0};
};

}  // namespace landmarc::hub
