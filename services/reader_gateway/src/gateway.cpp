#include "landmarc/gateway/gateway.hpp"
#include "landmarc/dds/service_main.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <fmt/format.h>
#include <netdb.h>
#include <netinet/in.h>
#include <spdlog/spdlog.h>
#include <sys/epoll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstring>
#include <optional>
#include <set>
#include <thread>
#include <unordered_map>

#include "landmarc/csv.hpp"
#include "landmarc/gateway/access.hpp"
#include "landmarc/tag_table.hpp"
#include "transport.hpp"
#ifdef LANDMARC_HAVE_SIMULATOR
#include "landmarc/simulator.hpp"
#endif

namespace landmarc::gateway {

using Clock = std::chrono::steady_clock;

std::string_view cause_label(Refusal r) {
  switch (r) {
    case Refusal::NotAllowed:
      return "not_allowed";
    case Refusal::AddressLimit:
      return "address_limit";
    case Refusal::ConnectionLimit:
      return "connection_limit";
    case Refusal::Unauthenticated:
      return "unauthenticated";
    case Refusal::TlsFailed:
      return "tls_failed";
    case Refusal::kCount:
      break;
  }
  return "?";
}

void add_gateway_options(CLI::App& app, GatewayOptions& o) {
  obs::add_http_options(app, o.http, -1);
  app.add_option("--source", o.source, "Where detections come from: sim, replay or tcp")
      ->capture_default_str()
      ->check(CLI::IsMember({"sim", "replay", "tcp"}));
  app.add_option("--readings", o.readings, "replay: readings CSV (time_s,reader_id,tag_id,value)");
  app.add_option("--speed", o.speed,
                 "replay/sim: multiple of real time (e.g. 1, 20), or max for as fast as possible")
      ->capture_default_str();
  app.add_option("--rate", o.rate,
                 "replay: pace at this many detections per second instead of by time_s")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--listen", o.listen, "tcp: HOST:PORT for the text line protocol (repeatable)");
  app.add_option("--listen-proto", o.listen_proto,
                 "tcp: HOST:PORT for length-delimited Protobuf ReaderReport frames (repeatable)");
  app.add_option("--max-frame-bytes", o.max_frame_bytes, "tcp: larger frames close the connection")
      ->capture_default_str()
      ->check(CLI::Range(16, 16 * 1024 * 1024));
  app.add_option("--max-line-bytes", o.max_line_bytes, "tcp: longer lines close the connection")
      ->capture_default_str()
      ->check(CLI::Range(16, 1024 * 1024));
  app.add_option("--stall-timeout", o.stall_timeout_s,
                 "tcp: seconds a half-sent frame or line may wait for the rest, and a new "
                 "connection may take for its TLS handshake and its authentication")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--max-connections", o.max_connections, "tcp: concurrent connections")
      ->capture_default_str()
      ->check(CLI::Range(1, 65536));
  app.add_option("--max-connections-per-address", o.max_connections_per_address,
                 "tcp: concurrent connections from one peer address")
      ->capture_default_str()
      ->check(CLI::Range(1, 65536));
  app.add_option("--allow", o.allow,
                 "tcp: accept connections only from this CIDR range, e.g. 10.0.0.0/8 or ::1/128 "
                 "(repeatable; default: any address)");
  app.add_option("--tokens", o.tokens,
                 "tcp: file of reader_id,token lines; connections must authenticate first");
  app.add_option("--tls-cert", o.tls_cert,
                 "tcp: PEM certificate (chain) of the gateway; turns on TLS for every listener");
  app.add_option("--tls-key", o.tls_key, "tcp: PEM private key of --tls-cert (unencrypted)");
  app.add_option("--tls-client-ca", o.tls_client_ca,
                 "tcp: PEM CA file; readers must present a certificate it signed (mutual TLS)");
  app.add_option("--batch-size", o.batch_size, "Detections per published sample (at most 4096)")
      ->capture_default_str()
      ->check(CLI::Range(1, 4096));
  app.add_option("--flush-ms", o.flush_ms,
                 "Publish a partial batch once its first detection is this old")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 10000.0));
  app.add_option("--duration", o.duration_s, "sim: stop after this much site time (0: never)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--seed", o.seed, "sim: random seed")->capture_default_str();
  app.add_option("--truth-period", o.truth_period_s,
                 "sim: site seconds between ground-truth samples")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_flag("!--no-wait", o.wait_for_subscriber,
               "replay/sim: start at once instead of waiting for an aggregator");
  // Readings are VOLATILE: a subscriber that is not matched yet misses them.
  // The monitor reads them too, so one match may not be the aggregator's.
  app.add_option("--wait-readers", o.wait_readers,
                 "replay/sim: readings subscribers (aggregator, monitor) to wait for")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
}

