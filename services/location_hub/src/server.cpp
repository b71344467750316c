#include "landmarc/hub_service/server.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <array>
#include <boost/asio/co_spawn.hpp>
#include <boost/asio/detached.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/redirect_error.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/use_awaitable.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket.hpp>
#include <boost/beast/websocket/ssl.hpp>
#include <deque>
#include <set>
#include <stdexcept>
#include <thread>

#include "landmarc/input_limits.hpp"

namespace landmarc::hub {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace ssl = asio::ssl;
using tcp = asio::ip::tcp;
using asio::awaitable;
using asio::use_awaitable;
using nlohmann::json;

bool params_match(const json& params, const json& item) {
  if (!params.is_object()) return true;
  for (const auto& [key, want] : params.items()) {
    if (key == "token") continue;
    if (key == "trackable_id" && item.contains("trackables") && item["trackables"].is_array()) {
      bool any = false;
      for (const auto& t : item["trackables"]) any = any || t == want;
      if (!any) return false;
      continue;
    }
    if (!item.contains(key) || item[key] != want) return false;
  }
  return true;
}

namespace {

// omlox WebSocket error codes.
constexpr int kErrInvalidSyntax = 10000;
constexpr int kErrUnknownEvent = 10001;
constexpr int kErrUnknownTopic = 10002;
constexpr int kErrUnsubscribeFailed = 10004;
constexpr int kErrNotAuthorized = 10005;

json ws_error(int code, const std::string& description) {
  return {{"event", "error"}, {"payload", {{"code", code}, {"description", description}}}};
}

struct Subscription {
  std::string topic;
  json params;
};

// One WebSocket client, whatever its stream type: the server keeps these,
// enqueues on the I/O thread, and the client's writer sends in order.
class WsClient {
 public:
  virtual ~WsClient() = default;
  virtual void enqueue(std::string text) = 0;
  std::map<std::uint64_t, Subscription> subscriptions;
  bool authorized = false;
};

}  // namespace

struct HubServer::Impl {
  ServerOptions options;
  HubApi& api;
  const AccessPolicy& access;
  ServerCounters& counters;
  asio::io_context ioc{1};
  std::optional<ssl::context> tls;
  tcp::acceptor acceptor{ioc};
  std::thread thread;
  std::set<std::shared_ptr<WsClient>> clients;  // I/O thread only
  std::uint64_t next_subscription = 1;          // I/O thread only
  std::size_t open_connections = 0;             // I/O thread only
  bool stopping = false;

  Impl(ServerOptions o, HubApi& a, const AccessPolicy& p, ServerCounters& c)
      : options(std::move(o)), api(a), access(p), counters(c) {}

  std::string cors_origin(std::string_view origin) const {
    for (const auto& allowed : options.cors_origins) {
      if (allowed == "*") return "*";
      if (allowed == origin) return allowed;
    }
    return {};
  }

  template <class Body>
  void add_cors(http::response<Body>& res, std::string_view origin) const {
    const auto allowed = cors_origin(origin);
    if (allowed.empty()) return;
    res.set(http::field::access_control_allow_origin, allowed);
    res.set(http::field::vary, "Origin");
    res.set(http::field::access_control_allow_headers, "Authorization, Content-Type");
    res.set(http::field::access_control_allow_methods, "GET, POST, PUT, DELETE, OPTIONS");
    res.set(http::field::access_control_max_age, "600");
  }

