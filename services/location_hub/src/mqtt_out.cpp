#include "landmarc/hub_service/mqtt_out.hpp"

#include <fmt/format.h>
#include <mosquitto.h>
#include <openssl/pem.h>
#include <openssl/ssl.h>
#include <openssl/x509.h>
#include <spdlog/spdlog.h>

#include "landmarc/secret_file.hpp"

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

constexpr const char* kSystemCaPath = "/etc/ssl/certs";

// At least one PEM certificate in `path`, or why not: libmosquitto would
// only find out at the first connection attempt.
void check_pem_certificate(const std::string& flag, const std::string& path) {
  FILE* f = std::fopen(path.c_str(), "r");
  if (!f) throw std::invalid_argument(fmt::format("{} {}: cannot open", flag, path));
  X509* cert = PEM_read_X509(f, nullptr, nullptr, nullptr);
  std::fclose(f);
  if (!cert)
    throw std::invalid_argument(fmt::format("{} {}: no PEM certificate in it", flag, path));
  X509_free(cert);
}

}  // namespace

MqttOut::MqttOut(const MqttOutOptions& options) : options_(options) {
  std::string_view rest = options_.url;
  const bool tls = rest.starts_with("mqtts://");
  if (!tls && !rest.starts_with("mqtt://"))
    throw std::invalid_argument(fmt::format(
        "--mqtt-url: '{}' is not mqtt://HOST[:PORT] or mqtts://HOST[:PORT]", options_.url));
  rest.remove_prefix(tls ? 8 : 7);
  if (!tls && (!options_.ca_file.empty() || !options_.cert_file.empty()))
    throw std::invalid_argument("--mqtt-ca and --mqtt-cert need an mqtts:// --mqtt-url");
  if (options_.cert_file.empty() != options_.key_file.empty())
    throw std::invalid_argument("--mqtt-cert and --mqtt-key go together");
  int port = tls ? 8883 : 1883;
  if (const auto colon = rest.rfind(':'); colon != std::string_view::npos) {
    const auto digits = rest.substr(colon + 1);
    auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), port);
    if (ec != std::errc() || end != digits.data() + digits.size() || port < 1 || port > 65535)
      throw std::invalid_argument(fmt::format("--mqtt-url: bad port in '{}'", options_.url));
    rest = rest.substr(0, colon);
  }
  if (rest.empty()) throw std::invalid_argument("--mqtt-url: no host");
  const std::string host(rest);
  if (!options_.password_file.empty() && options_.username.empty())
    throw std::invalid_argument("--mqtt-password-file needs --mqtt-username");
  std::string password;
  if (!options_.password_file.empty()) {
    try {
      password = read_secret_file(options_.password_file);
    } catch (const std::runtime_error& e) {
      throw std::invalid_argument(fmt::format("--mqtt-password-file: {}", e.what()));
    }
  }
  if (!tls && !password.empty())
    spdlog::warn("MQTT output: the password goes to {} unencrypted; use mqtts:// for TLS",
                 options_.url);
  // Checked before the client exists, so a refusal leaves nothing to free.
  if (!options_.ca_file.empty()) check_pem_certificate("--mqtt-ca", options_.ca_file);
  if (!options_.cert_file.empty()) check_pem_certificate("--mqtt-cert", options_.cert_file);
  init_library();
  mosq_ = mosquitto_new(options_.client_id.c_str(), true, this);
  if (!mosq_) throw std::runtime_error("mosquitto_new failed");
  if (!options_.username.empty() &&
      mosquitto_username_pw_set(mosq_, options_.username.c_str(),
                                password.empty() ? nullptr : password.c_str()) !=
          MOSQ_ERR_SUCCESS) {
    mosquitto_destroy(mosq_);
    mosq_ = nullptr;
    throw std::invalid_argument("--mqtt-username: not a valid MQTT user name");
  }
  if (tls) {
    // Without --mqtt-ca, the system's CA certificates (Debian's ca-certificates).
    const int trc =
        mosquitto_tls_set(mosq_, options_.ca_file.empty() ? nullptr : options_.ca_file.c_str(),
                          options_.ca_file.empty() ? kSystemCaPath : nullptr,
                          options_.cert_file.empty() ? nullptr : options_.cert_file.c_str(),
                          options_.key_file.empty() ? nullptr : options_.key_file.c_str(), nullptr);
    // Peer verification and the host name check stay on (no tls_insecure).
    const int orc = trc == MOSQ_ERR_SUCCESS
                        ? mosquitto_tls_opts_set(mosq_, SSL_VERIFY_PEER, "tlsv1.2", nullptr)
                        : trc;
    if (orc != MOSQ_ERR_SUCCESS) {
      mosquitto_destroy(mosq_);
      mosq_ = nullptr;
      throw std::invalid_argument(
          fmt::format("--mqtt-ca/--mqtt-cert: {}", mosquitto_strerror(orc)));
    }
  }
  // libmosquitto says why a connection failed (a certificate that does not
  // verify, a refused handshake) only through its log: errors become
  // warnings here: the first ten while disconnected, then one in a hundred.
  mosquitto_log_callback_set(mosq_, [](mosquitto*, void* self, int level, const char* text) {
    if (level != MOSQ_LOG_ERR || !text) return;
    auto* out = static_cast<MqttOut*>(self);
    if (const auto n = out->log_errors_.fetch_add(1); n < 10 || n % 100 == 0)
      spdlog::warn("MQTT output {}: {}", out->options_.url, text);
  });
  mosquitto_connect_callback_set(mosq_, [](mosquitto*, void* self, int rc) {
    auto* out = static_cast<MqttOut*>(self);
    out->connected_ = rc == 0;
    if (rc == 0) out->log_errors_ = 0;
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
    mosq_ = nullptr;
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
