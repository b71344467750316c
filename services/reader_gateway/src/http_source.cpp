// --source http: readers and BLE gateways that POST JSON (Ruuvi Gateway's
// HTTP batch, Minew-style arrays, the LANDMARC JSON format). cpp-httplib,
// the project's HTTP server already, built by Debian with OpenSSL, so the
// same --tls-* files serve HTTPS.
//
//   POST /ingest/landmarc          body: LANDMARC JSON (one or an array)
//   POST /ingest/ruuvi             body: {"data": {"gw_mac", "tags": {...}}}
//   POST /ingest/minew?reader=ID   body: [{"mac", "rssi", "timestamp"}, ...]
//
// Answers: 200 {"accepted": n, "rejected": m} (detections of unknown tags
// and the like are counted, the rest is published: a gateway must not
// resend a batch forever for one stranger tag); 400 with the reason when
// the body as a whole is not the format; 401 without a valid bearer token
// (--tokens); 403 from outside --allow, or for a body naming another
// reader than the token's; 413 above --max-body-bytes; 503 while no
// aggregator is matched (nothing would receive the detections).
//
// Concurrency is bounded: --http-threads workers, and at most
// --max-connections accepted connections at once; further ones wait in the
// kernel's listen backlog (each wait counted as connection_limit).
#include <arpa/inet.h>
#include <fmt/format.h>
#include <netinet/in.h>
#include <spdlog/spdlog.h>
#include <sys/socket.h>

#include <condition_variable>
#include <csignal>
#include <deque>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>

#include "batcher.hpp"
#include "landmarc/csv.hpp"
#include "landmarc/gateway/access.hpp"
#include "landmarc/gateway/gateway.hpp"
#include "landmarc/gateway/payloads.hpp"
#include "landmarc/gateway/source.hpp"
#include "landmarc/gateway/transport.hpp"
#include "landmarc/input_limits.hpp"
// Last: <resolv.h>, which httplib pulls in, defines a macro `_res`.
#include <httplib.h>

namespace landmarc::gateway {

namespace {

// httplib's thread pool with a bound on accepted connections: enqueue()
// runs on the accept thread, so waiting there for a free slot leaves new
// connections in the kernel's backlog instead of in memory.
class BoundedPool final : public httplib::TaskQueue {
 public:
  BoundedPool(std::size_t threads, std::size_t max_connections, GatewayCounters& counters)
      : max_(std::max(max_connections, threads)), counters_(counters) {
    for (std::size_t i = 0; i < threads; ++i) workers_.emplace_back([this] { work(); });
  }
  ~BoundedPool() override { shutdown(); }

  void enqueue(std::function<void()> fn) override {
    std::unique_lock lock(mutex_);
    if (jobs_.size() + busy_ >= max_) {
      counters_.refuse(Refusal::ConnectionLimit);
      space_.wait(lock, [this] { return stopping_ || jobs_.size() + busy_ < max_; });
    }
    jobs_.push_back(std::move(fn));
    counters_.connections_open.fetch_add(1);
    work_.notify_one();
  }

  void shutdown() override {
    {
      std::lock_guard lock(mutex_);
      if (stopping_) return;
      stopping_ = true;
    }
    work_.notify_all();
    space_.notify_all();
    for (auto& t : workers_) t.join();
  }

 private:
  void work() {
    std::unique_lock lock(mutex_);
    while (true) {
      work_.wait(lock, [this] { return stopping_ || !jobs_.empty(); });
      if (jobs_.empty()) return;  // stopping, and every accepted connection served
      auto fn = std::move(jobs_.front());
      jobs_.pop_front();
      ++busy_;
      lock.unlock();
      fn();
      lock.lock();
      --busy_;
      counters_.connections_open.fetch_sub(1);
      counters_.connections_closed.fetch_add(1);
      space_.notify_one();
    }
  }