  http::response<http::string_body> respond(const http::request<http::string_body>& req,
                                            const std::string& peer) {
    http::response<http::string_body> res;
    // HTTP/1.1 answers to 1.0 requests too (RFC 9110: the highest version
    // the server supports); a 1.0 client without keep-alive gets "close".
    res.version(11);
    res.keep_alive(req.keep_alive());
    res.set(http::field::server, "landmarc-hub");
    if (req.method() == http::verb::options) {
      res.result(http::status::no_content);
    } else {
      ApiRequest ar;
      ar.method = std::string(req.method_string());
      ar.target = std::string(req.target());
      ar.body = req.body();
      ar.authorization = std::string(req[http::field::authorization]);
      ar.peer = peer;
      ApiResponse out;
      try {
        out = api.handle(ar);
      } catch (const std::exception& e) {
        // A request must get an answer and a log line, never a dropped
        // connection (the session's coroutine would swallow the exception).
        spdlog::error("{} {} from {}: {}", ar.method, escape_for_log(ar.target), peer, e.what());
        out = {500, json{{"code", 500}, {"message", "internal error"}}.dump(), "application/json"};
      }
      res.result(static_cast<unsigned>(out.status));
      if (out.status != 204) {
        res.set(http::field::content_type, out.content_type);
        if (req.method() != http::verb::head) res.body() = std::move(out.body);
      }
    }
    const auto origin = req[http::field::origin];
    add_cors(res, std::string_view(origin.data(), origin.size()));
    res.prepare_payload();
    return res;
  }

  template <class Stream>
  awaitable<void> write_simple(Stream& stream, unsigned status, const std::string& message) {
    http::response<http::string_body> res{static_cast<http::status>(status), 11};
    res.set(http::field::server, "landmarc-hub");
    res.set(http::field::content_type, "application/json");
    res.keep_alive(false);
    res.body() = json{{"code", status}, {"message", message}}.dump();
    res.prepare_payload();
    beast::error_code ec;
    co_await http::async_write(stream, res, asio::redirect_error(use_awaitable, ec));
  }

  // After an answer sent before the request was read whole (413): stop
  // sending and read what the client still sends, for a moment, so that
  // closing with unread data does not reset the connection and destroy the
  // answer before the client has read it.
  template <class Stream>
  awaitable<void> linger(Stream& stream) {
    beast::error_code ec;
    auto& socket = beast::get_lowest_layer(stream).socket();
    socket.shutdown(tcp::socket::shutdown_send, ec);
    beast::get_lowest_layer(stream).expires_after(std::chrono::seconds(2));
    std::array<char, 16 * 1024> discard;
    for (std::size_t total = 0; !ec && total < (std::size_t{4} << 20);)
      total += co_await beast::get_lowest_layer(stream).async_read_some(
          asio::buffer(discard), asio::redirect_error(use_awaitable, ec));
  }

  template <class Stream>
  awaitable<void> serve(Stream stream, std::string peer) {
    beast::flat_buffer buffer;
    const auto idle = std::chrono::milliseconds(static_cast<long>(options.idle_timeout_s * 1000));
    for (;;) {
      http::request_parser<http::string_body> parser;
      parser.body_limit(options.max_body_bytes);
      parser.header_limit(16 * 1024);
      beast::get_lowest_layer(stream).expires_after(idle);
      beast::error_code ec;
      co_await http::async_read(stream, buffer, parser, asio::redirect_error(use_awaitable, ec));
      if (ec == http::error::body_limit) {
        counters.bodies_too_large.fetch_add(1);
        spdlog::warn("refused a request from {}: body over {} bytes (413)", peer,
                     options.max_body_bytes);
        co_await write_simple(stream, 413,
                              fmt::format("request body over {} bytes", options.max_body_bytes));
        co_await linger(stream);
        co_return;
      }
      if (ec) co_return;  // closed, timed out or malformed
      if (websocket::is_upgrade(parser.get())) {
        co_await serve_websocket(std::move(stream), parser.release(), peer);
        co_return;
      }
      auto res = respond(parser.get(), peer);
      const bool keep = res.keep_alive();
      co_await http::async_write(stream, res, asio::redirect_error(use_awaitable, ec));
      if (ec || !keep) co_return;
    }
  }

