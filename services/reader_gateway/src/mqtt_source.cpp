// --source mqtt: detections from an MQTT broker (ESPresense nodes, Ruuvi
// gateways, bridges publishing the LANDMARC JSON format). libmosquitto,
// driven by the gateway's own thread with mosquitto_loop(), so messages are
// decoded and batched on one thread as for every other source.
//
// No loss across restarts: QoS 1 subscriptions in a persistent session (a
// fixed client id, clean session off), so the broker queues what arrives
// while the gateway is away and delivers it when it is back; when the broker
// goes away the gateway reconnects with exponential back-off (0.5 s doubling
// to 30 s).
#include <fmt/format.h>
#include <mosquitto.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <fstream>
#include <thread>

#include "batcher.hpp"
#include "landmarc/csv.hpp"
#include "landmarc/gateway/gateway.hpp"
#include "landmarc/gateway/payloads.hpp"
#include "landmarc/gateway/source.hpp"
#include "landmarc/input_limits.hpp"
#include "landmarc/secret_file.hpp"

namespace landmarc::gateway {

namespace {

struct Subscription {
  std::string filter;
  PayloadFormat format;
};

struct BrokerUrl {
  std::string host;
  int port = 1883;
  bool tls = false;
};

BrokerUrl parse_url(const std::string& url) {
  BrokerUrl b;
  std::string_view rest = url;
  if (rest.starts_with("mqtt://")) {
    rest.remove_prefix(7);
  } else if (rest.starts_with("mqtts://")) {
    rest.remove_prefix(8);
    b.tls = true;
    b.port = 8883;
  } else {
    throw dds::ConfigError(
        fmt::format("--mqtt-url: '{}' is not mqtt://HOST[:PORT] or mqtts://HOST[:PORT]", url));
  }
  if (!rest.empty() && rest.back() == '/') rest.remove_suffix(1);
  const auto colon = rest.rfind(':');
  const auto bracket = rest.rfind(']');
  if (colon != rest.npos && (bracket == rest.npos || colon > bracket)) {
    const auto port = parse_finite(rest.substr(colon + 1));
    if (!port || *port < 1 || *port > 65535 || *port != static_cast<int>(*port))
      throw dds::ConfigError(fmt::format("--mqtt-url: bad port in '{}'", url));
    b.port = static_cast<int>(*port);
    rest = rest.substr(0, colon);
  }
  if (rest.size() >= 2 && rest.front() == '[' && rest.back() == ']')
    rest = rest.substr(1, rest.size() - 2);
  if (rest.empty()) throw dds::ConfigError(fmt::format("--mqtt-url: no host in '{}'", url));
  b.host = std::string(rest);
  return b;
}

// mosquitto_lib_init/cleanup once per source.
struct MosquittoLibrary {
  MosquittoLibrary() { mosquitto_lib_init(); }
  ~MosquittoLibrary() { mosquitto_lib_cleanup(); }
  MosquittoLibrary(const MosquittoLibrary&) = delete;
  MosquittoLibrary& operator=(const MosquittoLibrary&) = delete;
};

class MqttSource final : public Source {
 public:
  explicit MqttSource(const SourceContext& c)
      : options_(c.options), site_(c.site), ingest_(c.ingest), url_(parse_url(c.options.mqtt_url)) {
    const auto& o = c.options;
    if (o.mqtt_subscribe.empty())
      throw dds::ConfigError("--source mqtt needs --mqtt-subscribe FILTER=FORMAT");
    for (const auto& s : o.mqtt_subscribe) {
      const auto eq = s.rfind('=');
      const auto format =
          eq == std::string::npos ? std::nullopt : parse_payload_format(s.substr(eq + 1));
      if (!format || *format == PayloadFormat::Minew || eq == 0)
        throw dds::ConfigError(fmt::format(
            "--mqtt-subscribe: '{}' is not FILTER=FORMAT with FORMAT espresense, ruuvi or "
            "landmarc",
            s));
      const std::string filter = s.substr(0, eq);
      if (mosquitto_sub_topic_check(filter.c_str()) != MOSQ_ERR_SUCCESS)
        throw dds::ConfigError(fmt::format("--mqtt-subscribe: '{}' is not a topic filter", filter));
      subscriptions_.push_back({filter, *format});
    }
    if (!o.id_map.empty()) ids_ = IdMap::load(o.id_map);
    ids_.learn_site(c.site);
    if (!o.mqtt_password_file.empty()) {
      try {
        password_ = read_secret_file(o.mqtt_password_file);
      } catch (const std::runtime_error& e) {
        throw dds::ConfigError(fmt::format("--mqtt-password-file: {}", e.what()));
      }
    }
    if (!o.mqtt_password_file.empty() && o.mqtt_username.empty())
      throw dds::ConfigError("--mqtt-password-file needs --mqtt-username");
    if (o.mqtt_cert.empty() != o.mqtt_key.empty())
      throw dds::ConfigError("--mqtt-cert and --mqtt-key are given together");
    if (!url_.tls && (!o.mqtt_ca.empty() || !o.mqtt_cert.empty()))
      throw dds::ConfigError("--mqtt-ca, --mqtt-cert and --mqtt-key need an mqtts:// URL");
    for (const auto* f : {&o.mqtt_ca, &o.mqtt_cert, &o.mqtt_key})
      if (!f->empty() && !std::ifstream(*f))
        throw dds::ConfigError(
            fmt::format("--mqtt-ca/--mqtt-cert/--mqtt-key: cannot read '{}'", *f));
    mosq_ = mosquitto_new(o.mqtt_client_id.c_str(), /*clean_session=*/false, this);
    if (!mosq_) throw dds::DdsError("mosquitto_new failed");
    mosquitto_int_option(mosq_, MOSQ_OPT_PROTOCOL_VERSION, MQTT_PROTOCOL_V311);
    if (!o.mqtt_username.empty())
      check(mosquitto_username_pw_set(mosq_, o.mqtt_username.c_str(),
                                      password_.empty() ? nullptr : password_.c_str()),
            "mosquitto_username_pw_set");
    if (url_.tls) {
      const char* ca = o.mqtt_ca.empty() ? nullptr : o.mqtt_ca.c_str();
      check(mosquitto_tls_set(mosq_, ca, ca ? nullptr : "/etc/ssl/certs",
                              o.mqtt_cert.empty() ? nullptr : o.mqtt_cert.c_str(),
                              o.mqtt_key.empty() ? nullptr : o.mqtt_key.c_str(), nullptr),
            "--mqtt-ca/--mqtt-cert/--mqtt-key");
    }
    mosquitto_connect_with_flags_callback_set(mosq_, [](mosquitto*, void* self, int rc, int flags) {
      static_cast<MqttSource*>(self)->on_connect(rc, flags);
    });
    mosquitto_message_callback_set(mosq_, [](mosquitto*, void* self, const mosquitto_message* m) {
      static_cast<MqttSource*>(self)->on_message(*m);
    });
    std::string subs;
    for (const auto& s : subscriptions_)
      subs += fmt::format("{}{} ({})", subs.empty() ? "" : ", ", s.filter, to_string(s.format));
    spdlog::info("mqtt: broker {}:{}{}, client id '{}' (persistent session, QoS 1), {}{}",
                 url_.host, url_.port, url_.tls ? " over TLS" : "", o.mqtt_client_id, subs,
                 ids_.size() ? fmt::format(", {} mapped ids", ids_.size()) : "");
  }
  ~MqttSource() override {
    if (mosq_) mosquitto_destroy(mosq_);
  }

