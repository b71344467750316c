add_executable(unit_tests
  test_site.cpp
)
target_link_libraries(unit_tests PRIVATE landmarc_core GTest::gtest_main landmarc_warnings)
gtest_discover_tests(unit_tests PROPERTIES LABELS unit)