// Collects detections into ReadingBatch samples and writes them.
class Gateway::Batcher {
 public:
  Batcher(dds::Node& node, const std::string& id, GatewayCounters& counters,
          const GatewayOptions& o, const Site& site)
      : writer_(node.writer<bus::ReadingBatchPubSubType>(dds::kReadings)),
        counters_(counters),
        site_(site),
        batch_size_(o.batch_size),
        flush_after_(std::chrono::microseconds(static_cast<std::int64_t>(o.flush_ms * 1000))) {
    batch_.gateway_id(id);
    batch_.detections().reserve(batch_size_);
  }

  dds::Writer<bus::ReadingBatch>& writer() { return writer_; }

  void add(std::uint32_t reader, std::string_view tag, double value, double time_s,
           dds::StopSource* stop) {
    auto& ds = batch_.detections();
    if (ds.empty()) {
      first_at_ = Clock::now();
      batch_.ingest_ns(dds::monotonic_ns());
    }
    ds.emplace_back();
    auto& d = ds.back();
    const auto& rid = site_.readers[reader].id;
    d.reader_id().assign(rid.data(), rid.size());
    d.tag_id().assign(tag.data(), tag.size());
    d.value(value);
    d.time_s(time_s);
    counters_.detections_in.fetch_add(1, std::memory_order_relaxed);
    if (ds.size() >= batch_size_) flush(stop);
  }

  // Publishes a partial batch whose first detection waited long enough.
  void maybe_flush(dds::StopSource* stop) {
    if (!batch_.detections().empty() && Clock::now() - first_at_ >= flush_after_) flush(stop);
  }
  Clock::duration time_to_flush() const {
    if (batch_.detections().empty()) return flush_after_;
    return std::max(Clock::duration::zero(), first_at_ + flush_after_ - Clock::now());
  }

  // With `stop`, retries a write that timed out on back-pressure until it
  // succeeds or the service stops (zero loss); without, a timeout drops the
  // batch and counts it.
  bool flush(dds::StopSource* stop, bool end_of_stream = false) {
    if (batch_.detections().empty() && !end_of_stream) return true;
    batch_.sequence_number(++sequence_);
    batch_.end_of_stream(end_of_stream);
    if (batch_.detections().empty()) batch_.ingest_ns(dds::monotonic_ns());
    bool ok = writer_.write(batch_);
    while (!ok && stop && !stop->stop_requested()) {
      counters_.write_failures.fetch_add(1, std::memory_order_relaxed);
      ok = writer_.write(batch_);
    }
    const auto n = batch_.detections().size();
    if (ok) {
      counters_.detections_out.fetch_add(n, std::memory_order_relaxed);
      counters_.batches_out.fetch_add(1, std::memory_order_relaxed);
    } else {
      counters_.write_failures.fetch_add(1, std::memory_order_relaxed);
      spdlog::warn("batch {} of {} detections not published (readers not keeping up)", sequence_,
                   n);
    }
    batch_.detections().clear();
    return ok;
  }

 private:
  dds::Writer<bus::ReadingBatch> writer_;
  GatewayCounters& counters_;
  const Site& site_;
  std::size_t batch_size_;
  Clock::duration flush_after_;
  bus::ReadingBatch batch_;
  Clock::time_point first_at_;
  std::uint64_t sequence_ = 0;
};

// ---------------------------------------------------------------------------
// TCP ingest: one epoll thread (the gateway's), non-blocking sockets. A
// connection that misbehaves is closed alone; nothing a client does can
// block the loop. A connection passes, in this order, the address allow-list
// and the connection limits (at accept), the TLS handshake (with
// --tls-cert) and authentication (with --tokens); only then are its
// detections taken.
class Gateway::TcpServer {
 public:
  TcpServer(const GatewayOptions& o, const Site& site, GatewayCounters& counters)
      : options_(o), site_(site), counters_(counters), allow_(o.allow) {
    if (!o.tokens.empty()) tokens_ = TokenTable::load(o.tokens, site);
    if (!o.tls_cert.empty())
      tls_ = std::make_unique<TlsContext>(o.tls_cert, o.tls_key, o.tls_client_ca);
    epoll_ = epoll_create1(EPOLL_CLOEXEC);
    if (epoll_ < 0) throw dds::DdsError(fmt::format("epoll_create1: {}", std::strerror(errno)));
    for (const auto& a : o.listen) open_listener(a, false);
    for (const auto& a : o.listen_proto) open_listener(a, true);
    spdlog::info(
        "ingest access: {}; {}; {}; at most {} connections, {} per address",
        allow_.empty() ? std::string("any address")
                       : fmt::format("{} allowed ranges", allow_.size()),
        tokens_ ? fmt::format("tokens for {} of {} readers", tokens_->size(), site.reader_count())
                : std::string("no reader authentication"),
        !tls_                      ? "plain TCP"
        : tls_->verifies_clients() ? "TLS with client certificates"
                                   : "TLS",
        o.max_connections, o.max_connections_per_address);
    if (tokens_ && !tls_)
      spdlog::warn("--tokens without --tls-cert: reader tokens cross the network in clear text");
  }
  ~TcpServer() {
    for (auto& [fd, c] : connections_) {
      c.transport.reset();
      ::close(fd);
    }
    for (auto& l : listeners_) ::close(l.fd);
    if (epoll_ >= 0) ::close(epoll_);
  }

