# One image for every LANDMARC service. The first argument picks the service:
#   gateway | aggregator | locator | monitor | hub | discovery | landmarc | <any command>
# Build:  docker build -t landmarc:latest .
# Run:    docker run --rm landmarc:latest gateway --help
ARG DEBIAN_IMAGE=debian:bookworm

# --- runtime stage: shared libraries, scripts and configuration, no binaries --
# First in the file so that `docker build --target runtime` stops here; the
# container tests put the host build's binaries on top of it instead of
# compiling everything a second time (tests/deploy/test_containers.py image).
FROM ${DEBIAN_IMAGE}-slim AS runtime
ARG DEBIAN_FRONTEND=noninteractive
# fastdds-tools: the Fast DDS discovery server for networks without multicast.
# openssl: DDS Security (libssl3) and the PKI script in deploy/security.
# mosquitto: the broker of the compose file's mqtt profile, so that profile
# needs no image from a registry.
RUN apt-get update -q \
 && apt-get install -y -q --no-install-recommends \
      libfastrtps2.9 libfastcdr1 libprotobuf32 libspdlog1.10 libfmt9 libssl3 \
      libprometheus-cpp-core1.0 libprometheus-cpp-pull1.0 libcpp-httplib0.11 libmosquitto1 \
      libsqlite3-0 libpq5 \
      mosquitto \
      fastdds-tools openssl ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --system --gid 10001 landmarc \
 && useradd --system --uid 10001 --gid landmarc --home-dir /var/lib/landmarc \
      --create-home --shell /usr/sbin/nologin landmarc \
 && install -d -o landmarc -g landmarc /var/lib/landmarc/mosquitto /var/lib/landmarc/hub
COPY deploy/docker/entrypoint.sh /usr/local/bin/landmarc-entrypoint
COPY deploy/docker/healthcheck.sh /usr/local/bin/landmarc-healthcheck
COPY deploy/qos/ /etc/landmarc/qos/
COPY deploy/sites/ /etc/landmarc/sites/
# The services' compiled-in default QoS path points into the build tree,
# which is not in this image: name the installed copy instead.
ENV LANDMARC_QOS_PROFILES=/etc/landmarc/qos/landmarc_qos.xml \
    LANDMARC_DOMAIN_ID=0
USER landmarc:landmarc
WORKDIR /var/lib/landmarc
ENTRYPOINT ["/usr/local/bin/landmarc-entrypoint"]
CMD ["--help"]

# --- build stage: compilers and -dev packages ---------------------------------
FROM ${DEBIAN_IMAGE} AS build
ARG DEBIAN_FRONTEND=noninteractive
RUN apt-get update -q \
 && apt-get install -y -q --no-install-recommends \
      build-essential cmake ninja-build pkg-config ca-certificates \
      libfastrtps-dev libfastcdr-dev fastddsgen default-jre-headless \
      libeigen3-dev libprotobuf-dev protobuf-compiler libspdlog-dev libfmt-dev \
      libcli11-dev nlohmann-json3-dev libssl-dev prometheus-cpp-dev libcpp-httplib-dev \
      libmosquitto-dev libsqlite3-dev libpq-dev libboost-dev \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . /src
# Portable binaries (no -march=native: the image may run on another processor),
# no tests in the image.
RUN cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DLANDMARC_NATIVE=OFF -DLANDMARC_BUILD_TESTS=OFF \
 && cmake --build /build -j"$(nproc)" \
 && mkdir -p /out/bin \
 && cp /build/bin/landmarc-* /out/bin/ \
 && find /build -maxdepth 3 -type f -name landmarc -perm -u+x -exec cp {} /out/bin/ \; \
 && strip /out/bin/*

# --- the image: the runtime stage plus the binaries built above ---------------
FROM runtime AS image
COPY --from=build /out/bin/ /usr/local/bin/
