#pragma once
// The main() every service shares: common and service flags, the QoS
// profiles, the site, then the service's run loop until a stop is requested.

#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include <string>

#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/site.hpp"

namespace landmarc::dds {

// Service must be constructible from (CommonOptions, Options, Site) and have
// int run(StopSource&). `transport` is the service's default for --transport.
template <typename Service, typename Options>
int service_main(int argc, char** argv, const std::string& description, const std::string& program,
                 const std::string& role, void (*add_options)(CLI::App&, Options&),
                 const std::string& transport = "shm") {
  CLI::App app{description, program};
  CommonOptions common;
  common.transport = transport;
  Options options;
  add_common_options(app, common);
  add_options(app, options);
  return run_service(app, argc, argv, role, common, [&](StopSource& stop) {
    const auto qos = load_qos_profiles(common.qos_profiles);
    spdlog::debug("QoS profiles from {}", qos);
    Service service(common, options, load_site(common.site));
    const int code = service.run(stop);
    stop.teardown_started(code);  // bounded by --exit-timeout from here on
    return code;
  });
}

}  // namespace landmarc::dds
