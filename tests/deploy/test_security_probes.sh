#!/usr/bin/env bash
# DDS Security with probe participants only, each group on its own host
# (network namespace): a locator identity publishes estimates for three tags,
# a client identity must receive them; a participant without a certificate,
# one with a certificate from another CA (impersonating the locator, with
# permissions it signed itself) and one with a valid certificate but no
# permission (guest) must neither read them nor get forged estimates
# accepted. Controls: the unauthorised participants do exchange data among
# themselves at the same time, so the test proves they were running.
#
# Usage: test_security_probes.sh SOURCE_DIR PROBE
DEPLOY_SRC=$1
PROBE=$2
source "$DEPLOY_SRC/tests/deploy/lib.sh"
require_root

NET=lms$$
net_up "$NET" 4
PKI=$TMP/pki
ROGUE=$TMP/rogue
"$DEPLOY_SRC/deploy/security/make-pki.sh" --out "$PKI" >"$TMP/pki.log" 2>&1 ||
  { echo "FAIL make-pki"; cat "$TMP/pki.log"; exit 1; }
"$DEPLOY_SRC/deploy/security/make-pki.sh" --out "$ROGUE" --identities "locator client" \
  >"$TMP/rogue-pki.log" 2>&1 || { echo "FAIL rogue make-pki"; exit 1; }
PLAIN=$DEPLOY_SRC/deploy/qos/landmarc_qos.xml
TAGS=T1,T2,T3
export LANDMARC_DOMAIN_ID=0

# Host 1: the legitimate locator. Hosts 3 and 4: the forgers.
start "$NET" 1 legit "$PROBE" write-locations --profiles "$PKI/profiles/locator.xml" \
  --tags $TAGS --locator-id loc-legit --strength 5 --x 1 --y 2 --duration 120
start "$NET" 3 forge-nocert "$PROBE" write-locations --profiles "$PLAIN" \
  --tags $TAGS --locator-id forger-nocert --strength 1000 --duration 120
start "$NET" 4 forge-rogue "$PROBE" write-locations --profiles "$ROGUE/profiles/locator.xml" \
  --tags $TAGS --locator-id forger-rogue --strength 1000 --duration 180
start "$NET" 4 forge-guest "$PROBE" write-locations --profiles "$PKI/profiles/guest.xml" \
  --tags $TAGS --locator-id forger-guest --strength 1000 --duration 120
guest_writer=$LAST_PID

# Host 2: the authorised client must see every tag from loc-legit only, and
# keep listening 5 s after that with the forgers still writing.
start "$NET" 2 client "$PROBE" listen-locations --profiles "$PKI/profiles/client.xml" \
  --expect $TAGS --require-locator loc-legit \
  --forbid-locators forger-nocert,forger-rogue,forger-guest --hold 5 --timeout 60
client=$LAST_PID
# The eavesdroppers must not get loc-legit's estimates (30 s each).
start "$NET" 3 listen-nocert "$PROBE" listen-locations --profiles "$PLAIN" \
  --expect $TAGS --require-locator loc-legit --timeout 30
nocert=$LAST_PID
start "$NET" 4 listen-rogue "$PROBE" listen-locations --profiles "$ROGUE/profiles/client.xml" \
  --expect $TAGS --require-locator loc-legit --timeout 30
rogue=$LAST_PID
start "$NET" 4 listen-guest "$PROBE" listen-locations --profiles "$PKI/profiles/guest.xml" \
  --expect $TAGS --require-locator loc-legit --timeout 30
guest=$LAST_PID

wait_exit "$client" 70; rc=$?
check "authorised client receives every estimate of the locator, none forged (rc $rc)" \
  [ $rc -eq 0 ]
wait_exit "$nocert" 30; rc=$?
check "participant without a certificate cannot read landmarc/locations (rc $rc)" [ $rc -eq 3 ]
check "  (it ran: it did receive the uncertified forger's samples)" \
  grep -q "^location T1 forger-nocert" "$TMP/listen-nocert.log"
check "  (and nothing of the locator's)" bash -c "! grep -q loc-legit '$TMP/listen-nocert.log'"
wait_exit "$rogue" 30; rc=$?
check "participant certified by another CA cannot read landmarc/locations (rc $rc)" [ $rc -eq 3 ]
# The control needs a finished handshake between two rogue participants;
# Fast DDS 2.9 leaves one unfinished now and then (seen in CI), so a listener
# that heard nothing is followed by one fresh participant, and the run says so.
if ! grep -q "^location T1 forger-rogue" "$TMP/listen-rogue.log"; then
  echo "note: the other CA's listener did not hear its forger in 30 s; a new listener tries"
  start "$NET" 4 listen-rogue-again "$PROBE" listen-locations \
    --profiles "$ROGUE/profiles/client.xml" --expect $TAGS --require-locator loc-legit --timeout 30
  wait_exit "$LAST_PID" 40; rc=$?
  check "participant certified by another CA cannot read landmarc/locations, again (rc $rc)" \
    [ $rc -eq 3 ]
  check "  (and nothing of the locator's)" \
    bash -c "! grep -q loc-legit '$TMP/listen-rogue-again.log'"
fi
check "  (it ran: it did receive the other CA's forger)" \
  grep -qs "^location T1 forger-rogue" "$TMP/listen-rogue.log" "$TMP/listen-rogue-again.log"
wait_exit "$guest" 30; rc=$?
check "guest (valid certificate, no permission) may not create a locations reader (rc $rc)" \
  [ $rc -eq 4 ]
wait_exit "$guest_writer" 30; rc=$?
check "guest may not create a locations writer (rc $rc)" [ $rc -eq 4 ]
finish