  int run(SourceHost& host, dds::StopSource& stop) override {
    // Until the readings have a subscriber, the broker keeps what arrives
    // (QoS 1): connecting first would publish the queued messages to nobody.
    host.wait_for_subscriber(stop);
    auto& batcher = host.batcher();
    sink_ = &batcher;
    using Clock = std::chrono::steady_clock;
    auto backoff = kFirstBackoff;
    bool have_socket = false;
    while (!stop.stop_requested()) {
      if (!have_socket) {
        const int rc = mosquitto_connect(mosq_, url_.host.c_str(), url_.port, kKeepAlive);
        if (rc == MOSQ_ERR_SUCCESS) {
          have_socket = true;
        } else {
          spdlog::warn("mqtt: cannot connect to {}:{}: {}; again in {} s", url_.host, url_.port,
                       mosquitto_strerror(rc), std::chrono::duration<double>(backoff).count());
          const auto until = Clock::now() + backoff;
          while (Clock::now() < until && !stop.stop_requested()) {
            batcher.maybe_flush(nullptr);
            host.heartbeat();
            std::this_thread::sleep_for(std::chrono::milliseconds(50));
          }
          backoff = std::min(backoff * 2, kMaxBackoff);
          continue;
        }
      }
      const int wait_ms = static_cast<int>(std::clamp<long>(
          std::chrono::duration_cast<std::chrono::milliseconds>(batcher.time_to_flush()).count(), 1,
          100));
      const int rc = mosquitto_loop(mosq_, wait_ms, 1);
      if (rc != MOSQ_ERR_SUCCESS) {
        have_socket = false;
        if (connected_)
          spdlog::warn("mqtt: connection to {}:{} lost: {}", url_.host, url_.port,
                       mosquitto_strerror(rc));
        connected_ = false;
      }
      if (connected_) backoff = kFirstBackoff;
      batcher.maybe_flush(nullptr);
      host.heartbeat();
    }
    host.drain();
    if (have_socket) {
      mosquitto_disconnect(mosq_);
      mosquitto_loop(mosq_, 100, 1);
    }
    spdlog::info("mqtt source stopped: {} messages, {} detections published, {} rejected",
                 messages_, published_, rejected_);
    return dds::kExitOk;
  }

