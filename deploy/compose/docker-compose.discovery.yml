# Discovery-server variant, for container networks (or hosts) without
# multicast: a Fast DDS discovery server (fastdds discovery, from
# fastdds-tools, in the same image) and every service a client of it through
# ROS_DISCOVERY_SERVER. Use it on top of the main file:
#
#   docker-compose -f docker-compose.yml -f deploy/compose/docker-compose.discovery.yml up -d
#
# Paths and names resolve against the main file's directory (the project
# directory). See docs/deployment.md.
version: "3.8"

x-discovery-client: &discovery-client
  environment:
    ROS_DISCOVERY_SERVER: ${LANDMARC_DISCOVERY_SERVER:-discovery:11811}
  depends_on: [discovery]

services:
  discovery:
    image: ${LANDMARC_IMAGE:-landmarc:latest}
    init: true
    restart: unless-stopped
    networks: [landmarc]
    command: [discovery, -i, "0", -l, 0.0.0.0, -p, "11811"]
    healthcheck:
      # The server answers no HTTP: healthy while its UDP port 11811 (hex 2E23)
      # is bound.
      test: ["CMD", "grep", "-qi", ":2E23 ", "/proc/net/udp"]
      interval: 10s
      timeout: 5s
      retries: 3

  gateway: *discovery-client
  gateway-tcp: *discovery-client
  aggregator: *discovery-client
  locator-primary: *discovery-client
  locator-standby: *discovery-client
  monitor: *discovery-client
  hub: *discovery-client