  std::vector<int> ports() const {
    std::vector<int> out;
    for (const auto& l : listeners_) out.push_back(l.port);
    return out;
  }

  // Waits at most `timeout` for socket activity and handles it.
  void poll(Clock::duration timeout, Batcher& batcher) {
    epoll_event events[64];
    int ms =
        static_cast<int>(std::chrono::duration_cast<std::chrono::milliseconds>(timeout).count());
    if (!revisit_.empty()) ms = 0;
    const int n = epoll_wait(epoll_, events, 64, std::max(ms, 0));
    for (int i = 0; i < n; ++i) {
      const int fd = events[i].data.fd;
      if (auto l = std::find_if(listeners_.begin(), listeners_.end(),
                                [fd](const Listener& x) { return x.fd == fd; });
          l != listeners_.end()) {
        accept_all(*l);
        continue;
      }
      auto it = connections_.find(fd);
      if (it != connections_.end()) service(it->second, batcher);
    }
    // Connections whose TLS layer still holds decrypted bytes.
    std::vector<int> again(revisit_.begin(), revisit_.end());
    revisit_.clear();
    for (int fd : again)
      if (auto it = connections_.find(fd); it != connections_.end()) service(it->second, batcher);
    close_stalled();
  }

 private:
  struct Listener {
    int fd;
    int port;
    bool proto;
  };
  struct Connection {
    int fd = -1;
    bool proto = false;
    std::string peer;     // address:port, for the log
    std::string address;  // for the per-address limit
    std::unique_ptr<Transport> transport;
    std::uint32_t events = 0;  // epoll interest
    bool handshake_done = false;
    bool authenticated = false;
    std::optional<std::uint32_t> reader;  // the reader it authenticated as
    FrameSplitter frames{0};
    LineSplitter lines{0};
    Clock::time_point ready_since;  // accept, or the end of the TLS handshake
    Clock::time_point last_progress;
    std::uint64_t accepted = 0;
    RejectTally rejects;
  };

  // The first few refusals per peer address and cause are logged: a scanner
  // or a reader retrying in a loop must not flood the log. Memory is bounded.
  class RefusalLog {
   public:
    enum class Verdict { Log, LogLast, Quiet };
    Verdict note(const std::string& key) {
      auto it = seen_.find(key);
      if (it == seen_.end()) {
        if (seen_.size() >= kKeys) return Verdict::Quiet;
        it = seen_.emplace(key, 0).first;
      }
      const int n = ++it->second;
      if (n > kPerAddress) return Verdict::Quiet;
      return n == kPerAddress ? Verdict::LogLast : Verdict::Log;
    }

   private:
    static constexpr int kPerAddress = 3;
    static constexpr std::size_t kKeys = 1024;
    std::unordered_map<std::string, int> seen_;
  };

  static Clock::duration seconds(double s) {
    return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
  }

  // Client-supplied text for the log: bounded and without control bytes.
  static std::string printable(std::string_view s) {
    std::string out;
    for (const char ch : s.substr(0, kMaxIdLength)) out += ch >= ' ' && ch <= '~' ? ch : '?';
    return out;
  }