  template <class Stream>
  awaitable<void> serve_websocket(Stream stream, http::request<http::string_body> req,
                                  std::string peer) {
    std::string path;
    std::map<std::string, std::string> query;
    if (!split_target(std::string(req.target()), path, query) || path != "/v2/ws/socket") {
      co_await write_simple(stream, 404, "the WebSocket is at /v2/ws/socket");
      co_return;
    }
    // Browsers send any page's WebSocket to any host (no CORS for
    // WebSockets): a page of an origin that --cors-origin does not allow
    // may not read the stream either.
    if (const auto origin = req[http::field::origin];
        !origin.empty() && cors_origin(std::string_view(origin.data(), origin.size())).empty()) {
      counters.ws_origin_refused.fetch_add(1);
      spdlog::warn("refused a WebSocket from {}: origin '{}' not allowed (--cors-origin) (403)",
                   peer, escape_for_log(std::string_view(origin.data(), origin.size()), 128));
      co_await write_simple(stream, 403, "origin not allowed (--cors-origin)");
      co_return;
    }
    bool authorized = !access.reads_need_token;
    if (!req[http::field::authorization].empty()) {
      ApiRequest ar{"GET", path, "", std::string(req[http::field::authorization]), peer};
      if (auto refusal = api.refuse(ar, false)) {
        counters.ws_refused.fetch_add(1);
        co_await write_simple(stream, static_cast<unsigned>(refusal->status), "bad bearer token");
        co_return;
      }
      authorized = true;
    }
    class Client final : public WsClient {
     public:
      Client(websocket::stream<Stream> s, Impl& impl)
          : ws(std::move(s)), wake(ws.get_executor()), impl_(impl) {
        wake.expires_at(std::chrono::steady_clock::time_point::max());
      }
      void enqueue(std::string text) override {
        if (closed) return;
        if (queue.size() >= impl_.options.ws_queue_messages) {
          queue.pop_front();
          impl_.counters.ws_messages_dropped.fetch_add(1);
        }
        queue.push_back(std::move(text));
        wake.cancel();
      }
      awaitable<void> writer(std::shared_ptr<Client> self) {
        beast::error_code ec;
        while (!closed) {
          if (queue.empty()) {
            co_await wake.async_wait(asio::redirect_error(use_awaitable, ec));
            wake.expires_at(std::chrono::steady_clock::time_point::max());
            continue;
          }
          std::string text = std::move(queue.front());
          queue.pop_front();
          ws.text(true);
          co_await ws.async_write(asio::buffer(text), asio::redirect_error(use_awaitable, ec));
          if (ec) {
            closed = true;
            break;
          }
          impl_.counters.ws_messages_out.fetch_add(1, std::memory_order_relaxed);
        }
        (void)self;
      }
      websocket::stream<Stream> ws;
      asio::steady_timer wake;
      std::deque<std::string> queue;
      bool closed = false;

     private:
      Impl& impl_;
    };
    websocket::stream<Stream> ws(std::move(stream));
    beast::get_lowest_layer(ws).expires_never();
    ws.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
    ws.read_message_max(64 * 1024);
    beast::error_code ec;
    co_await ws.async_accept(req, asio::redirect_error(use_awaitable, ec));
    if (ec) co_return;
    auto client = std::make_shared<Client>(std::move(ws), *this);
    client->authorized = authorized;
    clients.insert(client);
    counters.ws_clients.fetch_add(1);
    asio::co_spawn(ioc, client->writer(client), asio::detached);
    beast::flat_buffer buffer;
    while (!client->closed) {
      co_await client->ws.async_read(buffer, asio::redirect_error(use_awaitable, ec));
      if (ec) break;
      const auto text = beast::buffers_to_string(buffer.data());
      buffer.consume(buffer.size());
      on_ws_message(*client, text, peer);
    }
    client->closed = true;
    client->wake.cancel();
    clients.erase(client);
    counters.ws_clients.fetch_sub(1);
  }

