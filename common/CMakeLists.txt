# Domain core: site model, CSV I/O, signal vectors, the locator, evaluation.
# No DDS in here, so it is usable and testable on its own.
add_library(landmarc_core STATIC
  src/site.cpp
  src/input_limits.cpp
  src/line_reader.cpp
  src/huge_pages.cpp
  src/worker_pool.cpp
  src/tag_table.cpp
  src/csv.cpp
  src/output_file.cpp
  src/secret_file.cpp
  src/signals.cpp
  src/locator.cpp
  src/offline.cpp
  src/evaluation.cpp
  src/cdf_plot.cpp
  src/simulator.cpp
  src/simulator_experiments.cpp
  src/alarms.cpp
  src/algorithms/registry.cpp
  src/algorithms/landmarc.cpp
  src/algorithms/leave_one_out.cpp
  src/algorithms/offline_locate.cpp
  src/algorithms/virtual_references.cpp
  src/algorithms/lattice_geometry.cpp
  src/algorithms/lattice_posterior.cpp
  src/algorithms/tracking_filter.cpp
  src/algorithms/signal_smoothing.cpp
  src/algorithms/offline_smoother.cpp
  src/algorithms/transmit_offset.cpp
)
target_include_directories(landmarc_core PUBLIC include)
find_package(nlohmann_json 3 REQUIRED)
target_link_libraries(landmarc_core
  PUBLIC landmarc_proto Eigen3::Eigen spdlog::spdlog
  PRIVATE landmarc_warnings nlohmann_json::nlohmann_json)
set_target_properties(landmarc_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
# The sanitizer builds compile at -O0 (deploy/test.sh: half the compile time
# of -O1, every check kept) but the locating core, where the tests spend
# their CPU, at what this names (-O1 there).
set(LANDMARC_CORE_OPTIMIZE "" CACHE STRING "Extra optimisation flags for landmarc_core alone")
if(LANDMARC_CORE_OPTIMIZE)
  separate_arguments(_landmarc_core_opt UNIX_COMMAND "${LANDMARC_CORE_OPTIMIZE}")
  target_compile_options(landmarc_core PRIVATE ${_landmarc_core_opt})
endif()

# Child processes (spawn, wait, signal, log capture) for the programs and
# tests that start others.
add_library(landmarc_process STATIC src/process.cpp)
target_include_directories(landmarc_process PUBLIC include)
target_link_libraries(landmarc_process PUBLIC fmt::fmt PRIVATE landmarc_warnings)