  void open_listener(const std::string& address, bool proto) {
    const auto colon = address.rfind(':');
    if (colon == std::string::npos)
      throw dds::ConfigError(fmt::format("--listen: '{}' is not HOST:PORT", address));
    std::string host = address.substr(0, colon);
    const std::string port = address.substr(colon + 1);
    if (host.size() >= 2 && host.front() == '[' && host.back() == ']')
      host = host.substr(1, host.size() - 2);  // [::1]:7000
    addrinfo hints{};
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
    addrinfo* res = nullptr;
    if (getaddrinfo(host.empty() ? nullptr : host.c_str(), port.c_str(), &hints, &res) != 0 || !res)
      throw dds::ConfigError(fmt::format("--listen: cannot resolve '{}'", address));
    const int fd = ::socket(res->ai_family, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    const int one = 1;
    setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (fd < 0 || ::bind(fd, res->ai_addr, res->ai_addrlen) != 0 || ::listen(fd, 64) != 0) {
      const std::string why = std::strerror(errno);
      freeaddrinfo(res);
      if (fd >= 0) ::close(fd);
      throw dds::ConfigError(fmt::format("--listen: cannot listen on '{}': {}", address, why));
    }
    freeaddrinfo(res);
    sockaddr_storage bound{};
    socklen_t len = sizeof bound;
    getsockname(fd, reinterpret_cast<sockaddr*>(&bound), &len);
    const int bound_port = bound.ss_family == AF_INET6
                               ? ntohs(reinterpret_cast<sockaddr_in6*>(&bound)->sin6_port)
                               : ntohs(reinterpret_cast<sockaddr_in*>(&bound)->sin_port);
    epoll_event ev{};
    ev.events = EPOLLIN;
    ev.data.fd = fd;
    epoll_ctl(epoll_, EPOLL_CTL_ADD, fd, &ev);
    listeners_.push_back({fd, bound_port, proto});
    spdlog::info("listening on {} port {} ({}{})", host.empty() ? "*" : host, bound_port,
                 proto ? "Protobuf ReaderReport frames" : "text lines", tls_ ? " over TLS" : "");
  }

  void accept_all(const Listener& l) {
    while (true) {
      sockaddr_storage addr{};
      socklen_t len = sizeof addr;
      const int fd =
          ::accept4(l.fd, reinterpret_cast<sockaddr*>(&addr), &len, SOCK_NONBLOCK | SOCK_CLOEXEC);
      if (fd < 0) return;  // EAGAIN: all accepted
      char host[NI_MAXHOST] = "?", serv[NI_MAXSERV] = "?";
      getnameinfo(reinterpret_cast<sockaddr*>(&addr), len, host, sizeof host, serv, sizeof serv,
                  NI_NUMERICHOST | NI_NUMERICSERV);
      std::string address = host;
      // A dual-stack listener sees IPv4 peers as ::ffff:a.b.c.d.
      if (address.starts_with("::ffff:") && address.find('.') != std::string::npos)
        address.erase(0, 7);
      const std::string peer = fmt::format("{}:{}", host, serv);
      std::optional<Refusal> refusal;
      std::string why;
      if (!allow_.allows(reinterpret_cast<const sockaddr*>(&addr))) {
        refusal = Refusal::NotAllowed;
        why = "address not in --allow";
      } else if (connections_.size() >= options_.max_connections) {
        refusal = Refusal::ConnectionLimit;
        why = fmt::format("{} connections open (--max-connections)", connections_.size());
      } else if (auto it = per_address_.find(address);
                 it != per_address_.end() && it->second >= options_.max_connections_per_address) {
        refusal = Refusal::AddressLimit;
        why = fmt::format("{} connections open from {} (--max-connections-per-address)", it->second,
                          address);
      }
      if (refusal) {
        ::close(fd);
        refuse(*refusal, address, fmt::format("connection from {} refused: {}", peer, why));
        continue;
      }
      Connection c;
      c.fd = fd;
      c.proto = l.proto;
      c.peer = peer;
      c.address = address;
      c.transport = tls_ ? tls_->accept(fd) : plain_transport(fd);
      c.handshake_done = !tls_;
      c.authenticated = !tokens_;
      c.frames = FrameSplitter(options_.max_frame_bytes);
      c.lines = LineSplitter(options_.max_line_bytes);
      c.ready_since = c.last_progress = Clock::now();
      c.events = EPOLLIN | EPOLLRDHUP;
      epoll_event ev{};
      ev.events = c.events;
      ev.data.fd = fd;
      epoll_ctl(epoll_, EPOLL_CTL_ADD, fd, &ev);
      connections_.emplace(fd, std::move(c));
      ++per_address_[address];
      counters_.connections_open.fetch_add(1);
      spdlog::info("connection from {} ({})", peer, l.proto ? "protobuf" : "text");
    }
  }

  // Counts a refusal and logs it unless this address was refused often
  // enough for this cause already.
  void refuse(Refusal r, const std::string& address, const std::string& message) {
    counters_.refuse(r);
    const auto cause = cause_label(r);
    switch (refusals_logged_.note(fmt::format("{} {}", cause, address))) {
      case RefusalLog::Verdict::Log:
        spdlog::warn("{}", message);
        break;
      case RefusalLog::Verdict::LogLast:
        spdlog::warn("{} (further {} refusals from {} are counted, not logged)", message, cause,
                     address);
        break;
      case RefusalLog::Verdict::Quiet:
        break;
    }
  }

  // Closes an accepted connection that did not get as far as detections.
  void refuse_open(Connection& c, Refusal r, const std::string& why) {
    refuse(r, c.address, fmt::format("connection {} closed: {}", c.peer, why));
    close(c, why, /*quiet=*/true);
  }

  bool fail_auth(Connection& c, const std::string& why) {
    refuse_open(c, Refusal::Unauthenticated, "authentication failed: " + why);
    return false;
  }

  bool authenticate(Connection& c, std::string_view reader_id, std::string_view token) {
    const auto reader = tokens_->verify(reader_id, token);
    if (!reader)
      return fail_auth(
          c, fmt::format("no token or a wrong one for reader '{}'", printable(reader_id)));
    c.authenticated = true;
    c.reader = *reader;
    spdlog::info("{}: authenticated as reader '{}'", c.peer, site_.readers[*reader].id);
    return true;
  }

  void wait_for(Connection& c, Transport::Status s) {
    // Only what the transport asked for: waiting for input while a write is
    // blocked would wake the loop for nothing, level-triggered.
    const std::uint32_t want = s == Transport::Status::WantWrite ? EPOLLOUT : EPOLLIN | EPOLLRDHUP;
    if (want == c.events) return;
    c.events = want;
    epoll_event ev{};
    ev.events = want;
    ev.data.fd = c.fd;
    epoll_ctl(epoll_, EPOLL_CTL_MOD, c.fd, &ev);
  }

  void reject(Connection& c, Reject r, const std::string& unknown) {
    c.rejects.add(r);
    counters_.rejected.fetch_add(1, std::memory_order_relaxed);
    if (r == Reject::WrongReader) counters_.wrong_reader.fetch_add(1, std::memory_order_relaxed);
    if (r == Reject::UnknownReader) {
      counters_.unknown_reader.fetch_add(1, std::memory_order_relaxed);
      // Logged once per reader id; the set is bounded so a hostile client
      // cannot grow it without limit.
      if (unknown_logged_.size() < 1024 && unknown_logged_.insert(unknown).second)
        spdlog::warn(
            "{}: reader '{}' is not in site '{}' (its detections are counted and "
            "dropped; logged once)",
            c.peer, unknown, site_.name);
    } else if (c.rejects.total() <= 3) {
      spdlog::warn("{}: rejected input ({})", c.peer, to_string(r));
    }
  }

  void service(Connection& c, Batcher& batcher) {
    using Status = Transport::Status;
    if (!c.handshake_done) {
      const auto s = c.transport->handshake();
      if (s == Status::WantRead || s == Status::WantWrite) return wait_for(c, s);
      if (s != Status::Ok)
        return refuse_open(c, Refusal::TlsFailed, "TLS handshake failed: " + c.transport->error());
      c.handshake_done = true;
      c.ready_since = c.last_progress = Clock::now();
      wait_for(c, Status::WantRead);
      spdlog::info("{}: {}", c.peer, c.transport->describe());
    }
    char buf[65536];
    // Bounded reads per wake-up so one busy client cannot starve the others.
    for (int round = 0; round < 16; ++round) {
      std::size_t got = 0;
      const auto s = c.transport->read(buf, sizeof buf, got);
      if (s == Status::Ok) {
        c.last_progress = Clock::now();
        std::string_view bytes(buf, got);
        if (!(c.proto ? consume_frames(c, bytes, batcher) : consume_lines(c, bytes, batcher)))
          return;  // closed
        continue;
      }
      if (s == Status::WantRead || s == Status::WantWrite) return wait_for(c, s);
      const std::size_t pending = c.proto ? c.frames.buffered() : c.lines.buffered();
      if (pending) reject(c, Reject::Truncated, {});
      std::string why = pending ? "closed by peer in the middle of a frame" : "closed by peer";
      if (s == Status::Failed) why += fmt::format(" ({})", c.transport->error());
      return close(c, why);
    }
    // Level-triggered epoll wakes us again for bytes left in the socket, but
    // not for bytes TLS already took out of it.
    if (c.transport->pending()) revisit_.insert(c.fd);
  }

  double now_s() const { return static_cast<double>(dds::wall_ns()) / 1e9; }

  bool consume_lines(Connection& c, std::string_view bytes, Batcher& batcher) {
    c.lines.append(bytes);
    std::string line;
    RawDetection d;
    std::string unknown;
    while (true) {
      const auto status = c.lines.next(line);
      if (status == LineSplitter::Status::NeedMore) return true;
      if (status == LineSplitter::Status::Oversized) {
        close(c, fmt::format("line longer than {} bytes", options_.max_line_bytes));
        return false;
      }
      const auto t = trim(line);
      if (t.empty() || t.front() == '#') continue;
      if (is_auth_line(t)) {
        std::string_view reader_id, token;
        if (c.authenticated) continue;  // a repeated AUTH, or a gateway without --tokens
        if (!parse_auth_line(t, reader_id, token))
          return fail_auth(c, "expected AUTH reader_id token");
        if (!authenticate(c, reader_id, token)) return false;
        continue;
      }
      if (!c.authenticated) return fail_auth(c, "a detection before AUTH");
      auto r = parse_text_line(t, site_, now_s(), d, &unknown);
      if (r == Reject::None && c.reader && d.reader != *c.reader) r = Reject::WrongReader;
      if (r != Reject::None) {
        reject(c, r, unknown);
        continue;
      }
      ++c.accepted;
      batcher.add(d.reader, d.tag_id, d.value, d.time_s, nullptr);
    }
  }

  bool consume_frames(Connection& c, std::string_view bytes, Batcher& batcher) {
    c.frames.append(bytes);
    std::string frame, unknown;
    ingest::ReaderReport report;
    std::vector<RawDetection> detections;
    while (true) {
      const auto status = c.frames.next(frame);
      if (status == FrameSplitter::Status::NeedMore) return true;
      if (status == FrameSplitter::Status::Oversized) {
        close(c, fmt::format("frame larger than {} bytes", options_.max_frame_bytes));
        return false;
      }
      if (status == FrameSplitter::Status::BadLength) {
        close(c, "invalid frame length prefix");
        return false;
      }
      if (!report.ParseFromString(frame)) {
        if (!c.authenticated) return fail_auth(c, "the first frame is not a ReaderReport");
        reject(c, Reject::MalformedFrame, {});
        continue;
      }
      if (!c.authenticated) {
        if (!report.has_auth_token()) return fail_auth(c, "the first frame has no auth_token");
        if (!authenticate(c, report.reader_id(), report.auth_token())) return false;
      }
      detections.clear();
      auto r = decode_report(report, site_, now_s(), detections, &unknown);
      if (r == Reject::None && c.reader && report.reader_id() != site_.readers[*c.reader].id)
        r = Reject::WrongReader;
      if (r != Reject::None) {
        reject(c, r, unknown);
        continue;
      }
      for (const auto& d : detections) batcher.add(d.reader, d.tag_id, d.value, d.time_s, nullptr);
      c.accepted += detections.size();
    }
  }

  void close_stalled() {
    const auto now = Clock::now();
    const auto limit = seconds(options_.stall_timeout_s);
    std::vector<std::pair<int, Refusal>> late;  // handshake or authentication not in time
    std::vector<int> stalled;
    for (auto& [fd, c] : connections_) {
      if (!c.handshake_done || !c.authenticated) {
        if (now - c.ready_since > limit)
          late.emplace_back(fd, c.handshake_done ? Refusal::Unauthenticated : Refusal::TlsFailed);
        continue;
      }
      const std::size_t pending = c.proto ? c.frames.buffered() : c.lines.buffered();
      if ((pending || c.transport->partial_input()) && now - c.last_progress > limit)
        stalled.push_back(fd);
    }
    for (auto [fd, r] : late)
      refuse_open(connections_.at(fd), r,
                  fmt::format("{} not finished within {} s",
                              r == Refusal::TlsFailed ? "TLS handshake" : "authentication",
                              options_.stall_timeout_s));
    for (int fd : stalled) {
      auto& c = connections_.at(fd);
      reject(c, Reject::Truncated, {});
      close(c, fmt::format("stalled for {} s in the middle of a frame", options_.stall_timeout_s));
    }
  }

  void close(Connection& c, const std::string& why, bool quiet = false) {
    spdlog::log(quiet ? spdlog::level::debug : spdlog::level::info,
                "connection {} closed ({}): {} detections accepted, rejected: {}", c.peer, why,
                c.accepted, c.rejects.summary());
    const int fd = c.fd;
    c.transport->shutdown();
    epoll_ctl(epoll_, EPOLL_CTL_DEL, fd, nullptr);
    ::close(fd);
    counters_.connections_open.fetch_sub(1);
    counters_.connections_closed.fetch_add(1);
    if (auto it = per_address_.find(c.address); it != per_address_.end() && --it->second == 0)
      per_address_.erase(it);
    revisit_.erase(fd);
    connections_.erase(fd);
  }

  const GatewayOptions& options_;
  const Site& site_;
  GatewayCounters& counters_;
  AllowList allow_;
  std::optional<TokenTable> tokens_;
  std::unique_ptr<TlsContext> tls_;
  int epoll_ = -1;
  std::vector<Listener> listeners_;
  std::unordered_map<int, Connection> connections_;
  std::unordered_map<std::string, std::size_t> per_address_;
  std::set<int> revisit_;
  std::set<std::string> unknown_logged_;
  RefusalLog refusals_logged_;
};

// ---------------------------------------------------------------------------

Gateway::Gateway(const dds::CommonOptions& common, const GatewayOptions& options, Site site)
    : common_(common), options_(options), site_(std::move(site)) {
  if (options_.speed == "max") {
    speed_ = 0;
  } else {
    auto s = parse_finite(options_.speed);
    if (!s || *s <= 0)
      throw dds::ConfigError(
          fmt::format("--speed: '{}' is not a positive number or max", options_.speed));
    speed_ = *s;
  }
  if (options_.source == "replay" && options_.readings.empty())
    throw dds::ConfigError("--source replay needs --readings FILE");
  if (options_.source != "replay" && !options_.readings.empty())
    throw dds::ConfigError("--readings is only used with --source replay");
  if (options_.source == "tcp" && options_.listen.empty() && options_.listen_proto.empty())
    throw dds::ConfigError("--source tcp needs --listen HOST:PORT and/or --listen-proto HOST:PORT");
  const bool tls = !options_.tls_cert.empty() || !options_.tls_key.empty();
  if (options_.source != "tcp" && (tls || !options_.tls_client_ca.empty() ||
                                   !options_.allow.empty() || !options_.tokens.empty()))
    throw dds::ConfigError("--allow, --tokens and --tls-* are only used with --source tcp");
  if (tls && (options_.tls_cert.empty() || options_.tls_key.empty()))
    throw dds::ConfigError("--tls-cert and --tls-key are given together");
  if (!options_.tls_client_ca.empty() && !tls)
    throw dds::ConfigError("--tls-client-ca needs --tls-cert and --tls-key");
#ifndef LANDMARC_HAVE_SIMULATOR
  if (options_.source == "sim")
    throw dds::ConfigError("--source sim: this build has no simulator; use replay or tcp");
#endif
  // Before DDS: a bad tokens file, certificate or address fails fast.
  if (options_.source == "tcp") tcp_ = std::make_unique<TcpServer>(options_, site_, counters_);
  node_ = std::make_unique<dds::Node>(
      dds::NodeOptions{common_.domain, "landmarc-gateway/" + common_.id, common_.transport});
  batcher_ = std::make_unique<Batcher>(*node_, common_.id, counters_, options_, site_);
  truth_writer_ = node_->writer<bus::TruthPositionPubSubType>(dds::kTruth);
  health_ = std::make_unique<dds::HealthPublisher>(*node_, "gateway", common_.id);
  observer_ = std::make_unique<obs::ServiceObserver>("gateway", options_.http, [this] {
    if (!running_) return obs::Health{false, "not running"};
    if (batcher_->writer().matched() == 0)
      return obs::Health{false, fmt::format("no aggregator matched on {}", dds::kReadings.topic)};
    return obs::Health{true, fmt::format("{} detections out", counters_.detections_out.load())};
  });
  observer_->watch_output("detections out", [this] { return counters_.detections_out.load(); });
  observer_->on_scrape([this](obs::ServiceMetrics& m) {
    const auto unknown = counters_.unknown_reader.load();
    const auto rejected = counters_.rejected.load();
    obs::mirror(m.detections_in(), counters_.detections_in.load());
    obs::mirror(m.detections_out(), counters_.detections_out.load());
    const auto wrong = counters_.wrong_reader.load();
    obs::mirror(m.detections_rejected("unknown_reader"), unknown);
    obs::mirror(m.detections_rejected("bad_input"),
                rejected > unknown + wrong ? rejected - unknown - wrong : 0);
    if (options_.source == "tcp") {
      obs::mirror(m.detections_rejected("wrong_reader"), wrong);
      for (std::size_t i = 0; i < counters_.refused.size(); ++i)
        obs::mirror(m.connections_rejected(std::string(cause_label(static_cast<Refusal>(i)))),
                    counters_.refused[i].load());
    }
    obs::mirror(m.detections_rejected("write_failed"), counters_.write_failures.load());
    // connections_open already goes down on close.
    m.queue_depth("connections").Set(static_cast<double>(counters_.connections_open.load()));
    m.set_matched(std::string(dds::kReadings.topic), "writer", batcher_->writer().matched());
  });
}

Gateway::~Gateway() {
  tcp_.reset();
  health_.reset();
  batcher_.reset();
  node_.reset();
}

std::vector<int> Gateway::bound_ports() const { return tcp_ ? tcp_->ports() : std::vector<int>{}; }

void Gateway::heartbeat(bool force) {
  health_->maybe_publish(
      counters_.detections_out.load(), counters_.rejected.load(),
      fmt::format("{}: {} in, {} published in {} batches, {} rejected", options_.source,
                  counters_.detections_in.load(), counters_.detections_out.load(),
                  counters_.batches_out.load(), counters_.rejected.load()),
      force);
}

void Gateway::wait_for_subscriber(dds::StopSource& stop) {
  if (!options_.wait_for_subscriber) return;
  auto last_log = Clock::now();
  while (!stop.stop_requested() && batcher_->writer().matched() < options_.wait_readers) {
    if (Clock::now() - last_log > std::chrono::seconds(5)) {
      spdlog::info("waiting for an aggregator on domain {}", common_.domain);
      last_log = Clock::now();
    }
    heartbeat();
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

void Gateway::finish_stream() {
  batcher_->flush(nullptr);
  batcher_->flush(nullptr, /*end_of_stream=*/true);
  // Give reliable delivery time to complete before the participant goes.
  batcher_->writer().get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(10, 0));
  spdlog::info("end of stream announced after {} detections in {} batches",
               counters_.detections_out.load(), counters_.batches_out.load());
}

int Gateway::run(dds::StopSource& stop) {
  observer_->start();
  running_ = true;
  const int rc = options_.source == "replay" ? run_replay(stop)
                 : options_.source == "tcp"  ? run_tcp(stop)
                                             : run_sim(stop);
  running_ = false;
  observer_->stop();
  return rc;
}

int Gateway::run_replay(dds::StopSource& stop) {
  TagTable tags(site_);
  auto file = read_readings(options_.readings, site_, tags);
  if (file.rejected.total()) spdlog::warn("{}: {}", options_.readings, file.rejected.summary());
  counters_.rejected += file.rejected.total();
  counters_.unknown_reader += file.rejected.of(RejectReason::UnknownReader);
  auto& rows = file.readings;
  // Event-time order, so no window is closed before all of its data is in;
  // equal times keep file order.
  std::stable_sort(rows.begin(), rows.end(),
                   [](const Reading& a, const Reading& b) { return a.time_s < b.time_s; });
  spdlog::info("replaying {} detections from {} at {}", rows.size(), options_.readings,
               options_.rate > 0 ? fmt::format("{} detections/s", options_.rate)
               : speed_ == 0     ? std::string("maximum speed")
                                 : fmt::format("{}x real time", speed_));
  wait_for_subscriber(stop);
  const auto start = Clock::now();
  const double t0 = rows.empty() ? 0 : rows.front().time_s;
  for (std::size_t i = 0; i < rows.size() && !stop.stop_requested(); ++i) {
    const auto& r = rows[i];
    double due_s = -1;
    if (options_.rate > 0)
      due_s = static_cast<double>(i) / options_.rate;
    else if (speed_ > 0)
      due_s = (r.time_s - t0) / speed_;
    if (due_s >= 0) {
      const auto due =
          start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(due_s));
      while (Clock::now() < due && !stop.stop_requested()) {
        batcher_->maybe_flush(&stop);
        std::this_thread::sleep_for(
            std::min<Clock::duration>(due - Clock::now(), batcher_->time_to_flush()));
      }
    }
    batcher_->add(r.reader, tags.id(r.tag), r.value, r.time_s, &stop);
    if ((i & 1023) == 0) {
      batcher_->maybe_flush(&stop);
      heartbeat();
    }
  }
  if (stop.stop_requested()) {
    spdlog::info("replay stopped after {} of {} detections", counters_.detections_in.load(),
                 rows.size());
    batcher_->flush(nullptr);
    return dds::kExitOk;
  }
  finish_stream();
  heartbeat(true);
  return dds::kExitOk;
}

int Gateway::run_tcp(dds::StopSource& stop) {
  while (!stop.stop_requested()) {
    tcp_->poll(std::min<Clock::duration>(batcher_->time_to_flush(), std::chrono::milliseconds(100)),
               *batcher_);
    batcher_->maybe_flush(nullptr);
    heartbeat();
  }
  batcher_->flush(nullptr);
  batcher_->writer().get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(2, 0));
  spdlog::info("tcp ingest stopped: {} detections published, {} rejected ({} unknown reader)",
               counters_.detections_out.load(), counters_.rejected.load(),
               counters_.unknown_reader.load());
  return dds::kExitOk;
}

