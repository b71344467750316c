#pragma once
// Real headless Chromium driven over the DevTools protocol on a pipe
// (--remote-debugging-pipe: commands on the browser's fd 3, answers on fd 4,
// each message NUL-terminated JSON). Needs nothing beyond the Debian
// `chromium` package: no driver, no network, no npm.

#include <poll.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <thread>

#include "child_process.hpp"

namespace landmarc::testing {

inline std::string base64_decode(const std::string& in) {
  static const std::string chars =
      "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  unsigned value = 0;
  int bits = -8;
  for (char c : in) {
    const auto pos = chars.find(c);
    if (pos == std::string::npos) continue;  // padding, line breaks
    value = (value << 6) | static_cast<unsigned>(pos);
    bits += 6;
    if (bits >= 0) {
      out.push_back(static_cast<char>((value >> bits) & 0xFF));
      bits -= 8;
    }
  }
  return out;
}

class HeadlessChromium {
 public:
  static constexpr const char* kExecutable = "/usr/bin/chromium";

  HeadlessChromium(const std::filesystem::path& user_data_dir, int width, int height,
                   const std::filesystem::path& log_path) {
    std::vector<std::string> argv = {kExecutable,
                                     "--headless",
                                     "--no-sandbox",
                                     "--disable-gpu",
                                     "--no-first-run",
                                     "--disable-background-networking",
                                     "--disable-component-update",
                                     "--disable-sync",
                                     "--user-data-dir=" + user_data_dir.string(),
                                     "--remote-debugging-pipe",
                                     "--hide-scrollbars",
                                     "--window-size=" + std::to_string(width) + "," +
                                         std::to_string(height),
                                     "about:blank"};
    process_ = std::make_unique<ChildProcess>(
        argv, log_path.string(),
        std::vector<ChildProcess::ExtraPipe>{{3, &to_browser_, true}, {4, &from_browser_, false}});
    auto targets = call("Target.getTargets");
    std::string target_id;
    for (const auto& t : targets["targetInfos"])
      if (t["type"] == "page") target_id = t["targetId"];
    if (target_id.empty())
      target_id = call("Target.createTarget", {{"url", "about:blank"}})["targetId"];
    session_ = call("Target.attachToTarget", {{"targetId", target_id}, {"flatten", true}})
                   ["sessionId"];
    call("Page.enable", {}, true);
    call("Runtime.enable", {}, true);
    call("Emulation.setDeviceMetricsOverride",
         {{"width", width}, {"height", height}, {"deviceScaleFactor", 1}, {"mobile", false}},
         true);
  }
  ~HeadlessChromium() {
    try {
      send("Browser.close", nlohmann::json::object(), false);
    } catch (...) {
    }
    if (to_browser_ >= 0) ::close(to_browser_);
    if (process_) process_->wait(std::chrono::seconds(10));
    if (from_browser_ >= 0) ::close(from_browser_);
  }

  void navigate(const std::string& url) { call("Page.navigate", {{"url", url}}, true); }

  // Value of a JavaScript expression in the page (JSON-serialisable).
  nlohmann::json evaluate(const std::string& expression) {
    auto r = call("Runtime.evaluate", {{"expression", expression}, {"returnByValue", true}}, true);
    if (r.contains("exceptionDetails"))
      throw std::runtime_error("page script failed: " + r["exceptionDetails"].dump());
    return r["result"].value("value", nlohmann::json());
  }

  nlohmann::json evaluate_or_null(const std::string& expression) {
    try {
      return evaluate(expression);
    } catch (const std::runtime_error&) {
      return nullptr;
    }
  }

  // Evaluates `predicate` until it is true or `limit` passes; returns whether
  // it became true. The bound only keeps a broken page from hanging the test.
  bool wait_for(const std::string& predicate, std::chrono::milliseconds limit) {
    const auto deadline = std::chrono::steady_clock::now() + limit;
    while (std::chrono::steady_clock::now() < deadline) {
      // Not true yet, or not evaluable yet (page still loading).
      if (evaluate_or_null("(() => { try { return " + predicate + "; } catch (e) { return null; } })()") ==
          true)
        return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    return false;
  }

  // PNG of the viewport.
  std::string screenshot() {
    auto r = call("Page.captureScreenshot", {{"format", "png"}}, true);
    return base64_decode(r["data"].get<std::string>());
  }

 private:
  int send(const std::string& method, const nlohmann::json& params, bool in_session) {
    const int id = ++next_id_;
    nlohmann::json message = {{"id", id}, {"method", method}, {"params", params}};
    if (in_session) message["sessionId"] = session_;
    std::string text = message.dump();
    text.push_back('\0');
    std::size_t sent = 0;
    while (sent < text.size()) {
      const auto n = ::write(to_browser_, text.data() + sent, text.size() - sent);
      if (n <= 0) throw std::runtime_error("chromium closed its DevTools pipe");
      sent += static_cast<std::size_t>(n);
    }
    return id;
  }

  nlohmann::json call(const std::string& method, nlohmann::json params = nlohmann::json::object(),
                      bool in_session = false) {
    if (params.is_null()) params = nlohmann::json::object();
    const int id = send(method, params, in_session);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    for (;;) {
      while (true) {
        const auto end = buffer_.find('\0');
        if (end == std::string::npos) break;
        auto message = nlohmann::json::parse(buffer_.substr(0, end));
        buffer_.erase(0, end + 1);
        if (message.value("id", -1) != id) continue;  // events and other answers
        if (message.contains("error"))
          throw std::runtime_error(method + " failed: " + message["error"].dump());
        return message["result"];
      }
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
          deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) throw std::runtime_error("chromium did not answer " + method);
      pollfd p{from_browser_, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) continue;
      std::array<char, 65536> chunk;
      const auto n = ::read(from_browser_, chunk.data(), chunk.size());
      if (n <= 0) throw std::runtime_error("chromium exited while answering " + method);
      buffer_.append(chunk.data(), static_cast<std::size_t>(n));
    }
  }

  std::unique_ptr<ChildProcess> process_;
  int to_browser_ = -1, from_browser_ = -1;
  int next_id_ = 0;
  std::string session_;
  std::string buffer_;
};

}  // namespace landmarc::testing
