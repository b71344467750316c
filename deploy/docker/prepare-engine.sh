#!/usr/bin/env bash
# Prepares this machine to build and run the LANDMARC containers:
#   1. installs Docker's engine and docker-compose if missing (deploy/install-deps.sh),
#   2. starts dockerd if no daemon answers (and says how to stop it),
#   3. makes a local debian:bookworm / debian:bookworm-slim base image with
#      debootstrap, but only when neither a local image nor a registry has one.
# Idempotent: a second run finds everything in place and changes nothing.
# Runs as root (or via sudo).  See docs/deployment.md.
set -euo pipefail
cd "$(dirname "$0")/../.."

log() { echo "prepare-engine: $*"; }
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { log "need root or sudo" >&2; exit 1; }
  SUDO="sudo"
fi

./deploy/install-deps.sh

# --- 2. a daemon --------------------------------------------------------------
if $SUDO docker info >/dev/null 2>&1; then
  log "a Docker daemon answers"
else
  started=0
  if command -v systemctl >/dev/null && [ -d /run/systemd/system ]; then
    if $SUDO systemctl start docker 2>/dev/null; then
      started=1
      log "started dockerd with systemd (stop: systemctl stop docker)"
    fi
  fi
  if [ $started -eq 0 ]; then
    daemon_log=/var/log/landmarc-dockerd.log
    $SUDO sh -c "nohup dockerd >>'$daemon_log' 2>&1 </dev/null &"
    log "started dockerd in the background, log $daemon_log (stop: kill \$(cat /var/run/docker.pid))"
  fi
  for _ in $(seq 1 60); do
    $SUDO docker info >/dev/null 2>&1 && break
    sleep 1
  done
  $SUDO docker info >/dev/null 2>&1 || { log "dockerd did not answer within 60 s; see its log" >&2; exit 1; }
fi

# --- 3. the base images ---------------------------------------------------------
have_image() { $SUDO docker image inspect "$1" >/dev/null 2>&1; }

# The archive apt already uses on this machine (deb822 or one-line sources).
archive_url() {
  local url
  url=$(grep -hs '^URIs:' /etc/apt/sources.list.d/*.sources | awk '{print $2}' | grep -v security | head -n1 || true)
  [ -n "$url" ] || url=$(grep -hs '^deb ' /etc/apt/sources.list | awk '{print $2}' | grep -v security | head -n1 || true)
  echo "${url:-http://deb.debian.org/debian}"
}

if have_image debian:bookworm && have_image debian:bookworm-slim; then
  log "debian:bookworm and debian:bookworm-slim present"
  exit 0
fi
for tag in bookworm bookworm-slim; do
  have_image "debian:$tag" || timeout 60 $SUDO docker pull -q "debian:$tag" >/dev/null 2>&1 || true
done
if have_image debian:bookworm && have_image debian:bookworm-slim; then
  log "pulled the official debian:bookworm images"
  exit 0
fi

mirror=$(archive_url)
rootfs=$(mktemp -d /tmp/landmarc-rootfs.XXXXXX)
trap '$SUDO rm -rf "$rootfs"' EXIT
log "no registry has debian:bookworm: building it with debootstrap from $mirror"
$SUDO debootstrap --variant=minbase bookworm "$rootfs" "$mirror" >/tmp/landmarc-debootstrap.log 2>&1 ||
  { log "debootstrap failed, see /tmp/landmarc-debootstrap.log" >&2; exit 1; }
# What the official slim image leaves out: the package cache, documentation
# and manual pages. apt in the image then fetches fresh lists as usual.
$SUDO rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/var/cache/apt/*.bin \
  "$rootfs"/var/cache/apt/archives/*.deb
$SUDO tar -C "$rootfs" -c . | $SUDO docker import - debian:bookworm >/dev/null
# The slim variant, as the official one: no manual pages, info or
# translations now, and dpkg told to leave them out of later installs too.
$SUDO rm -rf "$rootfs"/usr/share/man/* "$rootfs"/usr/share/info/* "$rootfs"/usr/share/locale/*
printf '%s\n' 'path-exclude /usr/share/man/*' 'path-exclude /usr/share/info/*' \
  'path-exclude /usr/share/locale/*' 'path-include /usr/share/locale/locale.alias' |
  $SUDO tee "$rootfs/etc/dpkg/dpkg.cfg.d/landmarc-slim" >/dev/null
$SUDO tar -C "$rootfs" -c . | $SUDO docker import - debian:bookworm-slim >/dev/null
log "made debian:bookworm and debian:bookworm-slim ($($SUDO docker image inspect -f '{{.Size}}' debian:bookworm-slim | awk '{printf "%.0f MB", $1/1e6}') slim)"
