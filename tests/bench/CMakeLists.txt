# Benchmarks: built with the tests, run by hand (see README "Performance").
find_package(benchmark REQUIRED)

add_executable(bench_locator bench_locator.cpp)
target_link_libraries(bench_locator PRIVATE landmarc_core benchmark::benchmark landmarc_warnings)
