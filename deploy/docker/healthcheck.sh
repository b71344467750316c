#!/usr/bin/env bash
# Container health check: exit 0 when GET /healthz on this container answers
# 200, else 1. Needs only bash (its /dev/tcp), so the runtime image carries
# no HTTP client.  Usage: landmarc-healthcheck [PORT] [HOST]
set -uo pipefail
port=${1:-${LANDMARC_HTTP_PORT:-8080}}
host=${2:-127.0.0.1}
exec 3<>"/dev/tcp/$host/$port" || exit 1
printf 'GET /healthz HTTP/1.0\r\nHost: %s\r\nConnection: close\r\n\r\n' "$host" >&3
status_line=""
IFS= read -r -t 5 status_line <&3 || true
exec 3<&- 3>&-
case "$status_line" in
  "HTTP/1."[01]" 200"*) exit 0 ;;
  *) echo "healthz: ${status_line:-no answer}" >&2; exit 1 ;;
esac
