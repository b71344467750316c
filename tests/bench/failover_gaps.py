#!/usr/bin/env python3
"""Gaps in the location stream across locator failovers and planned swaps,
as an independent subscriber sees them.

The simulated RSSI testbed runs at 60x real time with 15 s windows (a new
estimate of every tag every 0.25 s). A primary (strength 10) and a hot
standby (strength 5) locate every tag. KILLS times: wait until every tag
comes from the primary, kill -9 it, and restart it once the standby owns
every tag. Then SWAPS planned swaps with `landmarc swap-locator`, each to a
new instance. For each event the figure is the largest gap between two
consecutive estimates of one tag around it; duplicates are windows that
reached the subscriber twice.

usage: failover_gaps.py --build build [--kills 20] [--swaps 5]
"""
import argparse
import csv
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
QOS = os.path.join(ROOT, "deploy", "qos", "landmarc_qos.xml")
SITE = os.path.join(ROOT, "deploy", "sites", "paper-standard-rssi.json")


def mono_ns():
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def arrivals(path):
    out = []
    with open(path) as f:
        for row in csv.DictReader(f):
            if row.get("locator_id") is not None:
                out.append((int(row["mono_ns"]), row["tag_id"], int(row["stamp_ns"]),
                            row["locator_id"]))
    return out


def newest_by_tag(path):
    newest = {}
    for mono, tag, _, loc in arrivals(path):
        newest[tag] = loc
    return newest


def wait_all_from(path, tags, locator, timeout=60):
    deadline = time.time() + timeout
    while time.time() < deadline:
        n = newest_by_tag(path)
        if all(n.get(t) == locator for t in tags):
            return True
        time.sleep(0.1)
    return False


def largest_gap(rows, frm, to):
    """Largest gap (s) between consecutive estimates of one tag, for estimates arriving in [frm, to)."""
    by = {}
    for mono, tag, _, _ in rows:
        by.setdefault(tag, []).append(mono)
    gap = 0
    for monos in by.values():
        for a, b in zip(monos, monos[1:]):
            if frm <= b < to:
                gap = max(gap, (b - a) / 1e9)
    return gap


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build", required=True)
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--swaps", type=int, default=5)
    args = ap.parse_args()
    bin_dir = os.path.join(args.build, "bin")
    recorder = os.path.join(args.build, "tests", "integration", "location_recorder")
    cli = os.path.join(args.build, "tools", "landmarc")
    out = tempfile.mkdtemp(prefix="landmarc-failover-")
    domain = str(40 + os.getpid() % 150)
    common = ["--site", SITE, "--domain", domain, "--qos-profiles", QOS]
    logs = []

    def start(exe, name, extra):
        log = open(os.path.join(out, f"{name}-{len(logs)}.log"), "w")
        logs.append(log)
        return subprocess.Popen([os.path.join(bin_dir, exe)] + common + ["--id", name] + extra,
                                stdout=log, stderr=subprocess.STDOUT)

    with open(SITE) as f:
        import json
        tags = [t["id"] for t in json.load(f)["tracking_tags"]]
    arr = os.path.join(out, "arrivals.csv")
    procs = [start("landmarc-aggregator", "agg", ["--window", "15"])]
    primary = start("landmarc-locator", "primary", ["--strength", "10"])
    procs.append(start("landmarc-locator", "standby", ["--strength", "5"]))
    rec = subprocess.Popen([recorder, "--domain", domain, "--qos-profiles", QOS, "--out",
                            os.path.join(out, "rec.csv"), "--arrivals", arr, "--timeout", "3600"],
                           stdout=open(os.path.join(out, "recorder.log"), "w"),
                           stderr=subprocess.STDOUT)
    time.sleep(1.5)
    procs.append(start("landmarc-gateway", "gw", ["--source", "sim", "--speed", "60"]))
    kills, swaps, duplicates = [], [], 0
    try:
        for i in range(args.kills):
            if not wait_all_from(arr, tags, "primary"):
                sys.exit(f"failover_gaps: the primary never owned every tag (kill {i + 1})")
            time.sleep(1 + random.random())
            t = mono_ns()
            primary.send_signal(signal.SIGKILL)
            primary.wait()
            if not wait_all_from(arr, tags, "standby", 10):
                sys.exit(f"failover_gaps: the standby did not take over (kill {i + 1})")
            time.sleep(1)
            kills.append(largest_gap(arrivals(arr), t, mono_ns()))
            print(f"kill {i + 1}: largest gap {kills[-1] * 1000:.0f} ms", flush=True)
            primary = start("landmarc-locator", "primary", ["--strength", "10"])
        old = "primary"
        for i in range(args.swaps):
            if not wait_all_from(arr, tags, old):
                sys.exit(f"failover_gaps: '{old}' never owned every tag before swap {i + 1}")
            time.sleep(1)
            new = f"swapped-{i + 1}"
            t = mono_ns()
            r = subprocess.run([cli, "swap-locator", "--site", SITE, "--domain", domain,
                                "--qos-profiles", QOS, "--old", old, "--new", new, "--log",
                                os.path.join(out, f"{new}.log")], capture_output=True, text=True)
            # The new locator outlives the command, also when the command
            # fails after starting it (e.g. windows seen twice): stop it too.
            m = re.search(r"\(pid (\d+)\)", r.stdout)
            if m:
                procs.append(int(m.group(1)))
            if r.returncode != 0:
                sys.exit(f"failover_gaps: swap {i + 1} failed:\n{r.stdout}{r.stderr}")
            time.sleep(1)
            swaps.append(largest_gap(arrivals(arr), t, mono_ns()))
            duplicates += int(re.search(r"from both: (\d+)", r.stdout).group(1))
            print(f"swap {i + 1} ({old} -> {new}): largest gap {swaps[-1] * 1000:.0f} ms",
                  flush=True)
            old = new
    finally:
        for p in procs + [primary]:
            try:
                if isinstance(p, int):
                    os.kill(p, signal.SIGTERM)
                else:
                    p.send_signal(signal.SIGTERM)
            except (ProcessLookupError, OSError):
                pass
        rec.send_signal(signal.SIGTERM)
        rec.wait()
    rows = arrivals(arr)
    by = {}
    for mono, tag, _, _ in rows:
        by.setdefault(tag, []).append(mono)
    normal = statistics.median((b - a) / 1e9 for m in by.values() for a, b in zip(m, m[1:]))
    print(f"normal update interval (median gap): {normal * 1000:.0f} ms")
    if kills:
        print(f"failover after kill -9 over {len(kills)} kills: largest gap per kill p50 "
              f"{statistics.median(kills) * 1000:.0f} ms, max {max(kills) * 1000:.0f} ms "
              f"(bound: 1 s + update interval)")
    if swaps:
        print(f"planned swap over {len(swaps)} swaps: largest gap p50 "
              f"{statistics.median(swaps) * 1000:.0f} ms, max {max(swaps) * 1000:.0f} ms "
              f"(bound: update interval + 100 ms); windows seen twice by swap-locator: "
              f"{duplicates}")
    print(f"logs in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
