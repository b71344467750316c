#!/usr/bin/env bash
# The LANDMARC services across hosts without containers: each service in its
# own network namespace with its own address on a private bridge, UDP only
# (the --transport udp profile of deploy/qos/landmarc_qos.xml, as in
# docker-compose.yml). A subscriber on yet another host must receive
# landmarc/locations for every tracking tag of the site from the primary
# locator; after the primary is stopped, from the hot standby.
#
#   multicast:  SPDP multicast discovery on the bridge. Also the control for
#               the security test: here, unsecured, a forged reading from an
#               unknown participant IS turned into an estimate.
#   discovery:  the switch forwards no multicast; a Fast DDS discovery server
#               on its own host, the services its clients via
#               ROS_DISCOVERY_SERVER (as in the compose discovery variant),
#               the subscriber via a derived client profile. Control: a plain
#               (multicast discovery) subscriber hears nothing.
#
# Usage: test_multihost.sh SOURCE_DIR BIN_DIR PROBE multicast|discovery [SITE]
DEPLOY_SRC=$1
BIN=$2
PROBE=$3
MODE=$4
SITE=${5:-$DEPLOY_SRC/deploy/sites/paper-standard.json}
source "$DEPLOY_SRC/tests/deploy/lib.sh"
require_root
for exe in landmarc-gateway landmarc-aggregator landmarc-locator; do
  [ -x "$BIN/$exe" ] || { echo "FAIL: $BIN/$exe is not built"; exit 1; }
done

NET=lmh$$
QOS=$DEPLOY_SRC/deploy/qos/landmarc_qos.xml
TAGS=$(tracking_tags "$SITE")
READER=$(first_reader "$SITE")
export LANDMARC_DOMAIN_ID=0
# The paper testbed scans 8 power levels for 30 s each: at 40x a report every 6 s.
SPEED=40
COMMON=(--site "$SITE" --qos-profiles "$QOS" --transport udp)
SUB_PROFILES=$QOS
case "$MODE" in
  multicast)
    net_up "$NET" 7
    ;;
  discovery)
    net_up "$NET" 7 --no-multicast
    DS=$(lmnet_addr "$NET" 7):11811
    start "$NET" 7 discovery fast-discovery-server -i 0 -l 0.0.0.0 -p 11811
    export ROS_DISCOVERY_SERVER=$DS
    SUB_PROFILES=$TMP/ds_client.xml
    python3 "$DEPLOY_SRC/deploy/qos/derive_profiles.py" --base "$QOS" \
      --discovery-server "$DS" --out "$SUB_PROFILES" || { echo "FAIL derive"; exit 1; }
    ;;
  *) echo "usage: test_multihost.sh SOURCE_DIR BIN_DIR PROBE multicast|discovery"; exit 2 ;;
esac
echo "hosts: $(for i in 1 2 3 4 5 6 7; do printf '%s ' "$(lmnet_addr "$NET" $i)"; done)"
echo "tracking tags: $TAGS"

# Services that serve /healthz do so on 0.0.0.0:8080 of their own host, as
# in the compose file; HTTP_HOSTS lists "name host" of those.
HTTP_HOSTS=()
http_for() {  # http_for NAME HOST EXE: sets HF to the HTTP flags of EXE
  HF=()
  if "$3" --help 2>/dev/null | grep -q -- --http-port; then
    HTTP_HOSTS+=("$1 $2")
    HF=(--http-host 0.0.0.0 --http-port 8080)
  fi
}
http_for gateway 1 "$BIN/landmarc-gateway"
start "$NET" 1 gateway "$BIN/landmarc-gateway" "${COMMON[@]}" --id gw1 --source sim \
  --speed "$SPEED" "${HF[@]}"
http_for aggregator 2 "$BIN/landmarc-aggregator"
start "$NET" 2 aggregator "$BIN/landmarc-aggregator" "${COMMON[@]}" --id agg1 --window 2 \
  "${HF[@]}"
http_for locator-primary 3 "$BIN/landmarc-locator"
start "$NET" 3 locator-primary "$BIN/landmarc-locator" "${COMMON[@]}" --id locator-primary \
  --strength 10 "${HF[@]}"
primary=$LAST_PID
http_for locator-standby 4 "$BIN/landmarc-locator"
start "$NET" 4 locator-standby "$BIN/landmarc-locator" "${COMMON[@]}" --id locator-standby \
  --strength 5 "${HF[@]}"
monitor=""
if [ -x "$BIN/landmarc-monitor" ]; then
  http_for monitor 5 "$BIN/landmarc-monitor"
  start "$NET" 5 monitor "$BIN/landmarc-monitor" "${COMMON[@]}" --id monitor "${HF[@]}"
  monitor=$LAST_PID
fi

# The subscriber, with ROS_DISCOVERY_SERVER unset: it uses its profile only.
start "$NET" 6 subscriber env -u ROS_DISCOVERY_SERVER "$PROBE" listen-locations \
  --profiles "$SUB_PROFILES" --expect "$TAGS" --require-locator locator-primary --timeout 90
sub=$LAST_PID
if [ "$MODE" = discovery ]; then
  start "$NET" 6 control env -u ROS_DISCOVERY_SERVER "$PROBE" listen-locations \
    --profiles "$QOS" --expect "$TAGS" --timeout 10
  control=$LAST_PID
fi
if [ "$MODE" = multicast ]; then
  # Control for the security test: an unknown participant's forged detections.
  start "$NET" 6 forger "$PROBE" write-readings --profiles "$QOS" --gateway-id forger \
    --tags FORGED-1 --reader-id "$READER" --value 1 --follow-time --duration 90
  forger=$LAST_PID
fi

wait_exit "$sub" 100; rc=$?
check "subscriber on another host receives every tracking tag from the primary locator (rc $rc)" \
  [ $rc -eq 0 ]
if [ "$MODE" = discovery ]; then
  wait_exit "$control" 30; rc=$?
  check "without the discovery server nothing is discovered: multicast is really off (rc $rc)" \
    [ $rc -eq 3 ]
fi
if [ "$MODE" = multicast ]; then
  start "$NET" 6 forged "$PROBE" listen-locations --profiles "$QOS" --expect FORGED-1 \
    --timeout 60
  wait_exit "$LAST_PID" 70; rc=$?
  check "unsecured, a forged reading becomes an estimate (control of the security test; rc $rc)" \
    [ $rc -eq 0 ]
  kill "$forger" 2>/dev/null
fi
if [ -n "$monitor" ]; then
  check "the monitor runs on its host" kill -0 "$monitor"
fi
for entry in "${HTTP_HOSTS[@]}"; do
  read -r name host <<<"$entry"
  wait_healthy "$NET" 6 8080 30 "$(lmnet_addr "$NET" "$host")"; ok=$?
  check "the $name's /healthz (the compose health check) answers 200 to another host" [ $ok -eq 0 ]
done

# Hot standby: stop the primary; the standby's estimates take over.
kill -TERM "$primary"
wait_exit "$primary" 15; rc=$?
check "primary locator stops cleanly on SIGTERM (rc $rc)" [ $rc -eq 0 ]
start "$NET" 6 failover env -u ROS_DISCOVERY_SERVER "$PROBE" listen-locations \
  --profiles "$SUB_PROFILES" --expect "$TAGS" --require-locator locator-standby --timeout 60
wait_exit "$LAST_PID" 70; rc=$?
check "after the primary stops, every tag comes from the standby on its host (rc $rc)" \
  [ $rc -eq 0 ]
finish
