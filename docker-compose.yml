# LANDMARC on one container network: a simulating gateway, the calibration
# aggregator, a primary and a hot-standby locator and the accuracy monitor
# with its dashboard on http://localhost:${LANDMARC_DASHBOARD_PORT:-8080}.
#
#   docker build -t landmarc:latest .
#   docker-compose up -d
#   docker-compose up -d --scale locator-standby=2        # more standbys
#   docker-compose --profile readers up -d --scale gateway-tcp=3   # TCP ingest gateways
#
# The demo runs the paper's power-level testbed on a SIMULATED clock 60 times
# faster than real time, with 240 s windows (one full 8-range scan of the RF
# Code readers), as `landmarc up` does: estimates of every tracking tag reach
# the dashboard within about 15 s of `up`. At 1x real time one scan takes
# 240 s and the first estimates four to eight minutes, so set
# LANDMARC_SPEED=1 only together with LANDMARC_UNHEALTHY_AFTER of at least two
# windows (600). For RSSI sites set LANDMARC_WINDOW (e.g. 15).
#
# Health means producing: each service's /healthz answers 503 once its output
# (detections, signal vectors, estimates) has not grown for
# LANDMARC_UNHEALTHY_AFTER seconds (default 60), not only when it is down.
#
# Every service talks UDP only (--transport udp: the UDP-only participant
# profile of deploy/qos/landmarc_qos.xml): shared memory does not cross
# containers. Discovery is SPDP multicast on the bridge network; for networks
# without multicast add deploy/compose/docker-compose.discovery.yml.
# See docs/deployment.md.
version: "3.8"

x-landmarc-service: &landmarc-service
  image: ${LANDMARC_IMAGE:-landmarc:latest}
  init: true
  restart: unless-stopped
  stop_grace_period: 10s
  networks: [landmarc]
  environment:
    LANDMARC_DOMAIN_ID: ${LANDMARC_DOMAIN_ID:-0}
    LANDMARC_HTTP_PORT: "8080"
  volumes:
    - ${LANDMARC_SITE:-./deploy/sites/paper-standard.json}:/etc/landmarc/site.json:ro
  healthcheck:
    test: ["CMD", "landmarc-healthcheck", "8080"]
    interval: 10s
    timeout: 5s
    retries: 3
    start_period: 20s