  std::size_t max_;
  GatewayCounters& counters_;
  std::mutex mutex_;
  std::condition_variable work_, space_;
  std::deque<std::function<void()>> jobs_;
  std::size_t busy_ = 0;
  bool stopping_ = false;
  std::vector<std::thread> workers_;
};

// The peer of a request as a sockaddr, for the allow-list.
bool peer_address(const std::string& text, sockaddr_storage& out) {
  out = {};
  auto* v4 = reinterpret_cast<sockaddr_in*>(&out);
  if (inet_pton(AF_INET, text.c_str(), &v4->sin_addr) == 1) {
    v4->sin_family = AF_INET;
    return true;
  }
  auto* v6 = reinterpret_cast<sockaddr_in6*>(&out);
  if (inet_pton(AF_INET6, text.c_str(), &v6->sin6_addr) == 1) {
    v6->sin6_family = AF_INET6;
    return true;
  }
  return false;
}

// Whole-body rejects: the body is not the format at all (400).
bool malformed(Reject r) {
  switch (r) {
    case Reject::MalformedJson:
    case Reject::WrongType:
    case Reject::MissingField:
    case Reject::BadTopic:
    case Reject::BadValue:
    case Reject::BadTime:
    case Reject::EmptyId:
      return true;
    default:
      return false;
  }
}

void answer(httplib::Response& res, int status, const std::string& error) {
  res.status = status;
  res.set_content(nlohmann::json{{"error", error}}.dump() + "\n", "application/json");
}

class HttpSource final : public Source {
 public:
  explicit HttpSource(const SourceContext& c)
      : options_(c.options),
        site_(c.site),
        counters_(c.counters),
        ingest_(c.ingest),
        allow_(c.options.allow) {
    const auto& o = c.options;
    // OpenSSL writes to the socket with write(): a client gone mid-answer
    // must be an EPIPE for that request, not the end of the gateway.
    std::signal(SIGPIPE, SIG_IGN);
    if (o.listen.size() != 1 || !o.listen_proto.empty())
      throw dds::ConfigError("--source http needs one --listen HOST:PORT (and no --listen-proto)");
    if (!o.tokens.empty()) tokens_ = TokenTable::load(o.tokens, c.site);
    if (!o.id_map.empty()) ids_ = IdMap::load(o.id_map);
    ids_.learn_site(c.site);
    if (!o.tls_cert.empty()) {
      // Checks the files with a message naming the flag and the file.
      const TlsContext check(o.tls_cert, o.tls_key, o.tls_client_ca);
      server_ = std::make_unique<httplib::SSLServer>(
          o.tls_cert.c_str(), o.tls_key.c_str(),
          o.tls_client_ca.empty() ? nullptr : o.tls_client_ca.c_str());
    } else {
      server_ = std::make_unique<httplib::Server>();
    }
    if (!server_->is_valid()) throw dds::ConfigError("--tls-cert/--tls-key: cannot set up TLS");
    configure();
    bind(o.listen.front());
    spdlog::info(
        "http ingest on port {}: {}; {}; {}; {} threads, at most {} connections, bodies up to {} "
        "bytes{}",
        port_,
        allow_.empty() ? std::string("any address")
                       : fmt::format("{} allowed ranges", allow_.size()),
        tokens_ ? fmt::format("bearer tokens for {} of {} readers", tokens_->size(),
                              c.site.reader_count())
                : std::string("no reader authentication"),
        o.tls_cert.empty()        ? "plain HTTP"
        : o.tls_client_ca.empty() ? "HTTPS"
                                  : "HTTPS with client certificates",
        o.http_threads, o.max_connections, o.max_body_bytes,
        ids_.size() ? fmt::format(", {} mapped ids", ids_.size()) : "");
    if (tokens_ && o.tls_cert.empty())
      spdlog::warn("--tokens without --tls-cert: reader tokens cross the network in clear text");
  }
  ~HttpSource() override { stop_server(); }

  std::vector<int> ports() const override { return {port_}; }

