#!/usr/bin/env python3
"""Updates per second the running location hub stores when fed the warehouse
stream over DDS: a real landmarc-hub process with an SQLite history in a
temporary folder, hub_stream_publisher publishing on landmarc/locations at
each --rates rate (samples per second), and the hub's own counters read from
its /metrics endpoint. For each rate it prints what was published, what the
hub stored (landmarc_detections_out_total) and over how long, and what it
counted as stale or dropped; "stored/s" is the stored count over the time
from the first to the last stored batch.

usage: hub_throughput.py --hub build/services/location_hub/landmarc-hub
           --publisher build/tests/bench/hub_stream_publisher
           --qos deploy/qos/landmarc_qos.xml --site deploy/sites/warehouse.json
           [--tags 100000] [--updates 200000] [--rates 12821,25000,50000]
Progress every 10 s; a run whose delivery stalls is stopped after four times
the stream's own length plus a minute, and counts as failed.
Exit 0 when every run stored everything published, 1 otherwise.
"""
import argparse
import os
import pathlib
import re
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request


sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "support"))
from free_port import free_port  # noqa: E402


def metrics(port):
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=2) as r:
            text = r.read().decode()
    except OSError:
        return None
    out = {}
    for name in ("landmarc_detections_in_total", "landmarc_detections_out_total",
                 "landmarc_hub_batches_total"):
        m = re.search(rf"^{name}(?:{{[^}}]*}})? ([0-9.e+]+)$", text, re.M)
        out[name] = float(m.group(1)) if m else 0.0
    out["rejected"] = sum(float(v) for v in re.findall(
        r'^landmarc_detections_rejected_total\{[^}]*\} ([0-9.e+]+)$', text, re.M))
    return out


def run(args, rate, domain, workdir):
    port = free_port()
    env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=args.qos)
    db = os.path.join(workdir, f"hub-{int(rate)}.db")
    log = open(os.path.join(workdir, f"hub-{int(rate)}.log"), "w")
    hub = subprocess.Popen([args.hub, "--site", args.site, "--domain", str(domain), "--qos-profiles",
                            args.qos, "--id", "bench", "--db", db, "--http-port", str(port)],
                           env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.time() + 30
        while metrics(port) is None:
            if hub.poll() is not None or time.time() > deadline:
                raise RuntimeError(f"the hub did not start (see {log.name})")
            time.sleep(0.2)
        samples = []
        pub = subprocess.Popen([args.publisher, str(domain), str(args.tags), str(args.updates),
                                str(rate)], env=env, stdout=subprocess.PIPE, text=True)
        start = last_change = last_progress = time.time()
        # A stalled delivery ends the run instead of the benchmark: four times
        # the stream's own length, plus a minute.
        deadline = start + 4 * args.updates / rate + 60
        timed_out = False
        while True:
            m = metrics(port)
            now = time.time()
            if m and (not samples or m["landmarc_detections_out_total"] !=
                      samples[-1][1]["landmarc_detections_out_total"]):
                samples.append((now, m))
                last_change = now
            if m and now - last_progress >= 10:
                print(f"  {now - start:5.0f} s: hub received "
                      f"{m['landmarc_detections_in_total']:.0f}, stored "
                      f"{m['landmarc_detections_out_total']:.0f}", flush=True)
                last_progress = now
            done = pub.poll() is not None
            if done and (m and m["landmarc_detections_out_total"] + m["rejected"] >= args.updates
                         or now - last_change > 5):
                break
            if now > deadline:
                timed_out = True
                pub.kill()
                pub.wait()
                break
            time.sleep(0.1)
        published = pub.stdout.read().strip()
        if timed_out:
            published = f"publisher stopped after {deadline - start:.0f} s, not done"
        elif pub.returncode != 0:
            raise RuntimeError(f"hub_stream_publisher failed ({pub.returncode})")
        if not samples:
            print(f"rate {rate:>8.0f}/s: {published}; the hub stored nothing", flush=True)
            return False
        final = samples[-1][1]
        stored = final["landmarc_detections_out_total"]
        first = next(t for t, m in samples if m["landmarc_detections_out_total"] > 0)
        span = samples[-1][0] - first
        rate_stored = stored / span if span > 0 else float("nan")
        print(f"rate {rate:>8.0f}/s: {published}; hub received "
              f"{final['landmarc_detections_in_total']:.0f}, stored {stored:.0f} in "
              f"{final['landmarc_hub_batches_total']:.0f} batches over {span:.2f} s = "
              f"{rate_stored:.0f} stored/s, {final['rejected']:.0f} stale or dropped", flush=True)
        return stored == args.updates
    finally:
        hub.send_signal(signal.SIGTERM)
        try:
            hub.wait(20)
        except subprocess.TimeoutExpired:
            hub.kill()
        log.close()


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hub", required=True)
    p.add_argument("--publisher", required=True)
    p.add_argument("--qos", required=True)
    p.add_argument("--site", required=True)
    p.add_argument("--tags", type=int, default=100000)
    p.add_argument("--updates", type=int, default=200000)
    p.add_argument("--rates", default="12821,25000,50000")
    p.add_argument("--domain", type=int, default=77)
    args = p.parse_args()
    print(f"warehouse stream over DDS: {args.tags} tags, {args.updates} updates per run, "
          f"hub with SQLite (default batching)", flush=True)
    ok = True
    with tempfile.TemporaryDirectory(prefix="hub-throughput-") as workdir:
        for rate in (float(r) for r in args.rates.split(",")):
            ok = run(args, rate, args.domain, workdir) and ok
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
