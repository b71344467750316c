# libFuzzer targets (clang, -DLANDMARC_FUZZ=ON; ./deploy/test.sh --fuzz SECONDS).
# One file per target, fuzz_<name>.cpp defining LLVMFuzzerTestOneInput, seeds
# in corpus/<name>/, registered with landmarc_fuzz_target(<name> <libraries...>).
# Each target is a ctest test (label fuzz) that runs for LANDMARC_FUZZ_SECONDS
# from its committed seeds plus what earlier runs found (kept in the build
# tree); a crash, leak, sanitizer report or timeout fails it and leaves the
# input under <build>/tests/fuzz/artifacts/. Every such input becomes a
# regression test in tests/unit.
set(LANDMARC_FUZZ_SECONDS 60 CACHE STRING "Seconds each fuzz target runs under ctest -L fuzz")

add_custom_target(fuzz_targets)
function(landmarc_fuzz_target name)
  add_executable(fuzz_${name} fuzz_${name}.cpp)
  add_dependencies(fuzz_targets fuzz_${name})
  target_link_libraries(fuzz_${name} PRIVATE ${ARGN} landmarc_warnings)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  set(found ${CMAKE_CURRENT_BINARY_DIR}/corpus/${name})
  set(artifacts ${CMAKE_CURRENT_BINARY_DIR}/artifacts)
  file(MAKE_DIRECTORY ${found} ${artifacts})
  # New inputs go to the first folder only: the committed seeds stay as they are.
  add_test(NAME fuzz_${name}
    COMMAND fuzz_${name} -max_total_time=${LANDMARC_FUZZ_SECONDS} -timeout=10 -rss_limit_mb=2048
            -max_len=4096 -print_final_stats=1 -artifact_prefix=${artifacts}/${name}-
            ${found} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
  math(EXPR timeout "${LANDMARC_FUZZ_SECONDS} + 120")
  set_tests_properties(fuzz_${name} PROPERTIES LABELS fuzz TIMEOUT ${timeout})
endfunction()

# The gateway's decoders alone (no sockets, no DDS), compiled from its source.
add_library(landmarc_fuzz_gateway_ingest STATIC
  ${PROJECT_SOURCE_DIR}/services/reader_gateway/src/ingest.cpp)
target_include_directories(landmarc_fuzz_gateway_ingest PUBLIC
  ${PROJECT_SOURCE_DIR}/services/reader_gateway/include)
target_link_libraries(landmarc_fuzz_gateway_ingest PUBLIC landmarc_core landmarc_proto)

landmarc_fuzz_target(site landmarc_core)
landmarc_fuzz_target(readings_csv landmarc_core)
landmarc_fuzz_target(tcp_line landmarc_fuzz_gateway_ingest)
landmarc_fuzz_target(protobuf_frame landmarc_fuzz_gateway_ingest)
landmarc_fuzz_target(payloads landmarc_reader_gateway)
landmarc_fuzz_target(hub_api landmarc_location_hub)
