#!/usr/bin/env bash
# The secured LANDMARC system end to end, each service on its own host
# (network namespace), each with its own certificate and the profiles file
# make-pki.sh derived for it: a client identity on another host must receive
# landmarc/locations for every tracking tag. Meanwhile forged detections for
# made-up tags are written to landmarc/internal/readings by a participant
# without a certificate, by one certified by another CA (impersonating a
# gateway) and by a guest (valid certificate, no write permission); none of
# them may become an estimate, and none of the three may read
# landmarc/locations. The location hub runs secured too, with its own
# identity: it must store a location of every tracking tag and none of the
# forged ones. tests/deploy/test_multihost.sh shows the same forgery
# succeeding on an unsecured system.
#
# Usage: test_security_services.sh SOURCE_DIR BIN_DIR PROBE [SITE]
DEPLOY_SRC=$1
BIN=$2
PROBE=$3
SITE=${4:-$DEPLOY_SRC/deploy/sites/paper-standard.json}
source "$DEPLOY_SRC/tests/deploy/lib.sh"
require_root
for exe in landmarc-gateway landmarc-aggregator landmarc-locator; do
  [ -x "$BIN/$exe" ] || { echo "FAIL: $BIN/$exe is not built"; exit 1; }
done

NET=lmss$$
net_up "$NET" 6
PKI=$TMP/pki
ROGUE=$TMP/rogue
"$DEPLOY_SRC/deploy/security/make-pki.sh" --out "$PKI" >"$TMP/pki.log" 2>&1 ||
  { echo "FAIL make-pki"; cat "$TMP/pki.log"; exit 1; }
"$DEPLOY_SRC/deploy/security/make-pki.sh" --out "$ROGUE" --identities "gateway client" \
  >"$TMP/rogue-pki.log" 2>&1 || { echo "FAIL rogue make-pki"; exit 1; }
PLAIN=$DEPLOY_SRC/deploy/qos/landmarc_qos.xml
TAGS=$(tracking_tags "$SITE")
READER=$(first_reader "$SITE")
export LANDMARC_DOMAIN_ID=0
# The paper testbed scans 8 power levels for 30 s each: at 40x a report every 6 s.
SPEED=40
svc() {  # svc IDENTITY: the flags of a secured service
  echo --site "$SITE" --transport udp --qos-profiles "$PKI/profiles/$1.xml"
}

# shellcheck disable=SC2046
start "$NET" 2 aggregator "$BIN/landmarc-aggregator" $(svc aggregator) --id agg1 --window 2
aggregator=$LAST_PID
LOCATOR_PORT=18090
# shellcheck disable=SC2046
start "$NET" 3 locator "$BIN/landmarc-locator" $(svc locator) --id locator-1 --strength 10 \
  --http-port "$LOCATOR_PORT"
locator=$LAST_PID
monitor=""
if [ -x "$BIN/landmarc-monitor" ]; then
  # shellcheck disable=SC2046
  start "$NET" 4 monitor "$BIN/landmarc-monitor" $(svc monitor) --id monitor
  monitor=$LAST_PID
fi

hub=""
HUB_PORT=18081
if [ -x "$BIN/landmarc-hub" ]; then
  # shellcheck disable=SC2046
  start "$NET" 5 hub "$BIN/landmarc-hub" $(svc hub) --id hub --db "$TMP/hub.sqlite" \
    --http-port "$HUB_PORT"
  hub=$LAST_PID
fi

# Readings and tag vectors are VOLATILE and the secured handshakes are slow
# on a loaded machine (each pair of participants authenticates in turn): the
# stream starts once the locator has matched the aggregator's tag vectors
# (its /healthz), and the gateway then waits for every readings subscriber
# (the aggregator, and the monitor when built), not just the first to match.
wait_healthy "$NET" 3 "$LOCATOR_PORT" 90
check "the secured locator matched the aggregator" [ $? -eq 0 ]
# The hub's handshake with the locator can take as long again (a lost
# handshake message is resent after 0.5, 1, 2, ... s): estimates are
# VOLATILE, so the stream waits for it as well.
if [ -n "$hub" ]; then
  wait_matched "$NET" 5 "$HUB_PORT" landmarc/locations 90
  check "the secured hub matched the locator" [ $? -eq 0 ]
