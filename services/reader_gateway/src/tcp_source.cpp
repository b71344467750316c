// --source tcp: the listener of the TCP ingest. One epoll thread (the
// gateway's), non-blocking sockets; it accepts (allow-list and limits, see
// Admission) and hands each connection's bytes to its TcpConnection. A
// connection that misbehaves is closed alone; nothing a client does can
// block the loop.
#include <arpa/inet.h>
#include <fmt/format.h>
#include <netdb.h>
#include <netinet/in.h>
#include <spdlog/spdlog.h>
#include <sys/epoll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <set>
#include <unordered_map>

#include "batcher.hpp"
#include "landmarc/gateway/admission.hpp"
#include "landmarc/gateway/gateway.hpp"
#include "landmarc/gateway/source.hpp"
#include "landmarc/gateway/tcp_connection.hpp"

namespace landmarc::gateway {

namespace {

Clock::duration seconds(double s) {
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}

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

class TcpSource final : public Source {
 public:
  explicit TcpSource(const SourceContext& c)
      : counters_(c.counters),
        ingest_(c.ingest),
        admission_(AllowList(c.options.allow), c.options.max_connections,
                   c.options.max_connections_per_address) {
    const auto& o = c.options;
    if (o.listen.empty() && o.listen_proto.empty())
      throw dds::ConfigError(
          "--source tcp needs --listen HOST:PORT and/or --listen-proto HOST:PORT");
    if (!o.tokens.empty()) tokens_ = TokenTable::load(o.tokens, c.site);
    if (!o.tls_cert.empty())
      tls_ = std::make_unique<TlsContext>(o.tls_cert, o.tls_key, o.tls_client_ca);
    policy_.tokens = tokens_ ? &*tokens_ : nullptr;
    policy_.tls = tls_ != nullptr;
    policy_.max_frame_bytes = o.max_frame_bytes;
    policy_.max_line_bytes = o.max_line_bytes;
    policy_.stall_timeout = seconds(o.stall_timeout_s);
    policy_.idle_timeout = seconds(o.idle_timeout_s);
    epoll_ = epoll_create1(EPOLL_CLOEXEC);
    if (epoll_ < 0) throw dds::DdsError(fmt::format("epoll_create1: {}", std::strerror(errno)));
    for (const auto& a : o.listen) open_listener(a, false);
    for (const auto& a : o.listen_proto) open_listener(a, true);
    spdlog::info(
        "ingest access: {}; {}; {}; at most {} connections, {} per address; idle connections "
        "closed after {} s",
        admission_.allow().empty() ? std::string("any address")
                                   : fmt::format("{} allowed ranges", admission_.allow().size()),
        tokens_ ? fmt::format("tokens for {} of {} readers", tokens_->size(), c.site.reader_count())
                : std::string("no reader authentication"),
        !tls_                      ? "plain TCP"
        : tls_->verifies_clients() ? "TLS with client certificates"
                                   : "TLS",
        o.max_connections, o.max_connections_per_address, o.idle_timeout_s);
    if (tokens_ && !tls_)
      spdlog::warn("--tokens without --tls-cert: reader tokens cross the network in clear text");
  }
  ~TcpSource() override {
    for (auto& [fd, c] : connections_) {
      c.connection.reset();
      ::close(fd);
    }
    for (auto& l : listeners_) ::close(l.fd);
    if (epoll_ >= 0) ::close(epoll_);
  }

  std::vector<int> ports() const override {
    std::vector<int> out;
    for (const auto& l : listeners_) out.push_back(l.port);
    return out;
  }

  int run(SourceHost& host, dds::StopSource& stop) override {
    auto& batcher = host.batcher();
    while (!stop.stop_requested()) {
      poll(std::min<Clock::duration>(batcher.time_to_flush(), std::chrono::milliseconds(100)),
           batcher);
      batcher.maybe_flush(nullptr);
      host.heartbeat();
    }
    host.drain();
    spdlog::info("tcp ingest stopped: {} detections published, {} rejected ({} unknown reader)",
                 counters_.detections_out.load(), counters_.rejected.load(),
                 counters_.rejected_for(Reject::UnknownReader));
    return dds::kExitOk;
  }

 private:
  struct Listener {
    int fd;
    int port;
    bool proto;
  };
  struct Open {
    int fd = -1;
    std::string address;  // for the per-address limit
    std::uint32_t events = 0;
    std::unique_ptr<TcpConnection> connection;
  };

  static double wall_s() { return static_cast<double>(dds::wall_ns()) / 1e9; }

  void poll(Clock::duration timeout, DetectionSink& sink) {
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
      if (auto it = connections_.find(fd); it != connections_.end()) service(it->second, sink);
    }
    // Connections whose TLS layer still holds decrypted bytes.
    std::vector<int> again(revisit_.begin(), revisit_.end());
    revisit_.clear();
    for (int fd : again)
      if (auto it = connections_.find(fd); it != connections_.end()) service(it->second, sink);
    const auto now = Clock::now();
    std::vector<int> timed_out;
    for (auto& [fd, c] : connections_)
      if (c.connection->check_timeouts(now)) timed_out.push_back(fd);
    for (int fd : timed_out) finish(connections_.at(fd));
  }

  void service(Open& c, DetectionSink& sink) {
    switch (c.connection->service(sink, Clock::now(), wall_s())) {
      case TcpConnection::Next::Read:
        return wait_for(c, EPOLLIN | EPOLLRDHUP);
      case TcpConnection::Next::Write:
        return wait_for(c, EPOLLOUT);
      case TcpConnection::Next::Again:
        revisit_.insert(c.fd);
        return wait_for(c, EPOLLIN | EPOLLRDHUP);
      case TcpConnection::Next::Closed:
        return finish(c);
    }
  }

