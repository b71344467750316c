# Integration tests: real service processes on their own DDS domain.
add_executable(location_recorder location_recorder.cpp)
target_link_libraries(location_recorder PRIVATE landmarc_dds landmarc_warnings)

find_package(nlohmann_json REQUIRED)
set(_integration_defs
  LANDMARC_SERVICE_DIR="${LANDMARC_SERVICE_BIN_DIR}"
  LANDMARC_CLI="$<TARGET_FILE:landmarc>"
  LANDMARC_RECORDER="$<TARGET_FILE:location_recorder>"
  LANDMARC_QOS_FILE="${PROJECT_SOURCE_DIR}/deploy/qos/landmarc_qos.xml"
  LANDMARC_FIXTURES="${PROJECT_SOURCE_DIR}/tests/fixtures"
  LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites")

add_executable(services_integration_tests test_pipeline.cpp)
target_link_libraries(services_integration_tests PRIVATE
  landmarc_core GTest::gtest_main nlohmann_json::nlohmann_json fmt::fmt landmarc_warnings)
target_compile_definitions(services_integration_tests PRIVATE ${_integration_defs})
add_dependencies(services_integration_tests landmarc landmarc-gateway landmarc-aggregator
  landmarc-locator landmarc-monitor location_recorder)
gtest_discover_tests(services_integration_tests PROPERTIES LABELS integration TIMEOUT 300
  DISCOVERY_TIMEOUT 30)

add_executable(services_tcp_tests test_tcp_ingest.cpp)
target_link_libraries(services_tcp_tests PRIVATE
  landmarc_reader_gateway GTest::gtest_main fmt::fmt landmarc_warnings)
target_compile_definitions(services_tcp_tests PRIVATE ${_integration_defs})
add_dependencies(services_tcp_tests landmarc landmarc-gateway landmarc-aggregator
  landmarc-locator location_recorder)
gtest_discover_tests(services_tcp_tests PROPERTIES LABELS integration TIMEOUT 120
  DISCOVERY_TIMEOUT 30)

add_executable(services_unit_tests test_services_unit.cpp test_swap_protocol.cpp test_failover.cpp test_standby.cpp
  test_calibration_history.cpp test_stop_source.cpp test_monitor_state.cpp test_thread_id_cache.cpp)
target_link_libraries(services_unit_tests PRIVATE
  landmarc_reader_gateway landmarc_calibration_aggregator landmarc_locator
  landmarc_accuracy_monitor landmarc_process GTest::gtest_main
  landmarc_warnings)
gtest_discover_tests(services_unit_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 30)

# Failover, planned swap and sharding. They measure gaps in a live stream,
# so they run alone (RUN_SERIAL) rather than beside CPU-heavy tests.
add_executable(services_swap_tests test_swap.cpp)
target_link_libraries(services_swap_tests PRIVATE
  landmarc_locator landmarc_core GTest::gtest_main fmt::fmt landmarc_warnings)
target_compile_definitions(services_swap_tests PRIVATE ${_integration_defs})
add_dependencies(services_swap_tests landmarc landmarc-gateway landmarc-aggregator
  landmarc-locator location_recorder)
gtest_discover_tests(services_swap_tests PROPERTIES LABELS integration TIMEOUT 180 RUN_SERIAL TRUE
  DISCOVERY_TIMEOUT 30)

# TCP ingest access control: allow-list, limits, tokens, TLS. The openssl
# program makes the tests' throwaway certificates.
find_program(LANDMARC_OPENSSL_PROGRAM openssl REQUIRED)
add_executable(services_tcp_access_tests test_tcp_access.cpp)
target_link_libraries(services_tcp_access_tests PRIVATE
  landmarc_reader_gateway OpenSSL::SSL GTest::gtest_main fmt::fmt landmarc_warnings)
target_compile_definitions(services_tcp_access_tests PRIVATE ${_integration_defs}
  LANDMARC_OPENSSL="${LANDMARC_OPENSSL_PROGRAM}")
add_dependencies(services_tcp_access_tests landmarc-gateway)
gtest_discover_tests(services_tcp_access_tests PROPERTIES LABELS integration TIMEOUT 120
  DISCOVERY_TIMEOUT 30)

# `landmarc up`: the supervisor the README's first command runs.
add_executable(landmarc_up_tests test_up.cpp)
target_link_libraries(landmarc_up_tests PRIVATE
  landmarc_core GTest::gtest_main fmt::fmt landmarc_warnings)
target_compile_definitions(landmarc_up_tests PRIVATE ${_integration_defs})
add_dependencies(landmarc_up_tests landmarc landmarc-gateway landmarc-aggregator
  landmarc-locator landmarc-monitor landmarc-hub)
gtest_discover_tests(landmarc_up_tests PROPERTIES LABELS integration TIMEOUT 300
  DISCOVERY_TIMEOUT 30)

# Every test here that starts processes does it with the process library.
foreach(_t services_integration_tests services_tcp_tests services_swap_tests
           services_tcp_access_tests landmarc_up_tests)
  target_link_libraries(${_t} PRIVATE landmarc_process)
endforeach()

# Aggregator restarts and pauses: calibration epochs of the right run,
# checked by an independent subscriber that recomputes every estimate.
add_executable(calibration_checker calibration_checker.cpp)
target_link_libraries(calibration_checker PRIVATE landmarc_locator landmarc_warnings)
add_executable(services_restart_tests test_restarts.cpp)
target_link_libraries(services_restart_tests PRIVATE
  landmarc_core landmarc_process GTest::gtest_main fmt::fmt landmarc_warnings)
target_compile_definitions(services_restart_tests PRIVATE ${_integration_defs}
  LANDMARC_CHECKER="$<TARGET_FILE:calibration_checker>")
add_dependencies(services_restart_tests landmarc-gateway landmarc-aggregator landmarc-locator
  landmarc-monitor calibration_checker)
gtest_discover_tests(services_restart_tests PROPERTIES LABELS integration TIMEOUT 120 RUN_SERIAL TRUE
  DISCOVERY_TIMEOUT 30)

# The TCP ingest's connection and admission rules over an in-memory
# transport: no sockets, no DDS, no sleeps.
add_executable(gateway_tcp_unit_tests test_tcp_connection.cpp)
target_link_libraries(gateway_tcp_unit_tests PRIVATE
  landmarc_reader_gateway GTest::gtest_main fmt::fmt landmarc_warnings)
gtest_discover_tests(gateway_tcp_unit_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 30)

# A simulating gateway restarted after SIGKILL goes on with the site clock.
add_executable(gateway_restart_tests test_gateway_restart.cpp)
target_link_libraries(gateway_restart_tests PRIVATE
  landmarc_dds GTest::gtest_main fmt::fmt landmarc_warnings)
target_compile_definitions(gateway_restart_tests PRIVATE ${_integration_defs})
add_dependencies(gateway_restart_tests landmarc-gateway)
gtest_discover_tests(gateway_restart_tests PROPERTIES LABELS integration TIMEOUT 180
  DISCOVERY_TIMEOUT 30)

# MQTT/HTTP payload formats, without a network.
add_executable(gateway_payload_tests test_payloads.cpp)
target_link_libraries(gateway_payload_tests PRIVATE
  landmarc_reader_gateway GTest::gtest_main landmarc_warnings)
gtest_discover_tests(gateway_payload_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 30)

# The MQTT source against Debian's mosquitto, started by the test.
find_package(PkgConfig REQUIRED)
pkg_check_modules(MOSQUITTO REQUIRED IMPORTED_TARGET libmosquitto)
add_executable(services_mqtt_tests test_mqtt_ingest.cpp)
target_link_libraries(services_mqtt_tests PRIVATE
  landmarc_dds landmarc_core PkgConfig::MOSQUITTO GTest::gtest_main fmt::fmt landmarc_warnings)
target_compile_definitions(services_mqtt_tests PRIVATE ${_integration_defs}
  LANDMARC_OPENSSL="${LANDMARC_OPENSSL_PROGRAM}")
add_dependencies(services_mqtt_tests landmarc landmarc-gateway landmarc-aggregator landmarc-locator
  location_recorder)
gtest_discover_tests(services_mqtt_tests PROPERTIES LABELS integration TIMEOUT 180
  DISCOVERY_TIMEOUT 30)

# The HTTP source over real sockets, plain and HTTPS (cpp-httplib's client).
add_executable(services_http_source_tests test_http_source.cpp)
target_link_libraries(services_http_source_tests PRIVATE
  landmarc_dds landmarc_core PkgConfig::HTTPLIB GTest::gtest_main fmt::fmt landmarc_warnings)
target_compile_definitions(services_http_source_tests PRIVATE ${_integration_defs}
  LANDMARC_OPENSSL="${LANDMARC_OPENSSL_PROGRAM}")
add_dependencies(services_http_source_tests landmarc landmarc-gateway landmarc-aggregator
  landmarc-locator location_recorder)
gtest_discover_tests(services_http_source_tests PROPERTIES LABELS integration TIMEOUT 120
  DISCOVERY_TIMEOUT 30)

# The gateway's process tests start processes with the process library too.
foreach(_t gateway_restart_tests services_mqtt_tests services_http_source_tests)
  target_link_libraries(${_t} PRIVATE landmarc_process)
endforeach()

# The location hub's PostgreSQL history store on a real server the test
# starts (Debian's postgresql package), compared with the SQLite store.
add_executable(hub_store_integration_tests test_hub_postgres.cpp)
target_include_directories(hub_store_integration_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_link_libraries(hub_store_integration_tests PRIVATE landmarc_hub_core GTest::gtest_main
  landmarc_warnings)
gtest_discover_tests(hub_store_integration_tests PROPERTIES LABELS integration TIMEOUT 120
  DISCOVERY_TIMEOUT 30)

# Chaos: kill -9 and SIGSTOP/SIGCONT of each service in turn, checked by an
# independent subscriber that recomputes every window from the detections.
# About 90 s, so not part of the default run (./deploy/test.sh -L chaos).
add_executable(chaos_checker chaos_checker.cpp)
target_link_libraries(chaos_checker PRIVATE landmarc_dds landmarc_core landmarc_warnings)
add_executable(services_chaos_tests test_chaos.cpp)
target_link_libraries(services_chaos_tests PRIVATE
  landmarc_core landmarc_process GTest::gtest_main fmt::fmt landmarc_warnings)
target_compile_definitions(services_chaos_tests PRIVATE ${_integration_defs}
  LANDMARC_CHAOS_CHECKER="$<TARGET_FILE:chaos_checker>")
add_dependencies(services_chaos_tests landmarc-gateway landmarc-aggregator landmarc-locator
  landmarc-monitor chaos_checker)
gtest_discover_tests(services_chaos_tests PROPERTIES LABELS chaos TIMEOUT 300 RUN_SERIAL TRUE
  DISCOVERY_TIMEOUT 30)

# The monitor fed estimates no locator of ours writes (a coordinate not a
# number, no tag id), by the hub tests' publisher.
add_test(NAME integration.monitor_bad_values
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/test_monitor_bad_values.py
                 $<TARGET_FILE:landmarc-monitor> $<TARGET_FILE:hub_fix_publisher>
                 ${PROJECT_SOURCE_DIR}/deploy/qos/landmarc_qos.xml)
set_tests_properties(integration.monitor_bad_values PROPERTIES LABELS integration TIMEOUT 120)
