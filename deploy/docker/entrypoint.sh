#!/usr/bin/env bash
# Entry point of the LANDMARC image: the first argument picks what runs.
#   gateway | aggregator | locator | monitor | hub   a LANDMARC service (landmarc-<name>)
#   discovery                                  the Fast DDS discovery server (fast-discovery-server,
#                                              what `fastdds discovery` runs)
#   landmarc                                   the command-line tool
#   anything else                              run as given (e.g. bash)
# Services get --qos-profiles "$LANDMARC_QOS_PROFILES" unless the command line
# or FASTRTPS_DEFAULT_PROFILES_FILE already names a profiles file, and
# --id <service>-<hostname> unless the command line gives --id (replicas of
# a scaled compose service then differ: each container has its own hostname).
set -euo pipefail

BIN_DIR=${LANDMARC_BIN_DIR:-/usr/local/bin}

usage() {
  echo "usage: landmarc-entrypoint gateway|aggregator|locator|monitor|hub|discovery|landmarc [ARGS...]"
}

if [ $# -eq 0 ] || [ "$1" = "--help" ] || [ "$1" = "-h" ]; then
  usage
  exit 0
fi

service=$1
shift
case "$service" in
  gateway | aggregator | locator | monitor | hub)
    exe="$BIN_DIR/landmarc-$service"
    extra=()
    has_profiles=0
    has_id=0
    for a in "$@"; do
      case "$a" in
        --qos-profiles | --qos-profiles=*) has_profiles=1 ;;
        --id | --id=*) has_id=1 ;;
        --help | -h) has_id=1 ;;
      esac
    done
    if [ $has_id -eq 0 ]; then
      extra+=(--id "$service-${HOSTNAME:-$(hostname)}")
    fi
    if [ $has_profiles -eq 0 ] && [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ] &&
      [ -n "${LANDMARC_QOS_PROFILES:-}" ]; then
      extra+=(--qos-profiles "$LANDMARC_QOS_PROFILES")
    fi
    exec "$exe" "$@" "${extra[@]}"
    ;;
  discovery)
    exec fast-discovery-server "$@"
    ;;
  landmarc)
    exec "$BIN_DIR/landmarc" "$@"
    ;;
  *)
    exec "$service" "$@"
    ;;
esac