  // Only what the transport asked for: waiting for input while a write is
  // blocked would wake the loop for nothing, level-triggered.
  void wait_for(Open& c, std::uint32_t want) {
    if (want == c.events) return;
    c.events = want;
    epoll_event ev{};
    ev.events = want;
    ev.data.fd = c.fd;
    if (epoll_ctl(epoll_, EPOLL_CTL_MOD, c.fd, &ev) != 0)
      spdlog::error("epoll_ctl(MOD) for {}: {}", c.connection->peer(), std::strerror(errno));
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
    std::string failed;
    if (fd < 0)
      failed = fmt::format("socket: {}", std::strerror(errno));
    else if (::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) != 0)
      failed = fmt::format("setsockopt(SO_REUSEADDR): {}", std::strerror(errno));
    else if (::bind(fd, res->ai_addr, res->ai_addrlen) != 0 || ::listen(fd, 64) != 0)
      failed = std::strerror(errno);
    freeaddrinfo(res);
    sockaddr_storage bound{};
    socklen_t len = sizeof bound;
    if (failed.empty() && getsockname(fd, reinterpret_cast<sockaddr*>(&bound), &len) != 0)
      failed = fmt::format("getsockname: {}", std::strerror(errno));
    epoll_event ev{};
    ev.events = EPOLLIN;
    ev.data.fd = fd;
    if (failed.empty() && epoll_ctl(epoll_, EPOLL_CTL_ADD, fd, &ev) != 0)
      failed = fmt::format("epoll_ctl: {}", std::strerror(errno));
    if (!failed.empty()) {
      if (fd >= 0) ::close(fd);
      throw dds::ConfigError(fmt::format("--listen: cannot listen on '{}': {}", address, failed));
    }
    const int bound_port = bound.ss_family == AF_INET6
                               ? ntohs(reinterpret_cast<sockaddr_in6*>(&bound)->sin6_port)
                               : ntohs(reinterpret_cast<sockaddr_in*>(&bound)->sin_port);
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
      const auto decision = admission_.decide(reinterpret_cast<const sockaddr*>(&addr), address);
      if (decision.refusal) {
        ::close(fd);
        refuse(*decision.refusal, address,
               fmt::format("connection from {} refused: {}", peer, decision.why));
        continue;
      }
      if (!decision.evict_from.empty()) evict(decision.evict_from, address);
      epoll_event ev{};
      ev.events = EPOLLIN | EPOLLRDHUP;
      ev.data.fd = fd;
      if (epoll_ctl(epoll_, EPOLL_CTL_ADD, fd, &ev) != 0) {
        spdlog::error("epoll_ctl(ADD) for {}: {}", peer, std::strerror(errno));
        ::close(fd);
        continue;
      }
      Open c;
      c.fd = fd;
      c.address = address;
      c.events = ev.events;
      c.connection = std::make_unique<TcpConnection>(tls_ ? tls_->accept(fd) : plain_transport(fd),
                                                     l.proto, peer, policy_, ingest_, Clock::now());
      connections_.emplace(fd, std::move(c));
      admission_.opened(address);
      counters_.connections_open.fetch_add(1);
      spdlog::info("connection from {} ({})", peer, l.proto ? "protobuf" : "text");
    }
  }

  // Closes the least recently active connection from `address`.
  void evict(const std::string& address, const std::string& newcomer) {
    Open* oldest = nullptr;
    for (auto& [fd, c] : connections_)
      if (c.address == address &&
          (!oldest || c.connection->last_activity() < oldest->connection->last_activity()))
        oldest = &c;
    if (!oldest) return;
    refuse(Refusal::Evicted, address,
           fmt::format("connection {} closed to make room for one from {} (--max-connections)",
                       oldest->connection->peer(), newcomer));
    release(*oldest, "closed to make room for another address", /*quiet=*/true);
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

  // A connection that closed itself (peer gone, limit, timeout, refusal).
  void finish(Open& c) {
    const auto& conn = *c.connection;
    if (conn.refusal() && *conn.refusal() != Refusal::Idle) {
      refuse(*conn.refusal(), c.address,
             fmt::format("connection {} closed: {}", conn.peer(), conn.why()));
      return release(c, conn.why(), /*quiet=*/true);
    }
    if (conn.refusal()) counters_.refuse(*conn.refusal());
    release(c, conn.why(), false);
  }

  void release(Open& c, const std::string& why, bool quiet) {
    auto& conn = *c.connection;
    if (!conn.closed()) conn.transport().shutdown();
    spdlog::log(quiet ? spdlog::level::debug : spdlog::level::info,
                "connection {} closed ({}): {} detections accepted, rejected: {}", conn.peer(), why,
                conn.accepted(), conn.rejects().summary());
    const int fd = c.fd;
    epoll_ctl(epoll_, EPOLL_CTL_DEL, fd, nullptr);  // closing removes it anyway
    ::close(fd);
    counters_.connections_open.fetch_sub(1);
    counters_.connections_closed.fetch_add(1);
    admission_.closed(c.address);
    revisit_.erase(fd);
    connections_.erase(fd);
  }

  GatewayCounters& counters_;
  LiveIngest& ingest_;
  Admission admission_;
  std::optional<TokenTable> tokens_;
  std::unique_ptr<TlsContext> tls_;
  ConnectionPolicy policy_;
  int epoll_ = -1;
  std::vector<Listener> listeners_;
  std::unordered_map<int, Open> connections_;
  std::set<int> revisit_;
  RefusalLog refusals_logged_;
};

}  // namespace

std::unique_ptr<Source> make_tcp_source(const SourceContext& c) {
  return std::make_unique<TcpSource>(c);
}

}  // namespace landmarc::gateway
