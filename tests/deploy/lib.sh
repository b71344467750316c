# Shared by the multihost and security tests (sourced). Every process a test
# starts goes through start(); the EXIT trap stops them and removes the
# test's namespaces, whether the test passes, fails or is interrupted.
# shellcheck shell=bash
set -uo pipefail

DEPLOY_SRC=${DEPLOY_SRC:?}
LMNET=$DEPLOY_SRC/deploy/netns/lmnet.sh
# shellcheck source=../../deploy/netns/lmnet.sh
source "$LMNET"
set +e

TMP=$(mktemp -d "${TMPDIR:-/tmp}/landmarc-deploy.XXXXXX")
NETS=()
PIDS=()
FAILED=0

cleanup() {
  local p
  for p in "${PIDS[@]}"; do kill -TERM "$p" 2>/dev/null; done
  for p in "${PIDS[@]}"; do
    for _ in $(seq 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$p" 2>/dev/null
    wait "$p" 2>/dev/null
  done
  for n in "${NETS[@]}"; do lmnet_down "$n"; done
  if [ "$FAILED" -ne 0 ] || [ "${KEEP_LOGS:-0}" = 1 ]; then
    echo "logs kept in $TMP"
  else
    rm -rf "$TMP"
  fi
}
trap cleanup EXIT
trap 'exit 130' INT TERM

require_root() {
  if [ "$(id -u)" -ne 0 ]; then
    echo "SKIP: needs root for network namespaces (CI runs as root)"
    exit 77
  fi
}

net_up() {  # net_up NAME HOSTS [lmnet options]: a network removed at exit
  NETS+=("$1")
  lmnet_up "$@" || { echo "FAIL: cannot create network $1"; FAILED=1; exit 1; }
}

# start NET HOST LOG COMMAND...: run COMMAND in host HOST of NET in the
# background, output to $TMP/LOG.log; the pid is remembered for cleanup.
start() {
  local net=$1 host=$2 log=$3
  shift 3
  "$LMNET" exec "$net" "$host" "$@" >"$TMP/$log.log" 2>&1 &
  PIDS+=($!)
  LAST_PID=$!
}

# wait_exit PID SECONDS: the exit status of PID, or 124 after SECONDS.
wait_exit() {
  local pid=$1 limit=$2 i
  for i in $(seq $((limit * 10))); do
    kill -0 "$pid" 2>/dev/null || { wait "$pid"; return $?; }
    sleep 0.1
  done
  return 124
}

# wait_healthy NET HOST PORT SECONDS [ADDRESS]: 0 once GET /healthz, asked
# from HOST of NET, answers 200 on ADDRESS (HOST's own loopback when not
# given), 1 after SECONDS.
wait_healthy() {
  local net=$1 host=$2 port=$3 limit=$4 address=${5:-127.0.0.1} i
  for i in $(seq $((limit * 5))); do
    "$LMNET" exec "$net" "$host" bash "$DEPLOY_SRC/deploy/docker/healthcheck.sh" "$port" \
      "$address" 2>/dev/null && return 0
    sleep 0.2
  done
  return 1
}

# wait_matched NET HOST PORT TOPIC SECONDS: 0 once the service's /metrics on
# HOST's loopback shows at least one remote endpoint matched on TOPIC
# (landmarc_dds_matched_endpoints), 1 after SECONDS. Secured participants
# match only after their handshake, which a loaded machine can delay.
wait_matched() {
  local net=$1 host=$2 port=$3 topic=$4 limit=$5 least=${6:-1}
  "$LMNET" exec "$net" "$host" python3 -c 'import re, sys, time, urllib.request
port, topic, limit, least = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
line = re.compile(r"^landmarc_dds_matched_endpoints\{[^}]*topic=\"" + re.escape(topic) +
                  r"\"[^}]*\} ([0-9.e+]+)$", re.M)
deadline = time.monotonic() + limit
while time.monotonic() < deadline:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=2) as r:
            if any(float(v) >= least for v in line.findall(r.read().decode())):
                sys.exit(0)
    except Exception:  # not up yet, or an answer cut short
        pass
    time.sleep(0.2)
sys.exit(1)' "$port" "$topic" "$limit" "$least"
}

check() {  # check DESCRIPTION COMMAND...: record a failure, go on
  if "${@:2}"; then
    echo "ok   $1"
  else
    echo "FAIL $1"
    FAILED=1
  fi
}

# Tracking tags of a site file, comma-separated.
tracking_tags() {
  python3 -c 'import json,sys
s=json.load(open(sys.argv[1]))
refs={t["id"] for t in s.get("reference_tags", s.get("referenceTags", []))}
tags=[t["id"] for t in s.get("tracking_tags", s.get("trackingTags", [])) if t["id"] not in refs]
print(",".join(tags))' "$1"
}

first_reader() {
  python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["readers"][0]["id"])' "$1"
}

show_log() { echo "--- $1"; tail -n "${2:-15}" "$TMP/$1.log" | sed 's/\x1b\[[0-9;]*m//g'; }

finish() {
  if [ "$FAILED" -ne 0 ]; then
    for f in "$TMP"/*.log; do show_log "$(basename "$f" .log)"; done
    echo "FAILED"
    exit 1
  fi
  echo "PASSED"
  exit 0
}
