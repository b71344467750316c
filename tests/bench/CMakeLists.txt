# Benchmarks: built with the tests, run by hand (see README "Performance").
find_package(benchmark REQUIRED)

add_executable(bench_locator bench_locator.cpp)
target_link_libraries(bench_locator PRIVATE landmarc_core benchmark::benchmark landmarc_warnings)

# Smoke runs so the benchmarks cannot rot; the figures come from full runs.
add_test(NAME bench_locator_smoke
  COMMAND bench_locator --benchmark_min_time=0.01 --benchmark_filter=Paper)
add_test(NAME bench_locator_vs_sklearn
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/compare_sklearn.py $<TARGET_FILE:bench_locator>)
set_tests_properties(bench_locator_smoke bench_locator_vs_sklearn PROPERTIES LABELS bench)

# Simulator throughput (prints its figures; see docs/simulator.md).
add_executable(bench_simulate bench_simulate.cpp)
target_link_libraries(bench_simulate PRIVATE landmarc_core landmarc_warnings)
target_compile_definitions(bench_simulate PRIVATE
  LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites")

# Link setup of a big site, screened against the exact reference (same
# links and readings or exit 1); the smoke run takes a small site.
add_executable(bench_link_setup bench_link_setup.cpp)
target_link_libraries(bench_link_setup PRIVATE landmarc_core landmarc_warnings)
target_compile_definitions(bench_link_setup PRIVATE
  LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites")
add_test(NAME bench_link_setup_smoke
  COMMAND bench_link_setup ${PROJECT_SOURCE_DIR}/deploy/sites/paper-standard-rssi.json 600)
set_tests_properties(bench_link_setup_smoke PROPERTIES LABELS bench)

# The end-to-end throughput script on a small replay: every detection
# accounted for through one and two locator shards (exit 1 on any loss).
add_test(NAME bench_pipeline_throughput_smoke
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/pipeline_throughput.py
    --build ${PROJECT_BINARY_DIR} --site ${PROJECT_SOURCE_DIR}/deploy/sites/paper-standard-rssi.json
    --simulate 3600 --window 15 --shards 1,2 --ddsperf-seconds 3)
set_tests_properties(bench_pipeline_throughput_smoke PROPERTIES LABELS bench TIMEOUT 300)

# Readings CSV parser (rows/s, one core) and site loader (100,000 tags); it
# also exports the locate workload compare_sklearn.py --workload uses.
add_executable(bench_ingest bench_ingest.cpp)
target_link_libraries(bench_ingest PRIVATE landmarc_core landmarc_warnings)
target_compile_definitions(bench_ingest PRIVATE
  LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites")
add_test(NAME bench_ingest_smoke COMMAND bench_ingest --repeats 1)
set_tests_properties(bench_ingest_smoke PROPERTIES LABELS bench)

# Estimates/s of the locator algorithms on the warehouse site (README: Algorithms).
add_executable(bench_algorithms bench_algorithms.cpp)
target_link_libraries(bench_algorithms PRIVATE landmarc_core landmarc_warnings)
target_compile_definitions(bench_algorithms PRIVATE
  LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites")
