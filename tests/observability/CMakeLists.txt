# Alarms, metrics, HTTP endpoints and the dashboard.
add_executable(observability_unit_tests
  test_alarms.cpp
)
target_link_libraries(observability_unit_tests
  PRIVATE landmarc_core GTest::gtest_main landmarc_warnings)
gtest_discover_tests(observability_unit_tests PROPERTIES LABELS unit)
