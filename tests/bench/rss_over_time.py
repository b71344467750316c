#!/usr/bin/env python3
"""Resident memory of every service of `landmarc up` over a long run: starts
`landmarc up --plain` with the given arguments, samples each child's VmRSS
every --every seconds for --minutes, prints one row per sample and, at the
end, each service's first, peak and last RSS and the growth over the second
half of the run (a service that keeps growing shows it there).

usage: rss_over_time.py --build build --minutes 10 -- --site deploy/sites/warehouse.json --speed 1
"""
import argparse
import os
import subprocess
import sys
import time


def children(pid):
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(c) for c in f.read().split()]
    except OSError:
        return []


def rss_kib(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def name_of(pid):
    try:
        with open(f"/proc/{pid}/comm") as f:
            return f.read().strip()
    except OSError:
        return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build", required=True)
    ap.add_argument("--minutes", type=float, default=10)
    ap.add_argument("--every", type=float, default=20)
    ap.add_argument("up_args", nargs=argparse.REMAINDER)
    args = ap.parse_args()
    up_args = [a for a in args.up_args if a != "--"]
    seconds = args.minutes * 60
    cmd = [os.path.join(args.build, "tools", "landmarc"), "up", "--plain", "--run-for",
           str(seconds + 5)] + up_args
    up = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    start = time.time()
    samples = {}  # service -> [(t, KiB)]
    while time.time() - start < seconds and up.poll() is None:
        time.sleep(args.every)
        t = time.time() - start
        row = {}
        for c in children(up.pid):
            name, kib = name_of(c), rss_kib(c)
            if name and kib:
                row[name] = kib
                samples.setdefault(name, []).append((t, kib))
        print(f"{t:6.0f} s  " + "  ".join(f"{n} {k / 1024:.0f} MB" for n, k in sorted(row.items())),
              flush=True)
    # Growth without bound shows as a service still growing at the end: the
    # change over the second half and over the last quarter of the run.
    print("| service | first sample | peak | at the end | change over the second half "
          "| over the last quarter |")
    print("|---|---|---|---|---|---|")
    for name, rows in sorted(samples.items()):
        end = rows[-1][0]
        half = [k for t, k in rows if t >= end / 2]
        quarter = [k for t, k in rows if t >= end * 3 / 4]
        print(f"| {name} | {rows[0][1] / 1024:.0f} MB ({rows[0][0]:.0f} s) | "
              f"{max(k for _, k in rows) / 1024:.0f} MB | {rows[-1][1] / 1024:.0f} MB | "
              f"{(half[-1] - half[0]) / 1024:+.1f} MB | {(quarter[-1] - quarter[0]) / 1024:+.1f} MB |")
    sys.stdout.flush()
    # --run-for stops `landmarc up` by itself; one that does not is a fault.
    try:
        up.wait(timeout=120)
    except subprocess.TimeoutExpired:
        print("landmarc up did not stop within 120 s after --run-for; killed it", file=sys.stderr)
        up.kill()
        up.wait()
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