int Gateway::run_sim(dds::StopSource& stop) {
#ifdef LANDMARC_HAVE_SIMULATOR
  Simulator sim(site_, options_.seed);
  TagTable tags(site_);
  spdlog::info("simulating site '{}' ({} readers, {} reference and {} tracking tags) at {}",
               site_.name, site_.reader_count(), site_.reference_tags.size(),
               site_.tracking_tags.size(),
               speed_ == 0 ? std::string("maximum speed")
                           : fmt::format("{}x real time (simulated clock)", speed_));
  wait_for_subscriber(stop);
  std::vector<Reading> out;
  bus::TruthPosition truth;
  double next_truth = 0;
  const auto start = Clock::now();
  const auto step = std::chrono::milliseconds(20);
  while (!stop.stop_requested()) {
    double target = sim.now() + 1.0;  // maximum speed: one site second per step
    if (speed_ > 0) {
      std::this_thread::sleep_for(step);
      target = std::chrono::duration<double>(Clock::now() - start).count() * speed_;
    }
    if (options_.duration_s > 0) target = std::min(target, options_.duration_s);
    while (next_truth <= target) {
      for (std::size_t i = 0; i < site_.tracking_tags.size(); ++i) {
        const Vec3 p = sim.true_position(i, next_truth);
        truth.tag_id(site_.tracking_tags[i].id);
        truth.x(p.x());
        truth.y(p.y());
        truth.z(p.z());
        truth.stamp_ns(dds::to_stamp_ns(next_truth));
        truth_writer_.write(truth);
      }
      next_truth += options_.truth_period_s;
    }
    out.clear();
    if (target > sim.now()) sim.advance(target, out);
    for (const auto& r : out) batcher_->add(r.reader, tags.id(r.tag), r.value, r.time_s, &stop);
    batcher_->flush(&stop);
    heartbeat();
    if (options_.duration_s > 0 && sim.now() >= options_.duration_s) {
      finish_stream();
      return dds::kExitOk;
    }
  }
  batcher_->flush(nullptr);
  return dds::kExitOk;
#else
  (void)stop;
  return dds::kExitUsage;
#endif
}

int gateway_main(int argc, char** argv) {
  return dds::service_main<Gateway, GatewayOptions>(
      argc, argv, "LANDMARC reader gateway: publishes reader detections on DDS", "landmarc-gateway",
      "gateway", add_gateway_options);
}

}  // namespace landmarc::gateway