  void on_ws_message(WsClient& client, const std::string& text, const std::string& peer) {
    json msg = json::parse(text, nullptr, false);
    if (msg.is_discarded() || !msg.is_object() || !msg.contains("event") ||
        !msg["event"].is_string()) {
      client.enqueue(ws_error(kErrInvalidSyntax, "not an omlox wrapper object").dump());
      return;
    }
    const std::string event = msg["event"];
    const json params = msg.value("params", json::object());
    if (event == "subscribe") {
      const std::string topic = msg.value("topic", "");
      if (topic != kTopicLocations && topic != kTopicFenceEvents) {
        client.enqueue(ws_error(kErrUnknownTopic, fmt::format("unknown topic '{}' (known: {}, {})",
                                                              escape_for_log(topic),
                                                              kTopicLocations, kTopicFenceEvents))
                           .dump());
        return;
      }
      if (!params.is_object()) {
        client.enqueue(ws_error(kErrInvalidSyntax, "params: must be an object").dump());
        return;
      }
      if (!client.authorized) {
        const std::string token =
            params.contains("token") && params["token"].is_string() ? params["token"] : "";
        ApiRequest ar{"GET", "/v2/ws/socket", "", token.empty() ? "" : "Bearer " + token, peer};
        if (api.refuse(ar, false)) {
          counters.ws_refused.fetch_add(1);
          client.enqueue(
              ws_error(kErrNotAuthorized, "a valid token is needed to subscribe").dump());
          return;
        }
      }
      const auto id = next_subscription++;
      json clean = params;
      clean.erase("token");
      client.subscriptions[id] = {topic, clean};
      client.enqueue(
          json{{"event", "subscribed"}, {"topic", topic}, {"subscription_id", id}}.dump());
    } else if (event == "unsubscribe") {
      const auto id = msg.contains("subscription_id") && msg["subscription_id"].is_number_unsigned()
                          ? msg["subscription_id"].get<std::uint64_t>()
                          : 0;
      auto it = client.subscriptions.find(id);
      if (it == client.subscriptions.end()) {
        client.enqueue(ws_error(kErrUnsubscribeFailed, "no such subscription_id").dump());
        return;
      }
      const std::string topic = it->second.topic;
      client.subscriptions.erase(it);
      client.enqueue(
          json{{"event", "unsubscribed"}, {"topic", topic}, {"subscription_id", id}}.dump());
    } else {
      client.enqueue(
          ws_error(kErrUnknownEvent, fmt::format("unknown event '{}'", escape_for_log(event)))
              .dump());
    }
  }

  void deliver(const std::string& topic, const std::vector<json>& items) {
    for (const auto& client : clients)
      for (const auto& [id, sub] : client->subscriptions) {
        if (sub.topic != topic) continue;
        json payload = json::array();
        for (const auto& item : items)
          if (params_match(sub.params, item)) payload.push_back(item);
        if (payload.empty()) continue;
        client->enqueue(json{{"event", "message"},
                             {"topic", topic},
                             {"subscription_id", id},
                             {"payload", std::move(payload)}}
                            .dump());
      }
  }

  awaitable<void> session(tcp::socket socket) {
    beast::error_code ec;
    const auto ep = socket.remote_endpoint(ec);
    const std::string peer = ec ? "?" : fmt::format("{}:{}", ep.address().to_string(), ep.port());
    ++open_connections;
    struct Count {
      Impl& impl;
      ~Count() { --impl.open_connections; }
    } count{*this};
    if (tls) {
      beast::ssl_stream<beast::tcp_stream> stream(std::move(socket), *tls);
      beast::get_lowest_layer(stream).expires_after(std::chrono::seconds(10));
      co_await stream.async_handshake(ssl::stream_base::server,
                                      asio::redirect_error(use_awaitable, ec));
      if (ec) {
        counters.tls_failed.fetch_add(1);
        spdlog::warn("TLS handshake with {} failed: {}", peer, ec.message());
        co_return;
      }
      co_await serve(std::move(stream), peer);
    } else {
      co_await serve(beast::tcp_stream(std::move(socket)), peer);
    }
  }

