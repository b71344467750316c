# The location hub as real processes: a test publisher of LocationEstimates
# over DDS, a WebSocket client and REST calls (test_hub.py). Debian's
# python3, where python3-websockets is installed.
add_executable(hub_fix_publisher fix_publisher.cpp)
target_link_libraries(hub_fix_publisher PRIVATE landmarc_dds landmarc_warnings)
add_test(NAME hub.api_websocket_history
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/test_hub.py
                 $<TARGET_FILE:landmarc-hub> $<TARGET_FILE:hub_fix_publisher>
                 ${PROJECT_SOURCE_DIR}/deploy/qos/landmarc_qos.xml)
set_tests_properties(hub.api_websocket_history PROPERTIES LABELS integration TIMEOUT 180)

add_executable(hub_service_unit_tests test_hub_unit.cpp)
target_link_libraries(hub_service_unit_tests PRIVATE landmarc_location_hub GTest::gtest_main
  landmarc_warnings)
gtest_discover_tests(hub_service_unit_tests PROPERTIES LABELS unit TIMEOUT 60 DISCOVERY_TIMEOUT 30)

# The running hub with its history on a full tmpfs and on a read-only mount
# (needs root, as CI runs; fails without it rather than skipping). Its
# publisher is a bench program, absent from the sanitizer and fuzzing builds
# (tests/bench comes after this folder, so the target cannot be tested for
# here; the generator expression below resolves it at generation time).
if(LANDMARC_SANITIZE STREQUAL "" AND NOT LANDMARC_FUZZ)
add_test(NAME hub.store_faults
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/test_hub_store_faults.py
                 $<TARGET_FILE:landmarc-hub> $<TARGET_FILE:hub_stream_publisher>
                 ${PROJECT_SOURCE_DIR}/deploy/qos/landmarc_qos.xml
                 ${PROJECT_SOURCE_DIR}/deploy/sites/warehouse.json)
set_tests_properties(hub.store_faults PROPERTIES LABELS integration TIMEOUT 120)
endif()

# Access control of the running hub from outside: TLS, tokens, CORS, limits,
# retention, MQTT over TLS (test_hub_access.py; openssl and mosquitto).
add_test(NAME hub.access_control
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/test_hub_access.py
                 $<TARGET_FILE:landmarc-hub> $<TARGET_FILE:hub_fix_publisher>
                 ${PROJECT_SOURCE_DIR}/deploy/qos/landmarc_qos.xml)
set_tests_properties(hub.access_control PROPERTIES LABELS integration TIMEOUT 240)

# The hub part of the dashboard in real headless Chromium (Debian's
# chromium): zones on the map, fence events listed, playback. Not in the
# sanitizer builds, which run the unit and integration tests only.
if(TARGET landmarc-dashboard-demo AND LANDMARC_SANITIZE STREQUAL "" AND NOT LANDMARC_FUZZ)
  find_package(nlohmann_json 3 REQUIRED)
  add_executable(hub_dashboard_browser_tests test_hub_dashboard_browser.cpp)
  target_link_libraries(hub_dashboard_browser_tests
    PRIVATE landmarc_process nlohmann_json::nlohmann_json GTest::gtest_main landmarc_warnings)
  target_compile_definitions(hub_dashboard_browser_tests PRIVATE
    LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites"
    LANDMARC_DASHBOARD_DEMO="$<TARGET_FILE:landmarc-dashboard-demo>"
    LANDMARC_HUB="$<TARGET_FILE:landmarc-hub>"
    LANDMARC_FIX_PUBLISHER="$<TARGET_FILE:hub_fix_publisher>"
    LANDMARC_QOS_FILE="${PROJECT_SOURCE_DIR}/deploy/qos/landmarc_qos.xml"
    LANDMARC_TEST_ARTIFACT_DIR="${CMAKE_CURRENT_BINARY_DIR}/artifacts")
  add_dependencies(hub_dashboard_browser_tests landmarc-dashboard-demo landmarc-hub
    hub_fix_publisher)
  gtest_discover_tests(hub_dashboard_browser_tests
    PROPERTIES LABELS browser RESOURCE_LOCK chromium TIMEOUT 300)
endif()
