// Live ingest throughput, measured in one run on this machine:
//
//   1. mosquitto's own delivery rate: the same QoS 1 messages to a
//      subscriber that only counts them (QoS 1 subscription);
//   2. MQTT through the gateway: the same messages, the gateway subscribed
//      at QoS 1 in its persistent session, counted as detections arriving
//      on landmarc/internal/readings (DDS) here;
//   3. HTTP: batched POSTs to the gateway's HTTP source from several
//      keep-alive clients, counted on DDS the same way.
//
// Each message carries a batch of detections in the LANDMARC JSON format.
// Prints detections/s for each and the gateway-to-broker ratio.
//
//   bench_ingest_mqtt [--messages N] [--batch B] [--http-clients C] [--repeats R]
#include <fmt/format.h>
#include <mosquitto.h>
#include <netinet/in.h>
#include <pwd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>
#include <thread>
#include <vector>

#include "landmarc/dds/node.hpp"
#include "landmarc/dds/topics.hpp"
#include "landmarc/process.hpp"
#include "landmarc_internalPubSubTypes.h"
// Last: <resolv.h>, which httplib pulls in, defines a macro `_res`.
#include <httplib.h>

namespace landmarc::bench {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof a;
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(fd);
  return ntohs(a.sin_port);
}

double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

// The messages: `batch` detections each, every reader and tag of the small
// BLE site in turn, exact event times.
std::vector<std::string> make_messages(int messages, int batch) {
  const char* readers[] = {"R1", "R2", "R3", "R4"};
  const char* tags[] = {"REF1", "REF2", "REF3", "REF4", "T1", "T2", "T3", "T4"};
  std::vector<std::string> out;
  out.reserve(static_cast<std::size_t>(messages));
  long n = 0;
  for (int m = 0; m < messages; ++m) {
    std::string s = "[";
    for (int i = 0; i < batch; ++i, ++n)
      s += fmt::format(R"({}{{"reader_id":"{}","tag_id":"{}","value":{:.1f},"time_s":{:.3f}}})",
                       i ? "," : "", readers[n % 4], tags[(n / 4) % 8], -40.0 - (n % 500) * 0.1,
                       1.0 + static_cast<double>(n) * 1e-3);
    out.push_back(s + "]");
  }
  return out;
}

struct Mosquitto {
  explicit Mosquitto(const char* id, bool clean = true) {
    m = mosquitto_new(id, clean, this);
    mosquitto_int_option(m, MOSQ_OPT_PROTOCOL_VERSION, MQTT_PROTOCOL_V311);
    mosquitto_max_inflight_messages_set(m, 1000);
  }
  ~Mosquitto() {
    mosquitto_disconnect(m);
    mosquitto_loop_stop(m, true);
    mosquitto_destroy(m);
  }
  bool connect(int port) {
    return mosquitto_connect(m, "127.0.0.1", port, 30) == MOSQ_ERR_SUCCESS &&
           mosquitto_loop_start(m) == MOSQ_ERR_SUCCESS;
  }
  mosquitto* m;
};

