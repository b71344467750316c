// HTTP routes of the dashboard: static files, the JSON API, the live stream.
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <atomic>
#include <charconv>
#include <limits>
#include <optional>
#include <thread>

#include "landmarc/input_limits.hpp"
#include "landmarc/observability/dashboard.hpp"
#include "landmarc/observability/http_server.hpp"
#include "web_assets.hpp"
// Last: <resolv.h>, which httplib pulls in, defines a macro `_res` that
// breaks Eigen's headers when they come after it.
#include <httplib.h>

namespace landmarc::obs {

namespace {

// Snapshots are sent at most this often, however fast estimates arrive.
constexpr auto kMinPushInterval = std::chrono::milliseconds(250);
// A comment line this often keeps proxies and the browser's stream open.
constexpr auto kKeepAlive = std::chrono::milliseconds(1000);

void send_json(httplib::Response& res, const nlohmann::json& body) {
  res.set_header("Cache-Control", "no-store");
  res.set_header("Access-Control-Allow-Origin", "*");
  res.set_content(body.dump() + "\n", "application/json");
}

void serve_asset(httplib::Server& server, const web::Asset& asset, const std::string& route) {
  server.Get(route, [&asset](const httplib::Request&, httplib::Response& res) {
    res.set_header("Cache-Control", "no-cache");
    res.set_content(reinterpret_cast<const char*>(asset.data), asset.size,
                    std::string(asset.content_type).c_str());
  });
}

// `offset` and `limit` of a list request; a bad one is answered 400 with
// the reason, and nullopt returned.
std::optional<ListPage> parse_page(const httplib::Request& req, httplib::Response& res) {
  ListPage page;
  for (const auto& [name, target] :
       {std::pair{"offset", &page.offset}, std::pair{"limit", &page.limit}}) {
    if (!req.has_param(name)) continue;
    const std::string value = req.get_param_value(name);
    std::size_t parsed = 0;
    const auto [end, ec] = std::from_chars(value.data(), value.data() + value.size(), parsed);
    const bool is_limit = std::string_view(name) == "limit";
    if (ec != std::errc{} || end != value.data() + value.size() || (parsed == 0 && is_limit)) {
      res.status = 400;
      send_json(res, {{"error", fmt::format("{}: want a whole number{}, got '{}'", name,
                                            is_limit ? " above 0" : "", escape_for_log(value))}});
      return std::nullopt;
    }
    *target = parsed;
  }
  return page;
}

}  // namespace

void install_dashboard(HttpServer& http, std::shared_ptr<DashboardState> state) {
  auto& server = http.native();
  http.on_stop([state] { state->close(); });

  for (std::size_t i = 0; i < web::kAssetCount; ++i) {
    const auto& asset = web::kAssets[i];
    serve_asset(server, asset, std::string(asset.path));
    if (asset.path == "/index.html") serve_asset(server, asset, "/");
  }

  server.Get("/api/site", [state](const httplib::Request&, httplib::Response& res) {
    send_json(res, state->site_json());
  });
  server.Get("/api/estimates", [state](const httplib::Request& req, httplib::Response& res) {
    if (auto page = parse_page(req, res)) send_json(res, state->estimates_json(*page));
  });
  server.Get("/api/accuracy", [state](const httplib::Request&, httplib::Response& res) {
    send_json(res, state->accuracy_json());
  });
  server.Get("/api/alarms", [state](const httplib::Request& req, httplib::Response& res) {
    if (auto page = parse_page(req, res)) send_json(res, state->alarms_json(*page));
  });
  server.Get("/api", [](const httplib::Request&, httplib::Response& res) {
    send_json(res, {{"endpoints",
                     {"/api/site", "/api/estimates", "/api/accuracy", "/api/alarms", "/api/events",
                      "/metrics", "/healthz"}}});
  });

  server.Get("/api/events", [state](const httplib::Request&, httplib::Response& res) {
    if (state->open_streams() >= state->limits().max_streams) {
      res.status = 503;
      send_json(res, {{"error", "too many live streams open"}});
      return;
    }
    state->stream_opened();
    res.set_header("Cache-Control", "no-store");
    res.set_header("X-Accel-Buffering", "no");
    constexpr auto kNever = std::numeric_limits<std::uint64_t>::max();
    auto sent = std::make_shared<std::uint64_t>(kNever);
    res.set_chunked_content_provider(
        "text/event-stream",
        [state, sent](std::size_t, httplib::DataSink& sink) {
          if (*sent != kNever) std::this_thread::sleep_for(kMinPushInterval);
          const auto now =
              *sent == kNever ? state->version() : state->wait_change(*sent, kKeepAlive);
          if (state->closed()) {
            sink.done();
            return false;
          }
          std::string message;
          if (*sent == kNever) message = "retry: 2000\n";
          if (now != *sent) {
            message += fmt::format("event: snapshot\nid: {}\ndata: {}\n\n", now,
                                   state->snapshot_json().dump());
            *sent = now;
          } else {
            message += ": keep-alive\n\n";
          }
          return sink.write(message.data(), message.size());
        },
        [state](bool) { state->stream_closed(); });
  });
}

}  // namespace landmarc::obs
