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

# Accuracy bounds on a simulated walk (README, "Accuracy against exact
# LANDMARC"); the smoke run takes two minutes of site time and checks the
# bound's premise (exit 1 if the grid simulation's map is not the walk's).
add_test(NAME bench_walk_bounds_smoke
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/walk_bounds.py
    --landmarc $<TARGET_FILE:landmarc> --site ${PROJECT_SOURCE_DIR}/deploy/sites/paper-walk-rssi.json
    --seed 1 --duration 120)
set_tests_properties(bench_walk_bounds_smoke PROPERTIES LABELS bench)
# Its refusals: a power-level site, a baseline other than landmarc.
add_test(NAME bench_walk_bounds_refuses_power_levels
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/walk_bounds.py
    --landmarc $<TARGET_FILE:landmarc> --site ${PROJECT_SOURCE_DIR}/deploy/sites/paper-standard.json)
add_test(NAME bench_walk_bounds_refuses_another_baseline
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/walk_bounds.py
    --landmarc $<TARGET_FILE:landmarc> --site ${PROJECT_SOURCE_DIR}/deploy/sites/paper-walk-rssi.json
    --duration 10 --algorithms vire,landmarc)
set_tests_properties(bench_walk_bounds_refuses_power_levels PROPERTIES LABELS bench
  PASS_REGULAR_EXPRESSION "paper-standard.json: signal must be RSSI_DBM")
set_tests_properties(bench_walk_bounds_refuses_another_baseline PROPERTIES LABELS bench
  PASS_REGULAR_EXPRESSION "--algorithms must start with landmarc")

# What choosing on the truth would give on the Spachos sets (README,
# "Accuracy against exact LANDMARC"): the full run is the smoke run.
add_test(NAME bench_spachos_bounds
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/spachos_bounds.py
    --landmarc $<TARGET_FILE:landmarc> --datasets ${LANDMARC_DATASETS_DIR})
set_tests_properties(bench_spachos_bounds PROPERTIES LABELS bench)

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

# The location hub's history stores (docs/hub.md): updates stored per second
# beside raw SQLite, track query p99, bytes per million updates.
add_executable(bench_hub_store bench_hub_store.cpp)
target_include_directories(bench_hub_store PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_link_libraries(bench_hub_store PRIVATE landmarc_hub_core PkgConfig::SQLITE3 CLI11::CLI11 fmt::fmt
  landmarc_warnings)
add_test(NAME bench_hub_store_smoke
  COMMAND bench_hub_store --tags 2000 --updates 20000 --queries 50 --start-postgres)
set_tests_properties(bench_hub_store_smoke PROPERTIES LABELS bench TIMEOUT 120)

# Live ingest: mosquitto's own QoS 1 delivery rate beside MQTT and HTTP
# through the gateway into DDS, in one run (README: Readers over MQTT and HTTP).
find_package(PkgConfig REQUIRED)
pkg_check_modules(MOSQUITTO REQUIRED IMPORTED_TARGET libmosquitto)
add_executable(bench_ingest_mqtt bench_ingest_mqtt.cpp)
target_link_libraries(bench_ingest_mqtt PRIVATE
  landmarc_dds landmarc_process PkgConfig::MOSQUITTO PkgConfig::HTTPLIB fmt::fmt landmarc_warnings)
target_compile_definitions(bench_ingest_mqtt PRIVATE
  LANDMARC_SERVICE_DIR="${LANDMARC_SERVICE_BIN_DIR}"
  LANDMARC_FIXTURES="${PROJECT_SOURCE_DIR}/tests/fixtures"
  LANDMARC_QOS_FILE="${PROJECT_SOURCE_DIR}/deploy/qos/landmarc_qos.xml")
add_dependencies(bench_ingest_mqtt landmarc-gateway)
add_test(NAME bench_ingest_mqtt_smoke
  COMMAND bench_ingest_mqtt --messages 50 --batch 10 --repeats 1)
set_tests_properties(bench_ingest_mqtt_smoke PROPERTIES LABELS bench TIMEOUT 120)

# One write on landmarc/locations against the number of writers the tags
# are split over (README, Performance). Domain 230: above the 20-219 that
# tests claim (tests/support/own_domain.hpp), its topics its own.
add_executable(bench_locations_writers bench_locations_writers.cpp)
target_link_libraries(bench_locations_writers PRIVATE landmarc_dds landmarc_warnings)
add_test(NAME bench_locations_writers_smoke
  COMMAND bench_locations_writers 230 2000 2 2 udp 1 4)
set_tests_properties(bench_locations_writers_smoke PROPERTIES LABELS bench TIMEOUT 120
  ENVIRONMENT "FASTRTPS_DEFAULT_PROFILES_FILE=${PROJECT_SOURCE_DIR}/deploy/qos/landmarc_qos.xml")

# The running hub fed the warehouse stream over DDS (docs/hub.md): updates
# stored per second, read from its /metrics.
add_executable(hub_stream_publisher hub_stream_publisher.cpp)
target_link_libraries(hub_stream_publisher PRIVATE landmarc_dds landmarc_warnings)
add_test(NAME bench_hub_throughput_smoke
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/hub_throughput.py
          --hub $<TARGET_FILE:landmarc-hub> --publisher $<TARGET_FILE:hub_stream_publisher>
          --qos ${PROJECT_SOURCE_DIR}/deploy/qos/landmarc_qos.xml
          --site ${PROJECT_SOURCE_DIR}/deploy/sites/warehouse.json
          --tags 2000 --updates 5000 --rates 5000 --domain 78)
set_tests_properties(bench_hub_throughput_smoke PROPERTIES LABELS bench TIMEOUT 120)
