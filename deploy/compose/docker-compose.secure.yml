# DDS Security variant: every service authenticates with its own
# certificate, may publish only its own topics (deploy/security/
# permissions.xml.in) and everything on the wire is encrypted. Make the PKI
# first, with the identity keys owned by the image's user (uid 10001):
#
#   deploy/security/make-pki.sh --owner 10001
#   docker-compose -f docker-compose.yml -f deploy/compose/docker-compose.secure.yml up -d
#
# Each container gets the two CA certificates, the signed governance and
# permissions, its own certificate and key and its derived profiles file
# (FASTRTPS_DEFAULT_PROFILES_FILE), nothing else: the CA keys in
# deploy/security/out/private are never mounted. Paths resolve against the
# main file's directory. See docs/deployment.md.
version: "3.8"

services:
  gateway:
    environment:
      FASTRTPS_DEFAULT_PROFILES_FILE: /etc/landmarc/security/profile.xml
    volumes:
      - ./deploy/security/out/container-profiles/gateway.xml:/etc/landmarc/security/profile.xml:ro
      - ./deploy/security/out/identity_ca.cert.pem:/etc/landmarc/security/identity_ca.cert.pem:ro
      - ./deploy/security/out/permissions_ca.cert.pem:/etc/landmarc/security/permissions_ca.cert.pem:ro
      - ./deploy/security/out/governance.smime:/etc/landmarc/security/governance.smime:ro
      - ./deploy/security/out/permissions.smime:/etc/landmarc/security/permissions.smime:ro
      - ./deploy/security/out/gateway.cert.pem:/etc/landmarc/security/gateway.cert.pem:ro
      - ./deploy/security/out/gateway.key.pem:/etc/landmarc/security/gateway.key.pem:ro
  gateway-tcp:
    environment:
      FASTRTPS_DEFAULT_PROFILES_FILE: /etc/landmarc/security/profile.xml
    volumes:
      - ./deploy/security/out/container-profiles/gateway.xml:/etc/landmarc/security/profile.xml:ro
      - ./deploy/security/out/identity_ca.cert.pem:/etc/landmarc/security/identity_ca.cert.pem:ro
      - ./deploy/security/out/permissions_ca.cert.pem:/etc/landmarc/security/permissions_ca.cert.pem:ro
      - ./deploy/security/out/governance.smime:/etc/landmarc/security/governance.smime:ro
      - ./deploy/security/out/permissions.smime:/etc/landmarc/security/permissions.smime:ro
      - ./deploy/security/out/gateway.cert.pem:/etc/landmarc/security/gateway.cert.pem:ro
      - ./deploy/security/out/gateway.key.pem:/etc/landmarc/security/gateway.key.pem:ro
  aggregator:
    environment:
      FASTRTPS_DEFAULT_PROFILES_FILE: /etc/landmarc/security/profile.xml
    volumes:
      - ./deploy/security/out/container-profiles/aggregator.xml:/etc/landmarc/security/profile.xml:ro
      - ./deploy/security/out/identity_ca.cert.pem:/etc/landmarc/security/identity_ca.cert.pem:ro
      - ./deploy/security/out/permissions_ca.cert.pem:/etc/landmarc/security/permissions_ca.cert.pem:ro
      - ./deploy/security/out/governance.smime:/etc/landmarc/security/governance.smime:ro
      - ./deploy/security/out/permissions.smime:/etc/landmarc/security/permissions.smime:ro
      - ./deploy/security/out/aggregator.cert.pem:/etc/landmarc/security/aggregator.cert.pem:ro
      - ./deploy/security/out/aggregator.key.pem:/etc/landmarc/security/aggregator.key.pem:ro
  locator-primary:
    environment:
      FASTRTPS_DEFAULT_PROFILES_FILE: /etc/landmarc/security/profile.xml
    volumes:
      - ./deploy/security/out/container-profiles/locator.xml:/etc/landmarc/security/profile.xml:ro
      - ./deploy/security/out/identity_ca.cert.pem:/etc/landmarc/security/identity_ca.cert.pem:ro
      - ./deploy/security/out/permissions_ca.cert.pem:/etc/landmarc/security/permissions_ca.cert.pem:ro
      - ./deploy/security/out/governance.smime:/etc/landmarc/security/governance.smime:ro
      - ./deploy/security/out/permissions.smime:/etc/landmarc/security/permissions.smime:ro
      - ./deploy/security/out/locator.cert.pem:/etc/landmarc/security/locator.cert.pem:ro
      - ./deploy/security/out/locator.key.pem:/etc/landmarc/security/locator.key.pem:ro
  locator-standby:
    environment:
      FASTRTPS_DEFAULT_PROFILES_FILE: /etc/landmarc/security/profile.xml
    volumes:
      - ./deploy/security/out/container-profiles/locator.xml:/etc/landmarc/security/profile.xml:ro
      - ./deploy/security/out/identity_ca.cert.pem:/etc/landmarc/security/identity_ca.cert.pem:ro
      - ./deploy/security/out/permissions_ca.cert.pem:/etc/landmarc/security/permissions_ca.cert.pem:ro
      - ./deploy/security/out/governance.smime:/etc/landmarc/security/governance.smime:ro
      - ./deploy/security/out/permissions.smime:/etc/landmarc/security/permissions.smime:ro
      - ./deploy/security/out/locator.cert.pem:/etc/landmarc/security/locator.cert.pem:ro
      - ./deploy/security/out/locator.key.pem:/etc/landmarc/security/locator.key.pem:ro
  monitor:
    environment:
      FASTRTPS_DEFAULT_PROFILES_FILE: /etc/landmarc/security/profile.xml
    volumes:
      - ./deploy/security/out/container-profiles/monitor.xml:/etc/landmarc/security/profile.xml:ro
      - ./deploy/security/out/identity_ca.cert.pem:/etc/landmarc/security/identity_ca.cert.pem:ro
      - ./deploy/security/out/permissions_ca.cert.pem:/etc/landmarc/security/permissions_ca.cert.pem:ro
      - ./deploy/security/out/governance.smime:/etc/landmarc/security/governance.smime:ro
      - ./deploy/security/out/permissions.smime:/etc/landmarc/security/permissions.smime:ro
      - ./deploy/security/out/monitor.cert.pem:/etc/landmarc/security/monitor.cert.pem:ro
      - ./deploy/security/out/monitor.key.pem:/etc/landmarc/security/monitor.key.pem:ro

  hub:
    environment:
      FASTRTPS_DEFAULT_PROFILES_FILE: /etc/landmarc/security/profile.xml
    volumes:
      - ./deploy/security/out/container-profiles/hub.xml:/etc/landmarc/security/profile.xml:ro
      - ./deploy/security/out/identity_ca.cert.pem:/etc/landmarc/security/identity_ca.cert.pem:ro
      - ./deploy/security/out/permissions_ca.cert.pem:/etc/landmarc/security/permissions_ca.cert.pem:ro
      - ./deploy/security/out/governance.smime:/etc/landmarc/security/governance.smime:ro
      - ./deploy/security/out/permissions.smime:/etc/landmarc/security/permissions.smime:ro
      - ./deploy/security/out/hub.cert.pem:/etc/landmarc/security/hub.cert.pem:ro
      - ./deploy/security/out/hub.key.pem:/etc/landmarc/security/hub.key.pem:ro