fi
# The secured client listens before the stream starts: its handshake with
# the locator can take as long as the hub's, and the stream (30 s) is over
# before a late one completes (estimates are VOLATILE).
FORGED="FORGED-NOCERT,FORGED-ROGUE,FORGED-GUEST"
start_client() {
  start "$NET" 5 client "$PROBE" listen-locations --profiles "$PKI/profiles/client.xml" \
    --expect "$TAGS" --require-locator locator-1 --forbid-tags "$FORGED" --hold 8 --timeout 240
  client=$LAST_PID
}
start_client
# The stream starts once the locator's estimates writer has matched every
# reader of them: its own failover reader, the client, and the monitor and
# the hub when built. A client whose handshake has not completed in 45 s
# (see the gateway's below) is started once more, and the run says so.
LOCATION_READERS=2
[ -n "$monitor" ] && LOCATION_READERS=$((LOCATION_READERS + 1))
[ -n "$hub" ] && LOCATION_READERS=$((LOCATION_READERS + 1))
if ! wait_matched "$NET" 3 "$LOCATOR_PORT" landmarc/locations 45 "$LOCATION_READERS"; then
  echo "note the secured locator matched fewer than $LOCATION_READERS estimate readers in 45 s; starting the client again"
  kill -TERM "$client"
  wait_exit "$client" 20 || kill -KILL "$client"
  mv "$TMP/client.log" "$TMP/client-first.log"
  start_client
  # What counts is the client's own check below; this only says why.
  wait_matched "$NET" 3 "$LOCATOR_PORT" landmarc/locations 60 "$LOCATION_READERS" ||
    echo "note the locator still matched fewer than $LOCATION_READERS estimate readers"
fi
WAIT_READERS=1
[ -x "$BIN/landmarc-monitor" ] && WAIT_READERS=2
GATEWAY_PORT=18070
start_gateway() {
  # shellcheck disable=SC2046
  # 1200 s of site time: five scan cycles, 30 s at 40x; then end of stream.
  start "$NET" 1 gateway "$BIN/landmarc-gateway" $(svc gateway) --id gw1 --source sim \
    --speed "$SPEED" --duration 1200 --wait-readers "$WAIT_READERS" --http-port "$GATEWAY_PORT"
  gateway=$LAST_PID
}
start_gateway
# Fast DDS 2.9 has left a secured handshake unfinished for minutes (a run
# where the gateway matched neither readings subscriber in four minutes
# while every other pair had matched). This test is about permissions, so
# a gateway that has not matched its subscribers within 45 s is started
# once more with a new participant, and the run says so.
if ! wait_matched "$NET" 1 "$GATEWAY_PORT" landmarc/internal/readings 45 "$WAIT_READERS"; then
  echo "note the secured gateway matched fewer than $WAIT_READERS readings subscribers in 45 s; starting it again"
  kill -TERM "$gateway"
  wait_exit "$gateway" 20 || kill -KILL "$gateway"
  start_gateway
  wait_matched "$NET" 1 "$GATEWAY_PORT" landmarc/internal/readings 60 "$WAIT_READERS"
  check "the secured gateway, started again, matched its readings subscribers" [ $? -eq 0 ]
fi

start "$NET" 6 forge-nocert "$PROBE" write-readings --profiles "$PLAIN" --gateway-id forger \
  --tags FORGED-NOCERT --reader-id "$READER" --value 1 --follow-time \
  --clock-rate "$SPEED" --clock-lead 10 --duration 120
start "$NET" 6 forge-rogue "$PROBE" write-readings --profiles "$ROGUE/profiles/gateway.xml" \
  --gateway-id gw1 --tags FORGED-ROGUE --reader-id "$READER" --value 1 --follow-time \
  --clock-rate "$SPEED" --clock-lead 10 --duration 120
start "$NET" 6 forge-guest "$PROBE" write-readings --profiles "$PKI/profiles/guest.xml" \
  --gateway-id gw1 --tags FORGED-GUEST --reader-id "$READER" --value 1 --follow-time \
  --clock-rate "$SPEED" --clock-lead 10 --duration 120
guest_writer=$LAST_PID

