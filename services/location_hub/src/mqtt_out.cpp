#include "landmarc/hub_service/mqtt_out.hpp"

#include <fmt/format.h>
#include <mosquitto.h>
#include <spdlog/spdlog.h>

#include <charconv>
#include <mutex>
#include <stdexcept>

namespace landmarc::hub {

namespace {

// mosquitto_lib_init once per process, before the first client.
void init_library() {
  static std::once_flag once;
  std::call_once(once, [] { mosquitto_lib_init(); });
}

}  // namespace

MqttOut::MqttOut(const MqttOutOptions& options) : options_(options) {
  std::string_view rest = options_.url;
  if (!rest.starts_with("mqtt://"))
    throw std::invalid_argument(
        fmt::format("--mqtt-url: '{}' is not mqtt://HOST[:PORT]", options_.url));
  rest.remove_prefix(7);
  int port = 1883;
  if (const auto colon = rest.rfind(':'); colon != std::string_view::npos) {
    const auto digits = rest.substr(colon + 1);
    auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), port);
    if (ec != std::errc() || end != digits.data() + digits.size() || port < 1 || port > 65535)
      throw std::invalid_argument(fmt::format("--mqtt-url: bad port in '{}'", options_.url));
    rest = rest.substr(0, colon);
  }
  if (rest.empty()) throw std::invalid_argument("--mqtt-url: no host");
  const std::string host(rest);
  init_library();
  mosq_ = mosquitto_new(options_.client_id.c_str(), true, this);
  if (!mosq_) throw std::runtime_error("mosquitto_new failed");
  mosquitto_connect_callback_set(mosq_, [](mosquitto*, void* self, int rc) {
    auto* out = static_cast<MqttOut*>(self);
    out->connected_ = rc == 0;
    if (rc == 0)
      spdlog::info("MQTT output connected to {}", out->options_.url);
    else
      spdlog::warn("MQTT output: broker refused the connection: {}", mosquitto_connack_string(rc));
  });
  mosquitto_disconnect_callback_set(mosq_, [](mosquitto*, void* self, int rc) {
    auto* out = static_cast<MqttOut*>(self);
    if (out->connected_.exchange(false) && rc != 0)
      spdlog::warn("MQTT output lost {}; reconnecting", out->options_.url);
  });
  mosquitto_reconnect_delay_set(mosq_, 1, 30, true);
  const int rc = mosquitto_connect_async(mosq_, host.c_str(), port, 30);
  if (rc != MOSQ_ERR_SUCCESS)
    spdlog::warn("MQTT output: cannot reach {} yet ({}); retrying", options_.url,
                 mosquitto_strerror(rc));
  if (mosquitto_loop_start(mosq_) != MOSQ_ERR_SUCCESS) {
    mosquitto_destroy(mosq_);
    throw std::runtime_error("MQTT output: cannot start the network thread");
  }
}

MqttOut::~MqttOut() {
  if (!mosq_) return;
  mosquitto_disconnect(mosq_);
  mosquitto_loop_stop(mosq_, false);
  mosquitto_destroy(mosq_);
}

void MqttOut::publish(const std::string& subtopic, const std::string& payload, int qos) {
  const std::string topic = options_.prefix + "/" + subtopic;
  const int rc = mosquitto_publish(mosq_, nullptr, topic.c_str(), static_cast<int>(payload.size()),
                                   payload.data(), qos, false);
  if (rc == MOSQ_ERR_SUCCESS)
    published_.fetch_add(1, std::memory_order_relaxed);
  else
    failed_.fetch_add(1, std::memory_order_relaxed);
}

}  // namespace landmarc::hub
