# Alarms, metrics, HTTP endpoints and the dashboard.
add_executable(observability_unit_tests
  test_accuracy_observer.cpp
  test_alarms.cpp
  test_leave_one_out.cpp
  test_output_watch.cpp
)
# Alarms on simulated data need the core's radio simulator.
if(EXISTS ${PROJECT_SOURCE_DIR}/common/src/simulator.cpp)
  target_sources(observability_unit_tests PRIVATE test_alarms_simulated.cpp)
endif()
target_link_libraries(observability_unit_tests
  PRIVATE landmarc_core landmarc_observability GTest::gtest_main landmarc_warnings)
target_compile_definitions(observability_unit_tests PRIVATE
  LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites")
gtest_discover_tests(observability_unit_tests PROPERTIES LABELS unit)

# Metrics, health, JSON API and live stream over real HTTP (127.0.0.1).
add_executable(observability_http_tests test_http.cpp)
target_link_libraries(observability_http_tests
  PRIVATE landmarc_observability PkgConfig::HTTPLIB GTest::gtest_main landmarc_warnings)
gtest_discover_tests(observability_http_tests PROPERTIES LABELS unit)

# The dashboard in real headless Chromium (Debian's chromium package).
if(EXISTS ${PROJECT_SOURCE_DIR}/common/src/simulator.cpp)
  find_package(nlohmann_json 3 REQUIRED)
  add_executable(observability_browser_tests test_dashboard_browser.cpp)
  target_link_libraries(observability_browser_tests
    PRIVATE landmarc_core nlohmann_json::nlohmann_json GTest::gtest_main landmarc_warnings)
  target_compile_definitions(observability_browser_tests PRIVATE
    LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites"
    LANDMARC_DASHBOARD_DEMO="$<TARGET_FILE:landmarc-dashboard-demo>"
    LANDMARC_TEST_ARTIFACT_DIR="${CMAKE_CURRENT_BINARY_DIR}/artifacts")
  add_dependencies(observability_browser_tests landmarc-dashboard-demo)
  # One browser at a time: the machines running the suite may be small.
  gtest_discover_tests(observability_browser_tests
    PROPERTIES LABELS browser RESOURCE_LOCK chromium TIMEOUT 300)
endif()

# The endpoints and the dashboard against the running services.
if(TARGET landmarc-monitor AND TARGET landmarc-gateway)
  add_executable(observability_system_tests test_running_system.cpp)
  target_link_libraries(observability_system_tests
    PRIVATE landmarc_core nlohmann_json::nlohmann_json PkgConfig::HTTPLIB GTest::gtest_main
            landmarc_warnings)
  target_compile_definitions(observability_system_tests PRIVATE
    LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites"
    LANDMARC_SERVICE_BIN="${LANDMARC_SERVICE_BIN_DIR}"
    LANDMARC_QOS_FILE="${PROJECT_SOURCE_DIR}/deploy/qos/landmarc_qos.xml"
    LANDMARC_TEST_ARTIFACT_DIR="${CMAKE_CURRENT_BINARY_DIR}/artifacts")
  add_dependencies(observability_system_tests
    landmarc-gateway landmarc-aggregator landmarc-locator landmarc-monitor)
  gtest_discover_tests(observability_system_tests
    PROPERTIES LABELS "browser;integration" RESOURCE_LOCK chromium TIMEOUT 300)
endif()

# Child processes of the end-to-end tests come from the process library.
foreach(_t observability_browser_tests observability_system_tests)
  if(TARGET ${_t})
    target_link_libraries(${_t} PRIVATE landmarc_process)
  endif()
endforeach()
