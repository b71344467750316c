#!/usr/bin/env bash
# Installs every Debian package that LANDMARC's build, tests and run need.
# Idempotent: packages already present are left alone. Runs as root or via sudo.
set -euo pipefail

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build pkg-config git ccache
  # sanitizer and fuzzing builds: clang 16 with libFuzzer and the sanitizer
  # runtimes (clang 14 cannot compile the location hub's coroutines)
  clang-16 libclang-rt-16-dev
  # DDS: Fast DDS 2.9, its IDL generator (needs Java) and CLI tools
  libfastrtps-dev libfastcdr-dev fastddsgen fastdds-tools default-jre-headless
  # core libraries
  libeigen3-dev libprotobuf-dev protobuf-compiler libspdlog-dev libfmt-dev libcli11-dev
  nlohmann-json3-dev
  # the gateway's TLS ingest port
  libssl-dev
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev python3 python3-sklearn python3-numpy
  # the location hub: HTTP + WebSocket (Boost.Beast), and the WebSocket client of its tests
  libboost-dev python3-websockets
  # the exact-nearest-neighbour peer the locator benchmark is compared with,
  # and OpenBLAS, so that numpy, scikit-learn and FAISS run on an optimised
  # BLAS rather than the reference one (which made them 3-9x slower)
  python3-faiss libopenblas0-pthread
  # interoperability proof: an Eclipse Cyclone DDS subscriber and ddsperf
  cyclonedds-dev cyclonedds-tools
  # process tools used by the integration tests
  procps iproute2 netcat-openbsd
  # deployment: compose file validation, DDS Security PKI
  docker-compose python3-yaml openssl ca-certificates
  # containers: the engine and a local Debian base image (deploy/docker/prepare-engine.sh)
  docker.io debootstrap
  # observability: Prometheus metrics, HTTP server, dashboard tests in headless Chromium
  prometheus-cpp-dev libcpp-httplib-dev chromium fonts-dejavu-core
  # the gateway's MQTT source, and the broker its tests start
  libmosquitto-dev mosquitto
  # mosquitto_sub, the independent subscriber of the hub's MQTT output tests
  mosquitto-clients
  # the location hub's history: SQLite (embedded), PostgreSQL client, and the
  # PostgreSQL server its tests and benchmark start in a temporary folder
  libsqlite3-dev libpq-dev postgresql
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "install-deps: need root or sudo to install: ${missing[*]}" >&2; exit 1; }
  SUDO="sudo"
fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