start "$NET" 6 listen-nocert "$PROBE" listen-locations --profiles "$PLAIN" --expect "$TAGS" \
  --timeout 20
nocert=$LAST_PID
start "$NET" 6 listen-rogue "$PROBE" listen-locations --profiles "$ROGUE/profiles/client.xml" \
  --expect "$TAGS" --timeout 20
rogue=$LAST_PID
start "$NET" 6 listen-guest "$PROBE" listen-locations --profiles "$PKI/profiles/guest.xml" \
  --expect "$TAGS" --timeout 20
guest=$LAST_PID

wait_exit "$client" 250; rc=$?
check "secured system: the client receives every tracking tag, no forged tag (rc $rc)" \
  [ $rc -eq 0 ]
wait_exit "$guest_writer" 30; rc=$?
check "guest may not create a readings writer (rc $rc)" [ $rc -eq 4 ]
wait_exit "$nocert" 40; rc=$?
check "participant without a certificate reads no estimate (rc $rc)" [ $rc -eq 3 ]
check "  (not one location line)" bash -c "! grep -q '^location' '$TMP/listen-nocert.log'"
wait_exit "$rogue" 40; rc=$?
check "participant certified by another CA reads no estimate (rc $rc)" [ $rc -eq 3 ]
wait_exit "$guest" 40; rc=$?
check "guest may not create a locations reader (rc $rc)" [ $rc -eq 4 ]

# Every service's permissions cover what it reads and writes: none quit.
if [ -n "$monitor" ]; then
  check "the secured monitor is running (its permissions allow its topics)" kill -0 "$monitor"
fi
check "the secured locator is running" kill -0 "$locator"

# The secured hub, on the client's host, answers its API there: a stored
# location for every tracking tag, none for a forged one.
hub_stored() {
  "$LMNET" exec "$NET" 5 python3 -c 'import json, sys, urllib.request, urllib.error
port, tags, forged = sys.argv[1], sys.argv[2].split(","), sys.argv[3].split(",")
def status(tag):
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/v2/trackables/{tag}/location",
                                    timeout=5) as r:
            json.load(r)
            return r.status
    except urllib.error.HTTPError as e:
        return e.code
missing = [t for t in tags if status(t) != 200]
leaked = [t for t in forged if status(t) != 404]
print("hub: missing", missing, "forged", leaked)
sys.exit(1 if missing or leaked else 0)' "$HUB_PORT" "$TAGS" "$FORGED"
}
hub_report() {  # what the hub received and matched, for a failed check
  "$LMNET" exec "$NET" 5 python3 -c 'import sys, urllib.request
with urllib.request.urlopen(f"http://127.0.0.1:{sys.argv[1]}/metrics", timeout=5) as r:
    for line in r.read().decode().splitlines():
        if line.startswith(("landmarc_dds_matched", "landmarc_detections", "landmarc_hub_batches")):
            print("hub metrics:", line)' "$HUB_PORT" || true
}
if [ -n "$hub" ]; then
  check "the secured hub is running (its permissions allow its topics)" kill -0 "$hub"
  # A batch is stored within --batch-ms of its arrival: poll briefly.
  stored=1
  for _ in $(seq 10); do
    hub_stored && { stored=0; break; }
    sleep 1
  done
  [ $stored -eq 0 ] || hub_report
  check "the secured hub stored every tracking tag's location, no forged one" [ $stored -eq 0 ]
fi

# Not one forged detection even reached the aggregator: it received exactly
# what the gateway published (a forged one would count, late or not).
wait_exit "$gateway" 120; rc=$?
check "gateway ends its stream (rc $rc)" [ $rc -eq 0 ]
sleep 1
kill -TERM "$aggregator"
wait_exit "$aggregator" 20
published=$(sed -n 's/.*end of stream announced after \([0-9]*\) detections.*/\1/p' \
  "$TMP/gateway.log")
received=$(sed -n 's/.*stopped: \([0-9]*\) detections in.*/\1/p' "$TMP/aggregator.log")
counts_ok=1
[ -n "$published" ] && [ "$published" -gt 0 ] && [ "$received" = "$published" ] && counts_ok=0
check "aggregator received only the gateway's detections ($received of $published)" \
  [ $counts_ok -eq 0 ]
finish
