add_executable(unit_tests
  test_site.cpp
  test_input_limits.cpp
  test_secret_file.cpp
  test_csv.cpp
  test_locator.cpp
  test_evaluation.cpp
  test_cli.cpp
  test_simulator.cpp
  test_paper.cpp
  test_process.cpp
  test_algorithms.cpp
  test_algorithms_smoothing.cpp
  test_lattice_posterior.cpp
  test_lattice_geometry.cpp
)
# common/src: the algorithms' private geometry header (test_lattice_geometry).
target_include_directories(unit_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support
                                              ${PROJECT_SOURCE_DIR}/common/src)
target_link_libraries(unit_tests PRIVATE landmarc_core GTest::gtest_main landmarc_warnings)
target_compile_definitions(unit_tests PRIVATE
  LANDMARC_CLI_PATH="$<TARGET_FILE:landmarc>"
  LANDMARC_DATASETS_DIR="${LANDMARC_DATASETS_DIR}")
add_dependencies(unit_tests landmarc)
gtest_discover_tests(unit_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 60)
target_compile_definitions(unit_tests PRIVATE LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites")
# The reproduction program itself, reduced to 12 one-hour groups.
add_test(NAME paper_reduced COMMAND landmarc --log-level warn paper --hours 12 --only fig5 --check)
set_tests_properties(paper_reduced PROPERTIES LABELS unit)
target_link_libraries(unit_tests PRIVATE landmarc_process)

# The location hub's core: zone checks, fence engine, the SQLite history store.
add_executable(hub_unit_tests hub/test_zones.cpp hub/test_fences.cpp hub/test_sqlite_store.cpp)
target_include_directories(hub_unit_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_link_libraries(hub_unit_tests PRIVATE landmarc_hub_core PkgConfig::SQLITE3 GTest::gtest_main
  landmarc_warnings)
gtest_discover_tests(hub_unit_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 30)