  int run(SourceHost& host, dds::StopSource& stop) override {
    batcher_ = &host.batcher();
    ready_ = true;
    server_thread_ = std::thread([this] {
      if (!server_->listen_after_bind()) spdlog::error("http ingest: the server stopped");
    });
    while (!stop.stop_requested()) {
      std::chrono::milliseconds wait{50};
      {
        std::lock_guard lock(sink_mutex_);
        batcher_->maybe_flush(nullptr);
        wait = std::min(
            wait, std::chrono::duration_cast<std::chrono::milliseconds>(batcher_->time_to_flush()));
      }
      host.heartbeat();
      std::this_thread::sleep_for(std::max(wait, std::chrono::milliseconds(1)));
    }
    stop_server();
    {
      std::lock_guard lock(sink_mutex_);
      host.drain();
    }
    spdlog::info("http ingest stopped: {} requests, {} detections published, {} rejected",
                 requests_.load(), counters_.detections_out.load(), counters_.rejected.load());
    return dds::kExitOk;
  }

 private:
  void stop_server() {
    if (server_) server_->stop();
    if (server_thread_.joinable()) server_thread_.join();
  }

  void configure() {
    const auto& o = options_;
    auto& s = *server_;
    s.new_task_queue = [this] {
      return new BoundedPool(options_.http_threads, options_.max_connections, counters_);
    };
    // SO_REUSEADDR only: SO_REUSEPORT (httplib's default) would let a second
    // process share the port.
    s.set_socket_options([](int sock) {
      int yes = 1;
      ::setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
    });
    s.set_payload_max_length(o.max_body_bytes);
    // Answers are small: without it, each would wait for the client's
    // delayed ACK (tens of ms per request on a keep-alive connection).
    s.set_tcp_nodelay(true);
    const auto stall = static_cast<time_t>(std::max(1.0, o.stall_timeout_s));
    s.set_read_timeout(stall);
    s.set_write_timeout(stall);
    s.set_keep_alive_timeout(std::min<time_t>(stall, 5));
    // Before the body is read: the address, then the token.
    s.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
      ++requests_;
      const auto peer = peer_of(req);
      sockaddr_storage addr;
      if (!allow_.empty() && (!peer_address(req.remote_addr, addr) ||
                              !allow_.allows(reinterpret_cast<sockaddr*>(&addr)))) {
        counters_.refuse(Refusal::NotAllowed);
        note_refusal(peer, "address not in --allow");
        answer(res, 403, "address not allowed");
        res.set_header("Connection", "close");
        return httplib::Server::HandlerResponse::Handled;
      }
      if (tokens_ && !authenticated(req)) {
        counters_.refuse(Refusal::Unauthenticated);
        note_refusal(peer, "no valid bearer token");
        answer(res, 401, "a valid Authorization: Bearer token is required");
        res.set_header("WWW-Authenticate", "Bearer");
        res.set_header("Connection", "close");
        return httplib::Server::HandlerResponse::Handled;
      }
      return httplib::Server::HandlerResponse::Unhandled;
    });
    for (const auto format : {PayloadFormat::Landmarc, PayloadFormat::Ruuvi, PayloadFormat::Minew})
      s.Post(fmt::format("/ingest/{}", to_string(format)),
             [this, format](const httplib::Request& req, httplib::Response& res) {
               handle(format, req, res);
             });
    // httplib answers 413 itself, before any handler: counted here.
    s.set_logger([this](const httplib::Request& req, const httplib::Response& res) {
      if (res.status == 413)
        ingest_.reject(peer_of(req), Reject::Oversized, {},
                       fmt::format("body larger than {} bytes (413)", options_.max_body_bytes));
    });
  }

  void bind(const std::string& address) {
    const auto colon = address.rfind(':');
    if (colon == std::string::npos)
      throw dds::ConfigError(fmt::format("--listen: '{}' is not HOST:PORT", address));
    std::string host = address.substr(0, colon);
    if (host.size() >= 2 && host.front() == '[' && host.back() == ']')
      host = host.substr(1, host.size() - 2);
    const auto port = parse_finite(address.substr(colon + 1));
    if (host.empty() || !port || *port < 0 || *port > 65535 || *port != static_cast<int>(*port))
      throw dds::ConfigError(fmt::format("--listen: '{}' is not HOST:PORT", address));
    if (*port == 0) {
      port_ = server_->bind_to_any_port(host);
    } else if (server_->bind_to_port(host, static_cast<int>(*port))) {
      port_ = static_cast<int>(*port);
    }
    if (port_ <= 0) throw dds::ConfigError(fmt::format("--listen: cannot listen on '{}'", address));
  }

