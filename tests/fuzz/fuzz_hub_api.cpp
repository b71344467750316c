// libFuzzer target: the hub's REST API as a function of a request (zones and
// fences as JSON, paths, query strings, time ranges), over a SQLite history
// store in a scratch folder (the store needs write-ahead logging, which an
// in-memory database has not). Input: the first byte picks the method, the bytes up
// to the first newline are the target, the rest is the body; every request
// carries a read-write token, so the write routes are reached.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>
#include <system_error>

#include "landmarc/hub_service/api.hpp"

namespace {

using namespace landmarc::hub;

constexpr std::string_view kToken = "fuzz-token-0123456789abcdef";

// The history store's scratch folder, removed at exit (a plain array: no
// destructor runs before the exit handler that reads it).
char scratch_dir[] = "/tmp/landmarc-fuzz-hub-XXXXXX";

std::string scratch_store() {
  if (::mkdtemp(scratch_dir) == nullptr) std::abort();
  std::atexit([] {
    std::error_code ignored;
    std::filesystem::remove_all(scratch_dir, ignored);
  });
  return "sqlite:" + std::string(scratch_dir) + "/history.db";
}

struct Hub {
  Hub()
      : state(open_history_store(scratch_store()), {}, 0, {"T1", "T2"}),
        api(state, access, LocationContext{},
            [](const ApiRequest&) { return json_error(404, "no service route"); }) {
    const std::string tokens = "/tmp/landmarc-fuzz-hub-tokens-" + std::to_string(::getpid());
    std::ofstream(tokens) << kToken << "\n";
    access.tokens.load(tokens, Grant::Write);
    ::unlink(tokens.c_str());
    LocationRecord fix;
    fix.tag_id = "T1";
    fix.x = 1.0;
    fix.y = 2.0;
    fix.event_ns = fix.received_ns = 1'000'000'000;
    fix.accuracy_m = 0.5;
    state.store_batch({fix});
  }
  AccessPolicy access;
  HubState state;
  HubApi api;
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static Hub hub;
  if (size == 0) return 0;
  static constexpr const char* kMethods[] = {"GET", "POST", "PUT", "DELETE", "OPTIONS"};
  std::string_view rest(reinterpret_cast<const char*>(data + 1), size - 1);
  const auto nl = rest.find('\n');
  ApiRequest request;
  request.method = kMethods[data[0] % 5];
  request.target = std::string(nl == rest.npos ? rest : rest.substr(0, nl));
  request.body = nl == rest.npos ? std::string{} : std::string(rest.substr(nl + 1));
  request.authorization = "Bearer " + std::string(kToken);
  request.peer = "fuzz";
  hub.api.handle(request);
  return 0;
}
