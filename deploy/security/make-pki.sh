#!/usr/bin/env bash
# Makes everything DDS Security needs for a LANDMARC deployment:
#   - an identity CA and a permissions CA (ECDSA P-256, self-signed),
#   - one certificate and private key per identity, signed by the identity CA
#     (subject CN=landmarc-<name>,O=<org>,C=US),
#   - governance.smime and permissions.smime: governance.xml and
#     permissions.xml.in signed by the permissions CA (openssl smime),
#   - profiles/<name>.xml: the complete Fast DDS profiles file of each
#     identity (landmarc_qos.xml plus the security properties), and
#     container-profiles/<name>.xml, the same naming /etc/landmarc/security.
#
# Usage: make-pki.sh [--out DIR] [--base QOS.xml] [--org ORG] [--days N]
#                    [--identities "gateway aggregator ..."] [--owner UID]
# Default: --out deploy/security/out, every identity of permissions.xml.in.
# --owner: hand the identity keys (mode 600) to that user, e.g. 10001, the
# image's user, for bind mounts into containers.
# The CA private keys stay in DIR/private (mode 700); never mount that folder.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
OUT=$HERE/out
BASE=$HERE/../qos/landmarc_qos.xml
ORG=LANDMARC
DAYS=3650
IDENTITIES="gateway aggregator locator monitor hub client guest"
CONTAINER_PATH=/etc/landmarc/security
OWNER=""

while [ $# -gt 0 ]; do
  case "$1" in
    --out) OUT=$2; shift 2 ;;
    --base) BASE=$2; shift 2 ;;
    --org) ORG=$2; shift 2 ;;
    --days) DAYS=$2; shift 2 ;;
    --identities) IDENTITIES=$2; shift 2 ;;
    --owner) OWNER=$2; shift 2 ;;
    -h | --help) awk 'NR > 1 && !/^#/ {exit} NR > 1 {sub(/^# ?/, ""); print}' "$0"; exit 0 ;;
    *) echo "make-pki: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
command -v openssl >/dev/null || { echo "make-pki: openssl is not installed" >&2; exit 1; }
[ -f "$BASE" ] || { echo "make-pki: QoS file '$BASE' does not exist" >&2; exit 2; }
case "$ORG" in *[,=/+\"\\\<\>\;]*) echo "make-pki: --org must not contain , = / + \" \\ < > ;" >&2; exit 2 ;; esac

umask 077
mkdir -p "$OUT/private" "$OUT/profiles" "$OUT/container-profiles"
OUT=$(cd "$OUT" && pwd)
chmod 755 "$OUT" "$OUT/profiles" "$OUT/container-profiles"
chmod 700 "$OUT/private"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

keygen() { openssl ecparam -name prime256v1 -genkey -noout -out "$1"; }

make_ca() {  # make_ca NAME COMMON_NAME
  keygen "$OUT/private/$1.key.pem"
  openssl req -x509 -new -sha256 -days "$DAYS" -key "$OUT/private/$1.key.pem" \
    -subj "/C=US/O=$ORG/CN=$2" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign,digitalSignature" \
    -out "$OUT/$1.cert.pem"
  chmod 644 "$OUT/$1.cert.pem"
}

make_identity() {  # make_identity NAME
  local name=$1
  keygen "$OUT/$name.key.pem"
  openssl req -new -sha256 -key "$OUT/$name.key.pem" -subj "/C=US/O=$ORG/CN=landmarc-$name" \
    -out "$tmp/$name.csr"
  printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature,keyAgreement\n' \
    >"$tmp/$name.ext"
  openssl x509 -req -sha256 -days "$DAYS" -in "$tmp/$name.csr" \
    -CA "$OUT/identity_ca.cert.pem" -CAkey "$OUT/private/identity_ca.key.pem" \
    -set_serial "0x$(openssl rand -hex 16)" -extfile "$tmp/$name.ext" \
    -out "$OUT/$name.cert.pem" 2>/dev/null
  chmod 644 "$OUT/$name.cert.pem"
  chmod 600 "$OUT/$name.key.pem"
}

sign() {  # sign IN OUT: S/MIME signature of the permissions CA, clear text inside
  openssl smime -sign -text -in "$1" -out "$2" \
    -signer "$OUT/permissions_ca.cert.pem" -inkey "$OUT/private/permissions_ca.key.pem"
  chmod 644 "$2"
}

make_ca identity_ca "LANDMARC Identity CA"
make_ca permissions_ca "LANDMARC Permissions CA"
for id in $IDENTITIES; do make_identity "$id"; done

not_before=$(date -u -d '-1 day' +%Y-%m-%dT%H:%M:%S)
not_after=$(date -u -d "+$DAYS days" +%Y-%m-%dT%H:%M:%S)
sed -e "s/@NOT_BEFORE@/$not_before/g" -e "s/@NOT_AFTER@/$not_after/g" -e "s/@ORG@/$ORG/g" \
  "$HERE/permissions.xml.in" >"$OUT/permissions.xml"
cp "$HERE/governance.xml" "$OUT/governance.xml"
chmod 644 "$OUT/permissions.xml" "$OUT/governance.xml"
sign "$OUT/governance.xml" "$OUT/governance.smime"
sign "$OUT/permissions.xml" "$OUT/permissions.smime"

for id in $IDENTITIES; do
  python3 "$HERE/../qos/derive_profiles.py" --base "$BASE" --security "$OUT" --identity "$id" \
    --out "$OUT/profiles/$id.xml"
  python3 "$HERE/../qos/derive_profiles.py" --base "$BASE" --security "$OUT" --identity "$id" \
    --security-path "$CONTAINER_PATH" --out "$OUT/container-profiles/$id.xml"
  chmod 644 "$OUT/profiles/$id.xml" "$OUT/container-profiles/$id.xml"
done

# Self-check: every certificate chains to its CA, both documents verify.
for id in $IDENTITIES; do
  openssl verify -CAfile "$OUT/identity_ca.cert.pem" "$OUT/$id.cert.pem" >/dev/null
done
for doc in governance permissions; do
  openssl smime -verify -in "$OUT/$doc.smime" -CAfile "$OUT/permissions_ca.cert.pem" \
    -out /dev/null 2>/dev/null
done
if [ -n "$OWNER" ]; then
  for id in $IDENTITIES; do chown "$OWNER:$OWNER" "$OUT/$id.key.pem"; done
fi
echo "make-pki: CAs, $(echo $IDENTITIES | wc -w) identities ($IDENTITIES), signed documents" \
  "and profiles in $OUT"