  static std::string peer_of(const httplib::Request& req) {
    return fmt::format("http {}:{}", req.remote_addr, req.remote_port);
  }

  void note_refusal(const std::string& peer, const char* why) {
    if (refusals_logged_.fetch_add(1) < LiveIngest::kLoggedPerCause)
      spdlog::warn("{}: refused: {}", escape_for_log(peer), why);
  }

  // The reader whose token the request carries.
  std::optional<std::uint32_t> bearer_reader(const httplib::Request& req) const {
    const auto& h = req.get_header_value("Authorization");
    constexpr std::string_view kBearer = "Bearer ";
    if (h.size() <= kBearer.size() || std::string_view(h).substr(0, kBearer.size()) != kBearer)
      return std::nullopt;
    return tokens_->identify(trim(std::string_view(h).substr(kBearer.size())));
  }
  bool authenticated(const httplib::Request& req) const { return bearer_reader(req).has_value(); }

  void handle(PayloadFormat format, const httplib::Request& req, httplib::Response& res) {
    const auto peer = peer_of(req);
    const double receive_s = static_cast<double>(dds::wall_ns()) / 1e9;
    if (!ready_ || batcher_->writer().matched() == 0) {
      res.set_header("Retry-After", "5");
      return answer(res, 503, "no aggregator is subscribed yet; retry");
    }
    std::optional<std::uint32_t> reader;
    if (tokens_) reader = bearer_reader(req);
    std::string default_reader = req.get_param_value("reader");
    if (default_reader.empty() && reader) default_reader = site_.readers[*reader].id;
    if (format == PayloadFormat::Minew && default_reader.empty())
      return answer(res, 400, "minew: name the gateway's reader with ?reader=ID");
    DecodeResult decoded;
    decode_payload(format, {}, req.body, default_reader, site_, ids_, receive_s, decoded);
    if (reader) {
      // A token speaks for its own reader only.
      std::size_t foreign = 0;
      for (const auto& d : decoded.detections) foreign += d.reader != *reader;
      if (foreign) {
        ingest_.reject(peer, Reject::WrongReader, {},
                       fmt::format("{} detections of another reader than '{}'", foreign,
                                   site_.readers[*reader].id));
        counters_.reject(Reject::WrongReader, foreign - 1);
        return answer(res, 403,
                      fmt::format("the token is reader '{}''s; the body names another reader",
                                  site_.readers[*reader].id));
      }
    }
    for (const auto& [r, id] : decoded.rejects) ingest_.reject(peer, r, id);
    if (decoded.detections.empty() && !decoded.rejects.empty() &&
        malformed(decoded.rejects.front().first))
      return answer(res, 400,
                    fmt::format("body is not {} JSON: {}", to_string(format),
                                to_string(decoded.rejects.front().first)));
    std::size_t accepted = 0;
    {
      std::lock_guard lock(sink_mutex_);
      for (auto& d : decoded.detections) {
        if (options_.event_time == "receive") d.time_s = receive_s;
        accepted += ingest_.admit(d, receive_s, peer, *batcher_);
      }
    }
    res.status = 200;
    res.set_content(fmt::format("{{\"accepted\": {}, \"rejected\": {}}}\n", accepted,
                                decoded.detections.size() - accepted + decoded.rejects.size()),
                    "application/json");
  }

  const GatewayOptions& options_;
  const Site& site_;
  GatewayCounters& counters_;
  LiveIngest& ingest_;
  AllowList allow_;
  std::optional<TokenTable> tokens_;
  IdMap ids_;
  std::unique_ptr<httplib::Server> server_;
  std::thread server_thread_;
  int port_ = 0;
  std::mutex sink_mutex_;  // the batcher: request threads and the flush loop
  Batcher* batcher_ = nullptr;
  std::atomic<bool> ready_{false};
  std::atomic<std::uint64_t> requests_{0};
  std::atomic<int> refusals_logged_{0};
};

}  // namespace

std::unique_ptr<Source> make_http_source(const SourceContext& c) {
  return std::make_unique<HttpSource>(c);
}

}  // namespace landmarc::gateway