services:
  gateway:
    <<: *landmarc-service
    command:
      - gateway
      - --source=sim
      - --speed=${LANDMARC_SPEED:-60}
      - --site=/etc/landmarc/site.json
      - --transport=udp
      - --id=gateway-sim
      - --http-host=0.0.0.0
      - --http-port=8080
      - --unhealthy-after=${LANDMARC_UNHEALTHY_AFTER:-60}

  # Gateways for real readers (TCP text line protocol on 7000). Scaled
  # replicas take their instance id from the container's hostname.
  gateway-tcp:
    <<: *landmarc-service
    profiles: [readers]
    command:
      - gateway
      - --source=tcp
      - --listen=0.0.0.0:7000
      - --site=/etc/landmarc/site.json
      - --transport=udp
      - --http-host=0.0.0.0
      - --http-port=8080
    ports:
      - "7000"

  aggregator:
    <<: *landmarc-service
    command:
      - aggregator
      - --site=/etc/landmarc/site.json
      - --window=${LANDMARC_WINDOW:-240}
      - --transport=udp
      - --id=aggregator
      - --http-host=0.0.0.0
      - --http-port=8080
      - --unhealthy-after=${LANDMARC_UNHEALTHY_AFTER:-60}

  # Exclusive ownership of landmarc/locations: the strongest live writer owns
  # each tag; the standby takes over when the primary stops, or 0.5 s (its
  # participant lease) after it crashed.
  locator-primary:
    <<: *landmarc-service
    command:
      - locator
      - --site=/etc/landmarc/site.json
      - --transport=udp
      - --id=locator-primary
      - --strength=10
      - --http-host=0.0.0.0
      - --http-port=8080
      - --unhealthy-after=${LANDMARC_UNHEALTHY_AFTER:-60}

  locator-standby:
    <<: *landmarc-service
    command:
      - locator
      - --site=/etc/landmarc/site.json
      - --transport=udp
      - --strength=5
      - --http-host=0.0.0.0
      - --http-port=8080
      - --unhealthy-after=${LANDMARC_UNHEALTHY_AFTER:-60}

  monitor:
    <<: *landmarc-service
    command:
      - monitor
      - --site=/etc/landmarc/site.json
      - --window=${LANDMARC_WINDOW:-240}
      - --transport=udp
      - --id=monitor
      - --http-host=0.0.0.0
      - --http-port=8080
      - --unhealthy-after=${LANDMARC_UNHEALTHY_AFTER:-60}
    ports:
      - "${LANDMARC_DASHBOARD_PORT:-8080}:8080"

  # The location hub (docs/hub.md): history, zones and fence events, the omlox
  # hub API v2 on http://localhost:${LANDMARC_HUB_PORT:-8081}/v2. History in the
  # hub-data volume. Writes (zones, fences) need a bearer token: mount a token
  # file and add --token-file=FILE (docs/hub.md); without one the API is
  # read-only.
  hub:
    <<: *landmarc-service
    command:
      - hub
      - --site=/etc/landmarc/site.json
      - --transport=udp
      - --id=hub
      - --http-host=0.0.0.0
      - --http-port=8081
      - --db=/var/lib/landmarc/hub/landmarc-hub.sqlite
      - --cors-origin=http://localhost:${LANDMARC_DASHBOARD_PORT:-8080}
      - --cors-origin=http://127.0.0.1:${LANDMARC_DASHBOARD_PORT:-8080}
    volumes:
      - ${LANDMARC_SITE:-./deploy/sites/paper-standard.json}:/etc/landmarc/site.json:ro
      - hub-data:/var/lib/landmarc/hub
    healthcheck:
      test: ["CMD", "landmarc-healthcheck", "8081"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 20s
    ports:
      - "${LANDMARC_HUB_PORT:-8081}:8081"

  # MQTT readers (profile mqtt): a mosquitto broker on 1883 for ESPresense
  # nodes and a gateway subscribed to their topics. Use with
  # LANDMARC_SITE=./deploy/sites/espresense-home.json (node names = reader ids).
  # Debian's mosquitto from the LANDMARC image, so no registry is needed.
  mosquitto:
    image: ${LANDMARC_IMAGE:-landmarc:latest}
    profiles: [mqtt]
    init: true
    restart: unless-stopped
    networks: [landmarc]
    command: [mosquitto, -c, /etc/landmarc/mosquitto.conf]
    volumes:
      - ./deploy/mosquitto/mosquitto.conf:/etc/landmarc/mosquitto.conf:ro
      - mosquitto-data:/var/lib/landmarc/mosquitto
    ports:
      - "${LANDMARC_MQTT_PORT:-1883}:1883"
    healthcheck:
      # Healthy while the broker accepts connections on 1883.
      test: ["CMD", "bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/1883"]
      interval: 10s
      timeout: 5s
      retries: 3

  gateway-mqtt:
    <<: *landmarc-service
    profiles: [mqtt]
    depends_on: [mosquitto]
    command:
      - gateway
      - --source=mqtt
      - --mqtt-url=mqtt://mosquitto:1883
      - --mqtt-subscribe=espresense/devices/#=espresense
      - --mqtt-client-id=landmarc-gateway-mqtt
      - --site=/etc/landmarc/site.json
      - --transport=udp
      - --id=gateway-mqtt
      - --http-host=0.0.0.0
      - --http-port=8080

networks:
  landmarc:
    driver: bridge

volumes:
  mosquitto-data:
  hub-data:
