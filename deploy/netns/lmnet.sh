#!/usr/bin/env bash
# A private network of Linux network namespaces, one per "host": a switch
# namespace holds a bridge, each host namespace is joined to it by a veth pair
# and has its own address 10.213.<net>.<10+i>/24 on eth0, as separate
# containers or machines would. Nothing is added to the caller's namespace.
#
#   lmnet.sh up NAME HOSTS [--net N] [--no-multicast]
#   lmnet.sh exec NAME I COMMAND...        run COMMAND in host I (1-based)
#   lmnet.sh addr NAME I                   print host I's address
#   lmnet.sh down NAME                     remove every namespace of NAME
#
# Namespaces: NAME-sw (the bridge) and NAME-h1 .. NAME-hHOSTS. With
# --no-multicast the switch forwards no multicast frame (bridge ports with
# mcast_flood off) and the host interfaces have multicast off and no multicast
# route, so SPDP multicast discovery cannot work (the discovery server's case).
# Sourcing the file instead gives the functions lmnet_up, lmnet_exec,
# lmnet_addr, lmnet_down. Needs root and iproute2.
set -euo pipefail

lmnet_addr() {  # NAME I
  local net
  net=$(cat "/run/lmnet/$1.net" 2>/dev/null || echo 213)
  echo "10.213.$net.$((10 + $2))"
}

lmnet_down() {  # NAME
  local ns
  for ns in $(ip netns list 2>/dev/null | awk '{print $1}'); do
    case "$ns" in "$1-sw" | "$1-h"[0-9]*) ip netns del "$ns" 2>/dev/null || true ;; esac
  done
  rm -f "/run/lmnet/$1.net"
}

lmnet_up() {  # NAME HOSTS [--net N] [--no-multicast]
  local name=$1 hosts=$2 net=213 multicast=1
  shift 2
  while [ $# -gt 0 ]; do
    case "$1" in
      --net) net=$2; shift 2 ;;
      --no-multicast) multicast=0; shift ;;
      *) echo "lmnet: unknown option '$1'" >&2; return 2 ;;
    esac
  done
  [ "$(id -u)" -eq 0 ] || { echo "lmnet: needs root (ip netns)" >&2; return 1; }
  lmnet_down "$name"
  mkdir -p /run/lmnet
  echo "$net" >"/run/lmnet/$name.net"
  local sw="$name-sw" i ns addr
  ip netns add "$sw"
  ip -n "$sw" link set lo up
  ip -n "$sw" link add br0 type bridge
  # Forward multicast at once: no IGMP snooping state to wait for.
  ip -n "$sw" link set br0 type bridge mcast_snooping 0 2>/dev/null || true
  ip -n "$sw" link set br0 up
  for i in $(seq 1 "$hosts"); do
    ns="$name-h$i"
    addr=$(lmnet_addr "$name" "$i")
    ip netns add "$ns"
    ip link add eth0 netns "$ns" type veth peer name "p$i" netns "$sw"
    ip -n "$sw" link set "p$i" master br0
    # A network without multicast (as many clouds are): the switch floods no
    # multicast frame to this port.
    [ $multicast -eq 1 ] || ip -n "$sw" link set "p$i" type bridge_slave mcast_flood off
    ip -n "$sw" link set "p$i" up
    ip -n "$ns" link set lo up
    ip -n "$ns" addr add "$addr/24" dev eth0
    if [ $multicast -eq 1 ]; then
      ip -n "$ns" link set eth0 up
      ip -n "$ns" route add 224.0.0.0/4 dev eth0
    else
      ip -n "$ns" link set eth0 multicast off
      ip -n "$ns" link set eth0 up
    fi
  done
}

lmnet_exec() {  # NAME I COMMAND...
  local name=$1 i=$2
  shift 2
  ip netns exec "$name-h$i" "$@"
}

if [ "${BASH_SOURCE[0]}" = "$0" ]; then
  cmd=${1:-}
  shift || true
  case "$cmd" in
    up) lmnet_up "$@" ;;
    down) lmnet_down "$@" ;;
    # Replaces this shell, so that the caller's $! is the command itself.
    exec) exec ip netns exec "$1-h$2" "${@:3}" ;;
    addr) lmnet_addr "$@" ;;
    *) awk 'NR > 1 && !/^#/ {exit} NR > 1 {sub(/^# ?/, ""); print}' "$0"; exit 2 ;;
  esac
fi
