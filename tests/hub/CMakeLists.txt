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
# (needs root, as CI runs; fails without it rather than skipping).
add_test(NAME hub.store_faults
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/test_hub_store_faults.py
                 $<TARGET_FILE:landmarc-hub> $<TARGET_FILE:hub_stream_publisher>
                 ${PROJECT_SOURCE_DIR}/deploy/qos/landmarc_qos.xml
                 ${PROJECT_SOURCE_DIR}/deploy/sites/warehouse.json)
set_tests_properties(hub.store_faults PROPERTIES LABELS integration TIMEOUT 120)
