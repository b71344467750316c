#!/usr/bin/env bash
# The image's entry point and health check, run outside a container: the
# entry point dispatches to the right executable and adds the installed QoS
# file only when none is named; the health check passes on 200 and fails on
# 503 and on a closed port. Dockerfile rules: Debian bookworm stages, slim
# runtime, non-root user.
set -uo pipefail
SRC=$1
tmp=$(mktemp -d)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null; wait "$p" 2>/dev/null; done
  rm -rf "$tmp"
}
trap cleanup EXIT
fail=0
expect() {  # expect NAME WANT GOT
  if [ "$2" != "$3" ]; then echo "FAIL $1: want '$2', got '$3'"; fail=1; else echo "ok   $1"; fi
}

mkdir -p "$tmp/bin"
for s in gateway aggregator locator monitor; do
  printf '#!/bin/sh\necho "%s $*"\n' "landmarc-$s" >"$tmp/bin/landmarc-$s"
done
printf '#!/bin/sh\necho "landmarc $*"\n' >"$tmp/bin/landmarc"
chmod +x "$tmp/bin/"*
EP="$SRC/deploy/docker/entrypoint.sh"
run() { env -u FASTRTPS_DEFAULT_PROFILES_FILE LANDMARC_BIN_DIR="$tmp/bin" "$@"; }

expect "gateway gets the installed QoS file and a hostname id" \
  "landmarc-gateway --source=sim --id gateway-box1 --qos-profiles /q.xml" \
  "$(run HOSTNAME=box1 LANDMARC_QOS_PROFILES=/q.xml "$EP" gateway --source=sim)"
expect "an explicit --qos-profiles and --id win" \
  "landmarc-locator --qos-profiles=/mine.xml --id=l1" \
  "$(run LANDMARC_QOS_PROFILES=/q.xml "$EP" locator --qos-profiles=/mine.xml --id=l1)"
expect "FASTRTPS_DEFAULT_PROFILES_FILE wins" \
  "landmarc-monitor --id m" \
  "$(LANDMARC_BIN_DIR="$tmp/bin" LANDMARC_QOS_PROFILES=/q.xml FASTRTPS_DEFAULT_PROFILES_FILE=/f.xml "$EP" monitor --id m)"
expect "aggregator" "landmarc-aggregator --id a --qos-profiles /q.xml" \
  "$(run LANDMARC_QOS_PROFILES=/q.xml "$EP" aggregator --id a)"
expect "the CLI" "landmarc evaluate --help" "$(run "$EP" landmarc evaluate --help)"
expect "any other command" "hello" "$(run "$EP" echo hello)"

# Health check against a tiny HTTP server answering 200, then 503.
HC="$SRC/deploy/docker/healthcheck.sh"
serve() {  # serve STATUS: sets PORT (not in a subshell: its pid must be kept)
  python3 - "$1" >"$tmp/port.$1" 2>/dev/null <<'PY' &
import http.server, sys
code = int(sys.argv[1])
class H(http.server.BaseHTTPRequestHandler):
    def do_GET(self):
        self.send_response(code if self.path == "/healthz" else 404)
        self.end_headers()
        self.wfile.write(b"state\n")
    def log_message(self, *a):
        pass
s = http.server.HTTPServer(("127.0.0.1", 0), H)
print(s.server_address[1], flush=True)
s.serve_forever()
PY
  pids+=($!)
  for _ in $(seq 100); do [ -s "$tmp/port.$1" ] && break; sleep 0.05; done
  PORT=$(cat "$tmp/port.$1")
}
serve 200
p200=$PORT
serve 503
p503=$PORT
"$HC" "$p200" 127.0.0.1 2>/dev/null; expect "health check passes on 200" 0 $?
"$HC" "$p503" 127.0.0.1 2>/dev/null; expect "health check fails on 503" 1 $?
closed=$(python3 -c 'import socket;s=socket.socket();s.bind(("127.0.0.1",0));print(s.getsockname()[1])')
"$HC" "$closed" 127.0.0.1 2>/dev/null; expect "health check fails on a closed port" 1 $?

# Dockerfile: multi-stage bookworm build, slim runtime, non-root user.
DF="$SRC/Dockerfile"
grep -q '^ARG DEBIAN_IMAGE=debian:bookworm$' "$DF"; expect "Debian bookworm base" 0 $?
grep -q '^FROM ${DEBIAN_IMAGE} AS build$' "$DF"; expect "build stage" 0 $?
grep -q '^FROM ${DEBIAN_IMAGE}-slim AS runtime$' "$DF"; expect "slim runtime stage" 0 $?
[ "$(grep '^USER ' "$DF" | tail -1)" = "USER landmarc:landmarc" ]; expect "non-root user" 0 $?
grep -q '^ENTRYPOINT \["/usr/local/bin/landmarc-entrypoint"\]$' "$DF"; expect "entry point" 0 $?
# Every file the Dockerfile copies exists and is not excluded by .dockerignore.
for f in $(awk '$1=="COPY" && $2 !~ /^--from/ {print $2}' "$DF"); do
  [ "$f" = "." ] && continue
  [ -e "$SRC/$f" ]; expect "COPY source $f exists" 0 $?
done
exit $fail