  awaitable<void> accept_loop() {
    for (;;) {
      beast::error_code ec;
      tcp::socket socket = co_await acceptor.async_accept(asio::redirect_error(use_awaitable, ec));
      if (ec) {
        if (stopping || ec == asio::error::operation_aborted) co_return;
        continue;
      }
      counters.connections.fetch_add(1, std::memory_order_relaxed);
      if (open_connections >= options.max_connections) {
        if (counters.connections_refused.fetch_add(1) % 100 == 0)
          spdlog::warn("refused a connection: {} open (--max-connections)", open_connections);
        socket.close(ec);
        continue;
      }
      asio::co_spawn(ioc, session(std::move(socket)), asio::detached);
    }
  }
};

HubServer::HubServer(ServerOptions options, HubApi& api, const AccessPolicy& access)
    : impl_(std::make_unique<Impl>(std::move(options), api, access, counters_)) {
  auto& o = impl_->options;
  if (o.tls_cert.empty() != o.tls_key.empty())
    throw std::invalid_argument("--tls-cert and --tls-key go together");
  if (!o.tls_cert.empty()) {
    impl_->tls.emplace(ssl::context::tls_server);
    impl_->tls->set_options(ssl::context::default_workarounds | ssl::context::no_sslv2 |
                            ssl::context::no_sslv3 | ssl::context::no_tlsv1 |
                            ssl::context::no_tlsv1_1);
    beast::error_code ec;
    impl_->tls->use_certificate_chain_file(o.tls_cert, ec);
    if (ec) throw std::invalid_argument(fmt::format("--tls-cert {}: {}", o.tls_cert, ec.message()));
    impl_->tls->use_private_key_file(o.tls_key, ssl::context::pem, ec);
    if (ec) throw std::invalid_argument(fmt::format("--tls-key {}: {}", o.tls_key, ec.message()));
  }
}

HubServer::~HubServer() { stop(); }

int HubServer::start() {
  auto& i = *impl_;
  beast::error_code ec;
  const auto address = asio::ip::make_address(i.options.host, ec);
  if (ec) throw std::runtime_error(fmt::format("--http-host {}: {}", i.options.host, ec.message()));
  auto listen = [&](int port) {
    if (i.acceptor.is_open()) i.acceptor.close(ec);
    const tcp::endpoint ep(address, static_cast<unsigned short>(port));
    i.acceptor.open(ep.protocol(), ec);
    if (!ec) i.acceptor.set_option(asio::socket_base::reuse_address(true), ec);
    if (!ec) i.acceptor.bind(ep, ec);
    if (!ec) i.acceptor.listen(asio::socket_base::max_listen_connections, ec);
  };
  listen(i.options.port);
  if (ec && !i.options.port_given && i.options.port != 0) {
    spdlog::warn("default port {}:{} unavailable ({}); the API takes a free port instead",
                 i.options.host, i.options.port, ec.message());
    listen(0);
  }
  if (ec)
    throw std::runtime_error(
        fmt::format("cannot listen on {}:{}: {}", i.options.host, i.options.port, ec.message()));
  const int port = i.acceptor.local_endpoint().port();
  asio::co_spawn(i.ioc, i.accept_loop(), asio::detached);
  i.thread = std::thread([&i] { i.ioc.run(); });
  return port;
}

void HubServer::stop() {
  auto& i = *impl_;
  if (!i.thread.joinable()) return;
  asio::post(i.ioc, [&i] {
    i.stopping = true;
    beast::error_code ec;
    i.acceptor.close(ec);
  });
  // Open connections and their coroutines end with the context.
  i.ioc.stop();
  i.thread.join();
}

void HubServer::publish(const std::string& topic, std::vector<json> items) {
  if (items.empty() || !impl_->thread.joinable()) return;
  asio::post(impl_->ioc, [impl = impl_.get(), topic, items = std::move(items)] {
    impl->deliver(topic, items);
  });
}

}  // namespace landmarc::hub
