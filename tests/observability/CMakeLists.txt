# Alarms, metrics, HTTP endpoints and the dashboard.
add_executable(observability_unit_tests
  test_alarms.cpp
)
# Alarms on simulated data need the core's radio simulator.
if(EXISTS ${PROJECT_SOURCE_DIR}/common/src/simulator.cpp)
  target_sources(observability_unit_tests PRIVATE test_alarms_simulated.cpp)
endif()
target_link_libraries(observability_unit_tests
  PRIVATE landmarc_core GTest::gtest_main landmarc_warnings)
target_compile_definitions(observability_unit_tests PRIVATE
  LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites")
gtest_discover_tests(observability_unit_tests PROPERTIES LABELS unit)