 private:
  static constexpr int kKeepAlive = 30;
  static constexpr std::chrono::milliseconds kFirstBackoff{500};
  static constexpr std::chrono::milliseconds kMaxBackoff{30000};

  static void check(int rc, const char* what) {
    if (rc != MOSQ_ERR_SUCCESS)
      throw dds::ConfigError(fmt::format("{}: {}", what, mosquitto_strerror(rc)));
  }

  void on_connect(int rc, int flags) {
    if (rc != 0) {
      spdlog::error("mqtt: broker {}:{} refused the connection: {}", url_.host, url_.port,
                    mosquitto_connack_string(rc));
      return;
    }
    connected_ = true;
    // The session keeps subscriptions, but a broker that lost its state
    // (no persistence) needs them again; subscribing twice is harmless.
    for (const auto& s : subscriptions_) {
      const int r = mosquitto_subscribe(mosq_, nullptr, s.filter.c_str(), 1);
      if (r != MOSQ_ERR_SUCCESS)
        spdlog::error("mqtt: cannot subscribe to '{}': {}", s.filter, mosquitto_strerror(r));
    }
    spdlog::info("mqtt: connected to {}:{} ({})", url_.host, url_.port,
                 (flags & 1) ? "session resumed: queued messages follow" : "new session");
  }

  void on_message(const mosquitto_message& m) {
    ++messages_;
    const std::string_view topic(m.topic ? m.topic : "");
    const std::string peer = "mqtt " + escape_for_log(topic, 128);
    const auto size = static_cast<std::size_t>(std::max(m.payloadlen, 0));
    if (size > options_.mqtt_max_payload) {
      ++rejected_;
      return ingest_.reject(peer, Reject::Oversized, {},
                            fmt::format("{} bytes, limit {}", size, options_.mqtt_max_payload));
    }
    const Subscription* sub = nullptr;
    for (const auto& s : subscriptions_) {
      bool match = false;
      if (mosquitto_topic_matches_sub(s.filter.c_str(), m.topic, &match) == MOSQ_ERR_SUCCESS &&
          match) {
        sub = &s;
        break;
      }
    }
    if (!sub) {
      ++rejected_;
      return ingest_.reject(peer, Reject::BadTopic, {}, "matches no --mqtt-subscribe filter");
    }
    const double receive_s = static_cast<double>(dds::wall_ns()) / 1e9;
    decoded_.detections.clear();
    decoded_.rejects.clear();
    decode_payload(sub->format, topic, std::string_view(static_cast<const char*>(m.payload), size),
                   {}, site_, ids_, receive_s, decoded_);
    for (const auto& [r, id] : decoded_.rejects) ingest_.reject(peer, r, id);
    rejected_ += decoded_.rejects.size();
    for (auto& d : decoded_.detections) {
      if (options_.event_time == "receive") d.time_s = receive_s;
      if (ingest_.admit(d, receive_s, peer, *sink_))
        ++published_;
      else
        ++rejected_;
    }
  }

  const GatewayOptions& options_;
  const Site& site_;
  LiveIngest& ingest_;
  BrokerUrl url_;
  std::vector<Subscription> subscriptions_;
  IdMap ids_;
  std::string password_;
  MosquittoLibrary library_;
  mosquitto* mosq_ = nullptr;
  DetectionSink* sink_ = nullptr;
  DecodeResult decoded_;
  bool connected_ = false;
  std::uint64_t messages_ = 0, published_ = 0, rejected_ = 0;
};

}  // namespace

std::unique_ptr<Source> make_mqtt_source(const SourceContext& c) {
  return std::make_unique<MqttSource>(c);
}

}  // namespace landmarc::gateway
