# DDS services: each a library plus a thin main.
# Metrics, /healthz and the dashboard, used by every service.
add_subdirectory(observability)
set(LANDMARC_SERVICE_BIN_DIR ${CMAKE_BINARY_DIR}/bin CACHE INTERNAL "service executables")

add_library(landmarc_dds STATIC
  dds/src/node.cpp
  dds/src/service.cpp
  dds/src/health.cpp
  dds/src/service_host.cpp
  dds/src/thread_id_cache.cpp
)
target_include_directories(landmarc_dds PUBLIC dds/include)
target_link_libraries(landmarc_dds
  PUBLIC landmarc_core landmarc_dds_types landmarc_observability CLI11::CLI11 Threads::Threads
    ${CMAKE_DL_LIBS}
  PRIVATE landmarc_warnings)
target_compile_definitions(landmarc_dds PRIVATE
  LANDMARC_DEFAULT_QOS_FILE="${PROJECT_SOURCE_DIR}/deploy/qos/landmarc_qos.xml")

# One library and one executable per service, named landmarc-<name>.
function(landmarc_service dir exe)
  add_executable(${exe} ${dir}/main.cpp)
  target_link_libraries(${exe} PRIVATE landmarc_${dir} landmarc_warnings)
  set_target_properties(${exe} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${LANDMARC_SERVICE_BIN_DIR})
endfunction()

add_library(landmarc_reader_gateway STATIC
  reader_gateway/src/ingest.cpp
  reader_gateway/src/access.cpp
  reader_gateway/src/admission.cpp
  reader_gateway/src/transport.cpp
  reader_gateway/src/live_ingest.cpp
  reader_gateway/src/tcp_connection.cpp
  reader_gateway/src/batcher.cpp
  reader_gateway/src/gateway.cpp
  reader_gateway/src/sources.cpp
  reader_gateway/src/sim_source.cpp
  reader_gateway/src/replay_source.cpp
  reader_gateway/src/tcp_source.cpp
  reader_gateway/src/payloads.cpp
  reader_gateway/src/mqtt_source.cpp
  reader_gateway/src/http_source.cpp
)
target_include_directories(landmarc_reader_gateway PUBLIC reader_gateway/include)
# OpenSSL: TLS on the ingest port, and constant-time token comparison.
# libmosquitto: the MQTT source (README, Dependencies).
find_package(PkgConfig REQUIRED)
pkg_check_modules(MOSQUITTO REQUIRED IMPORTED_TARGET libmosquitto)
find_package(nlohmann_json 3 REQUIRED)
target_link_libraries(landmarc_reader_gateway
  PUBLIC landmarc_dds landmarc_observability
  PRIVATE OpenSSL::SSL PkgConfig::MOSQUITTO PkgConfig::HTTPLIB nlohmann_json::nlohmann_json
          landmarc_warnings)
# The simulator source is built when the core provides the simulator.
if(EXISTS ${PROJECT_SOURCE_DIR}/common/src/simulator.cpp)
  target_compile_definitions(landmarc_reader_gateway PRIVATE LANDMARC_HAVE_SIMULATOR)
endif()
landmarc_service(reader_gateway landmarc-gateway)

add_library(landmarc_calibration_aggregator STATIC
  calibration_aggregator/src/windows.cpp
  calibration_aggregator/src/aggregator.cpp
)
target_include_directories(landmarc_calibration_aggregator PUBLIC calibration_aggregator/include)
target_link_libraries(landmarc_calibration_aggregator PUBLIC landmarc_dds landmarc_observability PRIVATE landmarc_warnings)
landmarc_service(calibration_aggregator landmarc-aggregator)

add_library(landmarc_locator STATIC locator/src/locator_service.cpp locator/src/locations_writers.cpp
  locator/src/swap_protocol.cpp)
target_include_directories(landmarc_locator PUBLIC locator/include)
target_link_libraries(landmarc_locator PUBLIC landmarc_dds landmarc_observability PRIVATE landmarc_warnings)
landmarc_service(locator landmarc-locator)

add_library(landmarc_accuracy_monitor STATIC accuracy_monitor/src/monitor.cpp
  accuracy_monitor/src/state_file.cpp)
target_include_directories(landmarc_accuracy_monitor PUBLIC accuracy_monitor/include)
target_link_libraries(landmarc_accuracy_monitor PUBLIC landmarc_dds landmarc_observability PRIVATE landmarc_warnings)
landmarc_service(accuracy_monitor landmarc-monitor)

# The location hub's core (no DDS): zones, fences and the history stores.
add_subdirectory(location_hub/core)

# The location hub service (docs/hub.md) with its omlox HTTP + WebSocket API
# (Boost.Beast, header-only; README, Dependencies).
find_package(Boost 1.74 REQUIRED)
add_library(landmarc_location_hub STATIC
  location_hub/src/omlox.cpp
  location_hub/src/access.cpp
  location_hub/src/hub_state.cpp
  location_hub/src/api.cpp
  location_hub/src/server.cpp
  location_hub/src/mqtt_out.cpp
  location_hub/src/hub_service.cpp
)
target_include_directories(landmarc_location_hub PUBLIC location_hub/include)
target_link_libraries(landmarc_location_hub
  PUBLIC landmarc_hub_core landmarc_dds landmarc_observability nlohmann_json::nlohmann_json
  PRIVATE Boost::headers OpenSSL::SSL OpenSSL::Crypto PkgConfig::MOSQUITTO landmarc_warnings)
# Boost 1.74's Asio turns co_await on under clang only with libc++'s
# <experimental/coroutine>; clang 16 compiles it with libstdc++'s <coroutine>,
# so both are set for clang (the sanitizer and fuzzing builds). clang 14
# fails on the coroutine frames ("Cannot represent a difference across
# sections"), so it is refused here with the way out.
if(CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  if(CMAKE_CXX_COMPILER_VERSION VERSION_LESS 16)
    message(FATAL_ERROR "The location hub needs clang 16 or later (Asio's C++20 coroutines); "
                        "configure with -DCMAKE_CXX_COMPILER=clang++-16")
  endif()
  target_compile_definitions(landmarc_location_hub PRIVATE BOOST_ASIO_HAS_CO_AWAIT=1
                                                           BOOST_ASIO_HAS_STD_COROUTINE=1)
endif()
landmarc_service(location_hub landmarc-hub)
