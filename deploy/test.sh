#!/usr/bin/env bash
# The README's second command: install what is missing, build, run every test.
# Extra arguments go to ctest (e.g. -L unit).
#
#   ./deploy/test.sh --sanitize address [ctest args]  ASan + UBSan build in build-asan
#   ./deploy/test.sh --sanitize thread  [ctest args]  TSan build in build-tsan
#   ./deploy/test.sh --fuzz SECONDS     [ctest args]  every libFuzzer target for SECONDS (build-fuzz)
#
# The sanitizer builds run the unit and integration tests (the thread build
# those of the services); any sanitizer report fails the test it happens in
# (the services' reports are in their logs). Without arguments every test
# runs but the chaos test (./deploy/test.sh -L chaos).
set -euo pipefail
cd "$(dirname "$0")/.."
./deploy/install-deps.sh

jobs=$(nproc)
case "${1:-}" in
  --sanitize)
    kind=${2:-}
    case "$kind" in
      address) dir=${BUILD_DIR:-build-asan} ;;
      thread) dir=${BUILD_DIR:-build-tsan} ;;
      *) echo "test.sh: --sanitize takes address or thread, got '${kind}'" >&2; exit 2 ;;
    esac
    shift 2
    # clang when installed: GCC 12 accepts -fsanitize=float-cast-overflow but
    # misses the double -> int64 casts that matter here ((int64)floor(x)).
    compilers=()
    if command -v clang++ >/dev/null; then
      compilers=(-DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++)
    fi
    cmake -S . -B "$dir" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DLANDMARC_SANITIZE="$kind" \
      "${compilers[@]}"
    # Only what the tests need. The thread build covers the services and
    # their integration tests (the threads are theirs), the address build
    # every unit and integration test; tests of targets left out register
    # as *_NOT_BUILT and are excluded below.
    if [ "$kind" = thread ]; then
      targets=(landmarc landmarc-gateway landmarc-aggregator landmarc-locator landmarc-monitor
               location_recorder calibration_checker services_unit_tests
               services_integration_tests services_tcp_tests services_swap_tests
               services_restart_tests landmarc_up_tests gateway_restart_tests)
    else
      targets=(unit_and_integration_tests)
    fi
    cmake --build "$dir" -j"$jobs" --target "${targets[@]}"
    # Reports name the source line; leaks and UB abort the program.
    export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=0:strict_string_checks=1}
    export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
    export TSAN_OPTIONS=${TSAN_OPTIONS:-halt_on_error=0:second_deadlock_stack=1}
    ctest --test-dir "$dir" --output-on-failure --timeout 900 -j"$jobs" -L 'unit|integration' \
      -E '_NOT_BUILT$' "$@"
    ;;
  --fuzz)
    seconds=${2:-}
    if ! [[ "$seconds" =~ ^[1-9][0-9]*$ ]]; then
      echo "test.sh: --fuzz takes a whole number of seconds per target, got '${seconds}'" >&2
      exit 2
    fi
    shift 2
    dir=${BUILD_DIR:-build-fuzz}
    cmake -S . -B "$dir" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
      -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
      -DLANDMARC_FUZZ=ON -DLANDMARC_FUZZ_SECONDS="$seconds"
    cmake --build "$dir" -j"$jobs" --target fuzz_targets
    ctest --test-dir "$dir" --output-on-failure -j"$jobs" -L fuzz "$@"
    ;;
  *)
    ./deploy/build.sh
    # The chaos test (label chaos, about 90 s of faults) runs when asked
    # for: ./deploy/test.sh -L chaos.
    exclude=(-LE chaos)
    for arg in "$@"; do
      case "$arg" in *chaos*) exclude=() ;; esac
    done
    ctest --test-dir "${BUILD_DIR:-build}" --output-on-failure --timeout 600 -j"$jobs" \
      "${exclude[@]}" "$@"
    ;;
esac
