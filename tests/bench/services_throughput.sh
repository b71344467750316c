#!/usr/bin/env bash
# Throughput of gateway -> aggregator -> locator on a replayed readings file,
# as fast as possible, with loss accounting, plus each service's peak RSS and
# Cyclone DDS ddsperf's 64-byte throughput on the same machine for scale.
#
# usage: tests/bench/services_throughput.sh BUILD_DIR SITE READINGS WINDOW_S
# e.g.   landmarc simulate --site deploy/sites/warehouse.json --duration 8 --seed 1 \
#          --readings /tmp/wh.csv --truth /tmp/wht.csv
#        tests/bench/services_throughput.sh build deploy/sites/warehouse.json /tmp/wh.csv 4
set -euo pipefail
BUILD=${1:?build dir}; SITE=${2:?site}; READINGS=${3:?readings}; WINDOW=${4:?window}
BIN=$BUILD/bin
QOS=$(cd "$(dirname "$0")/../.." && pwd)/deploy/qos/landmarc_qos.xml
export LANDMARC_DOMAIN_ID=$((30 + $$ % 150))
OUT=$(mktemp -d /tmp/landmarc-bench-XXXX)
pids=()
cleanup() { for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT

"$BIN/landmarc-aggregator" --site "$SITE" --window "$WINDOW" --qos-profiles "$QOS" --id agg >"$OUT/agg.log" 2>&1 &
AGG=$!; pids+=($AGG)
"$BIN/landmarc-locator" --site "$SITE" --qos-profiles "$QOS" --id loc >"$OUT/loc.log" 2>&1 &
LOC=$!; pids+=($LOC)
sleep 2
start=$(date +%s.%N)
"$BIN/landmarc-gateway" --site "$SITE" --source replay --readings "$READINGS" --speed max \
  --batch-size 4096 --qos-profiles "$QOS" --id gw >"$OUT/gw.log" 2>&1 &
GW=$!
gw_rss=0
while kill -0 $GW 2>/dev/null; do
  r=$(awk '/VmHWM/{print $2}' /proc/$GW/status 2>/dev/null || echo 0)
  [ -n "$r" ] && [ "$r" -gt "$gw_rss" ] && gw_rss=$r
  sleep 0.05
done
wait $GW
end_gw=$(date +%s.%N)
# Give the locator LOCATOR_WAIT seconds (default 10) to work through the
# last windows; its stop line says how many estimates it published.
sleep "${LOCATOR_WAIT:-10}"
kill -TERM $AGG $LOC; wait $AGG $LOC || true
end_all=$(date +%s.%N)
det=$(grep -o 'end of stream announced after [0-9]*' "$OUT/gw.log" | grep -o '[0-9]*$')
echo "detections published by the gateway: $det"
grep -o 'stopped: .*' "$OUT/agg.log" | sed 's/^/aggregator /'
grep -o 'stopped: .*' "$OUT/loc.log" | sed 's/^/locator    /'
awk -v d="$det" -v s="$start" -v e="$end_gw" 'BEGIN{printf "gateway -> aggregator: %.0f detections/s (%.2f s)\n", d/(e-s), e-s}'
echo "gateway peak RSS: $gw_rss KiB (aggregator and locator: in their stop lines above)"
if command -v ddsperf >/dev/null; then
  echo "ddsperf 64-byte samples, 10 s:"
  timeout 20 ddsperf -D10 -d0 pub size 64 & P=$!
  timeout 20 ddsperf -D10 -d0 sub 2>&1 | tail -3 || true
  wait $P || true
fi
echo "logs in $OUT"
