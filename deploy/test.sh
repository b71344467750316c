#!/usr/bin/env bash
# The README's second command: install what is missing, build, run every test.
# Extra arguments go to ctest (e.g. -L unit).
#
#   ./deploy/test.sh --sanitize address [ctest args]  ASan + UBSan build in build-asan
#   ./deploy/test.sh --sanitize thread  [ctest args]  TSan build in build-tsan
#   ./deploy/test.sh --fuzz SECONDS     [ctest args]  every libFuzzer target for SECONDS
#
# The sanitizer builds run the unit and integration tests (the thread build
# those of the services); any sanitizer report fails the test it happens in
# (the services' reports are in their logs). With clang the address build is
# also the fuzzing build (coverage for libFuzzer in every library), so
# --fuzz after --sanitize address compiles only the fuzz drivers. Without
# arguments every test runs but the chaos test (./deploy/test.sh -L chaos)
# and the image built from source (./deploy/test.sh -L image-source).
set -euo pipefail
cd "$(dirname "$0")/.."
./deploy/install-deps.sh

jobs=$(nproc)
# clang 16 (Debian 12's clang-16): clang 14 cannot compile the location hub's
# coroutines (services/CMakeLists.txt).
have_clang=0
clang_c=clang-16 clang_cxx=clang++-16
command -v "$clang_cxx" >/dev/null && have_clang=1

# configure_sanitized DIR address|thread [cmake args]: clang when installed
# (GCC 12 accepts -fsanitize=float-cast-overflow but misses the double ->
# int64 casts that matter here, (int64)floor(x)); line tables only, enough
# for reports that name the source line at a fraction of full debug
# information's compile and link time. -O0 but for the locating core (-O1):
# the services, tools and tests are I/O and templates (the hub's HTTP server
# alone took 199 s at -O1 under ASan, 63 s at -O0), the core is where the
# tests spend their CPU.
configure_sanitized() {
  local dir=$1 kind=$2
  shift 2
  local args=(-DCMAKE_BUILD_TYPE=RelWithDebInfo -DLANDMARC_SANITIZE="$kind")
  if [ "$have_clang" = 1 ]; then
    args+=(-DCMAKE_C_COMPILER="$clang_c" -DCMAKE_CXX_COMPILER="$clang_cxx"
           "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O0 -gline-tables-only" -DLANDMARC_CORE_OPTIMIZE=-O1)
    [ "$kind" = address ] && args+=(-DLANDMARC_FUZZ=ON)
  else
    args+=("-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1")
  fi
  cmake -S . -B "$dir" -G Ninja "${args[@]}" "$@"
}
case "${1:-}" in
  --sanitize)
    kind=${2:-}
    case "$kind" in
      address) dir=${BUILD_DIR:-build-asan} ;;
      thread) dir=${BUILD_DIR:-build-tsan} ;;
      *) echo "test.sh: --sanitize takes address or thread, got '${kind}'" >&2; exit 2 ;;
    esac
    shift 2
    configure_sanitized "$dir" "$kind"
    # Only what the tests need. The thread build covers the services and
    # their integration tests (the threads are theirs), the address build
    # every unit and integration test; tests of targets left out register
    # as *_NOT_BUILT and are excluded below.
    if [ "$kind" = thread ]; then
      targets=(landmarc landmarc-gateway landmarc-aggregator landmarc-locator landmarc-monitor
               landmarc-hub location_recorder calibration_checker hub_fix_publisher
               services_unit_tests services_integration_tests services_tcp_tests
               services_tcp_access_tests services_swap_tests services_restart_tests
               landmarc_up_tests gateway_restart_tests services_mqtt_tests
               services_http_source_tests hub_service_unit_tests)
    else
      targets=(unit_and_integration_tests)
      [ "$have_clang" = 1 ] && targets+=(fuzz_targets)
    fi
    cmake --build "$dir" -j"$jobs" --target "${targets[@]}"
    # Reports name the source line; leaks and UB abort the program.
    # new_delete_type_mismatch=0: Fast DDS 2.9 (Debian's libfastrtps, not
    # ours) deletes its statistics writers through a base of another size
    # in every participant's delete_contained_entities(); ASan's
    # suppression files cannot name this check, so it is off.
    # Every report of every process (the services a test starts as well as
    # the test itself) goes to a file in $reports, and the run fails on any
    # of ours, whether or not the test looked at the service's exit status
    # (deploy/check-sanitizer-reports.py: TSan's reports wholly inside Fast
    # DDS's or glibc's uninstrumented code are listed and set aside). TSan's own exit code
    # is off (exitcode=0) so that those do not fail the tests themselves.
    reports="$(cd "$dir" && pwd)/sanitizer-reports"
    rm -rf "$reports"
    mkdir -p "$reports"
    log="log_path=$reports/report:log_exe_name=1"
    export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=0:strict_string_checks=1:new_delete_type_mismatch=0}:$log
    export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}:$log
    export TSAN_OPTIONS=${TSAN_OPTIONS:-halt_on_error=0:exitcode=0:second_deadlock_stack=1}:$log
    status=0
    ctest --test-dir "$dir" --output-on-failure --timeout 900 -j"$jobs" -L 'unit|integration' \
      -E '_NOT_BUILT$' "$@" || status=$?
    ./deploy/check-sanitizer-reports.py "$reports" || status=1
    exit "$status"
    ;;
  --fuzz)
    seconds=${2:-}
    if ! [[ "$seconds" =~ ^[1-9][0-9]*$ ]]; then
      echo "test.sh: --fuzz takes a whole number of seconds per target, got '${seconds}'" >&2
      exit 2
    fi
    shift 2
    [ "$have_clang" = 1 ] || { echo "test.sh: --fuzz needs clang 16 (libFuzzer); install clang-16 libclang-rt-16-dev" >&2; exit 2; }
    dir=${BUILD_DIR:-build-asan}
    configure_sanitized "$dir" address -DLANDMARC_FUZZ_SECONDS="$seconds"
    cmake --build "$dir" -j"$jobs" --target fuzz_targets
    ctest --test-dir "$dir" --output-on-failure -j"$jobs" -L fuzz "$@"
    ;;
  *)
    ./deploy/build.sh
    # The chaos test (label chaos, about 90 s of faults) and the image built
    # from source (label image-source) run when asked for.
    exclude=(-LE 'chaos|image-source')
    for arg in "$@"; do
      case "$arg" in *chaos* | *image-source*) exclude=() ;; esac
    done
    ctest --test-dir "${BUILD_DIR:-build}" --output-on-failure --timeout 600 -j"$jobs" \
      "${exclude[@]}" "$@"
    ;;
esac