// Publishes every message at QoS 1 as fast as the broker acknowledges
// them; returns false when the broker did not acknowledge them all.
bool publish_all(int port, const std::vector<std::string>& messages) {
  Mosquitto pub(nullptr);
  std::atomic<int> acked{0};
  mosquitto_user_data_set(pub.m, &acked);
  mosquitto_publish_callback_set(
      pub.m, [](mosquitto*, void* a, int) { static_cast<std::atomic<int>*>(a)->fetch_add(1); });
  if (!pub.connect(port)) return false;
  for (const auto& s : messages) {
    if (mosquitto_publish(pub.m, nullptr, "bench/landmarc", static_cast<int>(s.size()), s.data(), 1,
                          false) != MOSQ_ERR_SUCCESS)
      return false;
  }
  for (int i = 0; i < 6000 && acked.load() < static_cast<int>(messages.size()); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  return acked.load() == static_cast<int>(messages.size());
}

// mosquitto's own rate: a QoS 1 subscriber that counts.
double broker_rate(int port, const std::vector<std::string>& messages, int batch) {
  Mosquitto sub("bench-counter");
  std::atomic<int> got{0};
  std::atomic<bool> subscribed{false};
  struct State {
    std::atomic<int>* got;
    std::atomic<bool>* subscribed;
  } state{&got, &subscribed};
  mosquitto_user_data_set(sub.m, &state);
  mosquitto_message_callback_set(sub.m, [](mosquitto*, void* s, const mosquitto_message*) {
    static_cast<State*>(s)->got->fetch_add(1, std::memory_order_relaxed);
  });
  mosquitto_subscribe_callback_set(sub.m, [](mosquitto*, void* s, int, int, const int*) {
    *static_cast<State*>(s)->subscribed = true;
  });
  if (!sub.connect(port)) return 0;
  mosquitto_subscribe(sub.m, nullptr, "bench/#", 1);
  for (int i = 0; i < 500 && !subscribed; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const auto start = Clock::now();
  std::thread publisher([&] { publish_all(port, messages); });
  while (got.load() < static_cast<int>(messages.size()) && seconds_since(start) < 120)
    std::this_thread::sleep_for(std::chrono::microseconds(200));
  const double s = seconds_since(start);
  publisher.join();
  if (got.load() < static_cast<int>(messages.size())) return 0;
  return static_cast<double>(messages.size()) * batch / s;
}

// Detections arriving on landmarc/internal/readings.
class DdsCounter {
 public:
  explicit DdsCounter(int domain) {
    dds::load_qos_profiles(LANDMARC_QOS_FILE);
    node_ = std::make_unique<dds::Node>(dds::NodeOptions{domain, "bench-ingest", "shm"});
    reader_ = node_->reader<bus::ReadingBatchPubSubType>(dds::kReadings);
  }
  // Until `n` more detections arrived (or `timeout_s`); seconds taken from `start`.
  double wait(std::size_t n, Clock::time_point start, double timeout_s = 120) {
    const auto target = total_ + n;
    while (total_ < target && seconds_since(start) < timeout_s) {
      if (!reader_.drain(
              [this](const bus::ReadingBatch& b, const auto&) { total_ += b.detections().size(); }))
        std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
    return total_ >= target ? seconds_since(start) : -1;
  }
  int matched() const { return reader_.matched(); }

 private:
  std::unique_ptr<dds::Node> node_;
  dds::Reader<bus::ReadingBatch> reader_;
  std::size_t total_ = 0;
};

process::Child gateway(const fs::path& dir, int domain, const std::vector<std::string>& source,
                       const std::string& log) {
  process::SpawnOptions o;
  o.argv = {std::string(LANDMARC_SERVICE_DIR) + "/landmarc-gateway",
            "--site",
            LANDMARC_FIXTURES "/small-rssi-ble.json",
            "--domain",
            std::to_string(domain),
            "--id",
            "bench",
            "--qos-profiles",
            LANDMARC_QOS_FILE,
            "--max-clock-skew",
            "1e10",
            "--log-level",
            "info"};
  o.argv.insert(o.argv.end(), source.begin(), source.end());
  o.log = (dir / log).string();
  o.truncate_log = true;
  o.parent_death_signal = SIGKILL;
  return process::Child(o);
}

bool log_has(const fs::path& path, const std::string& needle, double timeout_s) {
  const auto start = Clock::now();
  while (seconds_since(start) < timeout_s) {
    if (process::read_text(path.string()).find(needle) != std::string::npos) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return false;
}

double gateway_mqtt_rate(const fs::path& dir, int domain, int port,
                         const std::vector<std::string>& messages, int batch, DdsCounter& dds) {
  const auto client_id = fmt::format("bench-gw-{}", ::getpid());
  auto gw = gateway(dir, domain,
                    {"--source", "mqtt", "--mqtt-url", fmt::format("mqtt://127.0.0.1:{}", port),
                     "--mqtt-subscribe", "bench/#=landmarc", "--mqtt-client-id", client_id},
                    "gw-mqtt.log");
  if (!log_has(dir / "gw-mqtt.log", "mqtt: connected", 30)) {
    std::cerr << process::read_text((dir / "gw-mqtt.log").string());
    return 0;
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // the subscription
  const auto start = Clock::now();
  std::thread publisher([&] { publish_all(port, messages); });
  const double s = dds.wait(messages.size() * static_cast<std::size_t>(batch), start);
  publisher.join();
  gw.stop();
  {
    // Ends the gateway's persistent session, so that the broker does not
    // queue the next runs' messages for it.
    Mosquitto clean(client_id.c_str(), true);
    clean.connect(port);
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  return s > 0 ? static_cast<double>(messages.size()) * batch / s : 0;
}

double gateway_http_rate(const fs::path& dir, int domain, const std::vector<std::string>& messages,
                         int batch, int clients, DdsCounter& dds) {
  const int port = free_port();
  auto gw = gateway(dir, domain,
                    {"--source", "http", "--listen", fmt::format("127.0.0.1:{}", port),
                     "--http-threads", std::to_string(std::max(clients, 2))},
                    "gw-http.log");
  // Ready once a POST is taken (503 until the counter here is matched).
  bool ready = false;
  for (int i = 0; i < 600 && !ready; ++i) {
    httplib::Client c("127.0.0.1", port);
    const auto r = c.Post("/ingest/landmarc", "[]", "application/json");
    ready = r && r->status == 200;
    if (!ready) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (!ready) {
    std::cerr << process::read_text((dir / "gw-http.log").string());
    return 0;
  }
  std::atomic<std::size_t> next{0};
  std::atomic<bool> failed{false};
  const auto start = Clock::now();
  std::vector<std::thread> threads;
  for (int t = 0; t < clients; ++t)
    threads.emplace_back([&] {
      httplib::Client c("127.0.0.1", port);
      c.set_keep_alive(true);
      c.set_tcp_nodelay(true);
      for (std::size_t i; (i = next.fetch_add(1)) < messages.size();) {
        const auto r = c.Post("/ingest/landmarc", messages[i], "application/json");
        if (!r || r->status != 200) failed = true;
      }
    });
  for (auto& t : threads) t.join();
  const double s = dds.wait(messages.size() * static_cast<std::size_t>(batch), start);
  gw.stop();
  if (failed) std::cerr << "http: some POSTs failed\n";
  return s > 0 && !failed ? static_cast<double>(messages.size()) * batch / s : 0;
}

int run(int argc, char** argv) {
  int messages = 2000, batch = 100, clients = 2, repeats = 3;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    const int v = std::atoi(argv[i + 1]);
    if (a == "--messages")
      messages = v;
    else if (a == "--batch")
      batch = v;
    else if (a == "--http-clients")
      clients = v;
    else if (a == "--repeats")
      repeats = v;
    else {
      std::cerr << "usage: bench_ingest_mqtt [--messages N] [--batch B] [--http-clients C] "
                   "[--repeats R]\n";
      return 2;
    }
  }
  if (messages < 1 || batch < 1 || clients < 1 || repeats < 1) return 2;
  mosquitto_lib_init();
  const auto dir = fs::temp_directory_path() / fmt::format("bench-ingest-mqtt-{}", ::getpid());
  fs::create_directories(dir);
  const int port = free_port();
  std::ofstream(dir / "mosquitto.conf") << fmt::format(
      "listener {} 127.0.0.1\nallow_anonymous true\nmax_queued_messages 0\n"
      "max_inflight_messages 1000\nuser {}\n",
      port, ::getpwuid(::geteuid())->pw_name);
  process::SpawnOptions o;
  o.argv = {"/usr/sbin/mosquitto", "-c", (dir / "mosquitto.conf").string()};
  o.log = (dir / "mosquitto.log").string();
  o.parent_death_signal = SIGKILL;
  process::Child broker(o);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const int domain = 150 + static_cast<int>(::getpid() % 50);
  DdsCounter dds(domain);

  const auto msgs = make_messages(messages, batch);
  std::size_t bytes = 0;
  for (const auto& m : msgs) bytes += m.size();
  fmt::print("{} messages of {} detections ({:.0f} bytes each), {} repeats, best of each:\n",
             messages, batch, static_cast<double>(bytes) / messages, repeats);
  double best_broker = 0, best_mqtt = 0, best_http = 0;
  for (int r = 0; r < repeats; ++r) {
    best_broker = std::max(best_broker, broker_rate(port, msgs, batch));
    best_mqtt = std::max(best_mqtt, gateway_mqtt_rate(dir, domain, port, msgs, batch, dds));
    best_http = std::max(best_http, gateway_http_rate(dir, domain, msgs, batch, clients, dds));
  }
  fmt::print("  mosquitto to a counting QoS 1 subscriber: {:>12.0f} detections/s\n", best_broker);
  fmt::print(
      "  MQTT through the gateway into DDS:        {:>12.0f} detections/s  ({:.2f}x the "
      "broker)\n",
      best_mqtt, best_broker > 0 ? best_mqtt / best_broker : 0);
  fmt::print("  HTTP POSTs ({} clients) into DDS:          {:>12.0f} detections/s\n", clients,
             best_http);
  broker.stop();
  fs::remove_all(dir);
  mosquitto_lib_cleanup();
  return best_broker > 0 && best_mqtt > 0 && best_http > 0 ? 0 : 1;
}

}  // namespace
}  // namespace landmarc::bench

int main(int argc, char** argv) { return landmarc::bench::run(argc, argv); }
