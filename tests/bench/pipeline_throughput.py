#!/usr/bin/env python3
"""Sustained throughput of gateway -> aggregator -> locator(s), with loss
accounting and each service's peak memory, for 1, 2, ... locator shards; and
Eclipse Cyclone DDS's ddsperf with 64-byte samples on the same machine, so
that our rate reads as a ratio of what the machine's DDS can do.

The gateway replays READINGS as fast as it can (--speed max, 4096 detections
per sample); the aggregator closes tumbling windows; the locators (--shard
i/N) estimate every tracking tag. The figure is

    detections published by the gateway
    / (last estimate published by any locator - first batch at the aggregator)

and it counts only when nothing was lost: every detection the gateway
published was received by the aggregator (none late, no batch missing), and
every tag vector the aggregator published was estimated by its shard.

usage: pipeline_throughput.py --build build --site deploy/sites/warehouse.json \
           --readings /tmp/wh.csv --window 4 [--shards 1,2,3] [--ddsperf-seconds 10]
(make the readings with: build/tools/landmarc simulate --site deploy/sites/warehouse.json
 --duration 8 --seed 1 --readings /tmp/wh.csv --truth /tmp/wh-truth.csv)
"""
import argparse
import datetime
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request

QOS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "deploy", "qos",
                   "landmarc_qos.xml")


def metric(port, name):
    """Sum of every sample of the Prometheus metric `name` on localhost:port."""
    try:
        text = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=2).read().decode()
    except OSError:
        return None
    total = 0.0
    for line in text.splitlines():
        if line.startswith(name + "{") or line.startswith(name + " "):
            total += float(line.rsplit(" ", 1)[1])
    return total


def stage_table(port):
    """{stage: (seconds, items)} from landmarc_stage_*_total on localhost:port."""
    try:
        text = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=2).read().decode()
    except OSError:
        return {}
    out = {}
    for line in text.splitlines():
        m = re.match(r'landmarc_stage_(seconds|items)_total\{.*stage="([a-z_]+)".*\} (\S+)', line)
        if m:
            secs, items = out.get(m.group(2), (0.0, 0.0))
            if m.group(1) == "seconds":
                secs = float(m.group(3))
            else:
                items = float(m.group(3))
            out[m.group(2)] = (secs, items)
    return out


def exited(pid):
    """True once the child has exited (a zombie, not yet reaped)."""
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0] == "Z"


def stop_line(log):
    with open(log) as f:
        lines = [l for l in f if "stopped:" in l]
    if not lines:
        sys.exit(f"pipeline_throughput: no stop line in {log}")
    return lines[-1]


def number(pattern, text, what):
    m = re.search(pattern, text)
    if not m:
        sys.exit(f"pipeline_throughput: cannot find {what} in: {text.strip()}")
    return float(m.group(1))


def log_time(path, needle):
    """Time of day (seconds) of the first log line of `path` containing `needle`."""
    with open(path) as f:
        for line in f:
            if needle in line:
                h, m, sec = line.split(" ", 1)[0].split(":")
                return int(h) * 3600 + int(m) * 60 + float(sec)
    return None


def time_of_day(epoch_s):
    t = datetime.datetime.fromtimestamp(epoch_s)
    return t.hour * 3600 + t.minute * 60 + t.second + t.microsecond / 1e6


def stages(out, last_estimate):
    """Where the wall time goes, from the services' own log lines: the gateway
    publishing the file, the aggregator consuming it to the end of stream,
    the locators finishing the estimates after that."""
    gw_start = log_time(os.path.join(out, "gw.log"), "replaying")
    gw_end = log_time(os.path.join(out, "gw.log"), "end of stream announced")
    agg_end = log_time(os.path.join(out, "agg.log"), "end of stream from gateway")
    if None in (gw_start, gw_end, agg_end):
        return None
    return {"gateway_publish_s": gw_end - gw_start, "aggregator_done_s": agg_end - gw_start,
            "locator_after_aggregator_s": time_of_day(last_estimate) - agg_end}


def run_once(args, shards, domain, out):
    bin_dir = os.path.join(args.build, "bin")
    common = ["--site", args.site, "--domain", str(domain), "--qos-profiles", args.qos or QOS]
    base_port = 19000 + (domain % 50) * 20
    procs = {}

    def start(name, exe, extra, port):
        log = open(os.path.join(out, f"{name}.log"), "w")
        procs[name] = (subprocess.Popen([os.path.join(bin_dir, exe)] + common + extra +
                                        ["--id", name, "--http-port", str(port)],
                                        stdout=log, stderr=subprocess.STDOUT), port, log)

    start("agg", "landmarc-aggregator", ["--window", str(args.window)], base_port)
    if args.monitor:
        start("mon", "landmarc-monitor", ["--window", str(args.window)], base_port + 9)
    for i in range(shards):
        start(f"loc{i}", "landmarc-locator",
              ["--shard", f"{i}/{shards}"] + (["--algorithm", args.algorithm] if args.algorithm
                                              else []) + args.locator_arg, base_port + 1 + i)
    time.sleep(2)
    start("gw", "landmarc-gateway", ["--source", "replay", "--readings", args.readings,
                                     "--speed", "max", "--batch-size", "4096",
                                     "--wait-readers", "2" if args.monitor else "1"],
          base_port + 10)
    rss = {}

    def reap(name):
        # wait4 gives the child's own peak resident set (KiB on Linux).
        _, status, usage = os.wait4(procs[name][0].pid, 0)
        procs[name][0].returncode = os.waitstatus_to_exitcode(status)
        rss[name] = usage.ru_maxrss / 1024
        return procs[name][0].returncode

    def fail_if_one_died():
        # A service that exits early (a QoS it refuses, a bad flag) would
        # leave the gateway waiting for its readers for ever: stop them all
        # and name the log instead.
        for name, (p, _, _) in procs.items():
            if name != "gw" and exited(p.pid):
                code = reap(name)
                for other, (q, _, _) in procs.items():
                    if other != name and q.returncode is None:
                        q.kill()
                        q.wait()
                sys.exit(f"pipeline_throughput: {name} exited early with code {code}, "
                         f"see {out}/{name}.log")

    gw_stages = {}
    while not exited(procs["gw"][0].pid):
        fail_if_one_died()
        gw_stages = stage_table(procs["gw"][1]) or gw_stages
        time.sleep(0.2)
    if reap("gw") != 0:
        sys.exit(f"pipeline_throughput: the gateway failed, see {out}/gw.log")
    # The locators are done when their estimate counters stop moving.
    last, still_since = None, time.time()
    while time.time() - still_since < 3:
        fail_if_one_died()
        now = tuple(metric(procs[f"loc{i}"][1], "landmarc_estimates_total") for i in range(shards))
        if now != last:
            last, still_since = now, time.time()
        time.sleep(0.5)
    stage_times = {name: stage_table(port) for name, (_, port, _) in procs.items() if name != "gw"}
    for name, (p, _, _) in procs.items():
        if name != "gw":
            p.send_signal(signal.SIGTERM)
    killed = []
    for name, (p, _, log) in procs.items():
        if name != "gw":
            # Fast DDS can take minutes to tear down a writer holding 100,000
            # instances while a heartbeat walks them; that is after the
            # figures, so it is cut short and reported.
            deadline = time.time() + args.stop_timeout
            while not exited(p.pid):
                if time.time() >= deadline:
                    p.kill()
                    killed.append(name)
                    break
                time.sleep(0.2)
            reap(name)
        log.close()

    with open(os.path.join(out, "gw.log")) as f:
        gw_text = f.read()
    published = number(r"end of stream announced after (\d+) detections", gw_text, "gateway count")
    agg = stop_line(os.path.join(out, "agg.log"))
    agg_in = number(r"stopped: (\d+) detections", agg, "aggregator detections")
    late = number(r"(\d+) late", agg, "late")
    missing = number(r"(\d+) missing batches", agg, "missing batches")
    vectors = number(r"(\d+) tag vectors out", agg, "tag vectors")
    first = number(r"first batch at wall ([0-9.]+) s", agg, "first batch time")
    agg_rss = number(r"peak RSS (\d+) KiB", agg, "aggregator RSS")
    estimates, last_estimate, loc_rss, loc_vectors_ok = 0, 0.0, [], True
    for i in range(shards):
        loc = stop_line(os.path.join(out, f"loc{i}.log"))
        estimates += number(r"(\d+) estimates published", loc, "estimates")
        last_estimate = max(last_estimate, number(r"last estimate at wall ([0-9.]+) s", loc, "time"))
        loc_rss.append(number(r"peak RSS (\d+) KiB", loc, "locator RSS"))
        loc_vectors_ok &= number(r"\((\d+) vectors", loc, "locator vectors") == vectors
    lost = (published - agg_in) + late + missing + (vectors - estimates)
    seconds = last_estimate - first
    return {
        "shards": shards, "published": published, "estimates": estimates, "vectors": vectors,
        "lost": lost if loc_vectors_ok else float("nan"), "seconds": seconds,
        "rate": published / seconds if seconds > 0 else 0, "agg_rss_mb": agg_rss / 1024,
        "loc_rss_mb": max(loc_rss) / 1024, "rss": rss, "stages": stages(out, last_estimate),
        "stage_times": dict(stage_times, gw=gw_stages), "killed": killed,
    }


def ddsperf(seconds):
    exe = shutil.which("ddsperf")
    if not exe:
        return None
    pub = subprocess.Popen([exe, f"-D{seconds}", "pub", "size", "64"], stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    sub = subprocess.run([exe, f"-D{seconds}", "sub"], capture_output=True, text=True,
                         timeout=seconds + 20)
    pub.wait(timeout=30)
    rates = [float(m) for m in re.findall(r"size 64 .* rate ([0-9.]+) kS/s", sub.stdout)]
    # The first seconds include discovery; the steady rate is the median of the rest.
    rates = sorted(rates[2:] or rates)
    return rates[len(rates) // 2] * 1000 if rates else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build", required=True)
    ap.add_argument("--site", required=True)
    ap.add_argument("--readings", help="readings CSV to replay (or --simulate)")
    ap.add_argument("--simulate", type=float, metavar="SECONDS",
                    help="make the readings first: this much site time of the site, seed 1")
    ap.add_argument("--window", type=float, required=True)
    ap.add_argument("--shards", default="1")
    ap.add_argument("--ddsperf-seconds", type=int, default=10)
    ap.add_argument("--stop-timeout", type=float, default=30,
                    help="seconds a service may take to stop after SIGTERM before it is killed")
    ap.add_argument("--algorithm", help="the locators' --algorithm (default: the site's, else "
                    "landmarc)")
    ap.add_argument("--locator-arg", action="append", default=[],
                    help="one more argument for every locator (repeat it), e.g. "
                         "--locator-arg=--writers=1")
    ap.add_argument("--qos", help="QoS profiles file for every service (default: "
                                  "deploy/qos/landmarc_qos.xml)")
    ap.add_argument("--monitor", action="store_true",
                    help="run the accuracy monitor too (its memory; it reads readings as well)")
    args = ap.parse_args()
    out = tempfile.mkdtemp(prefix="landmarc-throughput-")
    if args.simulate:
        args.readings = os.path.join(out, "readings.csv")
        subprocess.run([os.path.join(args.build, "tools", "landmarc"), "simulate", "--site",
                        args.site, "--duration", str(args.simulate), "--seed", "1", "--readings",
                        args.readings, "--truth", os.path.join(out, "truth.csv")], check=True,
                       stdout=subprocess.DEVNULL)
    if not args.readings:
        ap.error("give --readings FILE or --simulate SECONDS")
    results = []
    for n in [int(x) for x in args.shards.split(",")]:
        run_dir = os.path.join(out, f"shards-{n}")
        os.makedirs(run_dir)
        r = run_once(args, n, 40 + (os.getpid() + n) % 150, run_dir)
        results.append(r)
        print(f"{n} locator shard(s): {r['published']:.0f} detections -> {r['vectors']:.0f} tag "
              f"vectors -> {r['estimates']:.0f} estimates in {r['seconds']:.2f} s = "
              f"{r['rate']:,.0f} detections/s end to end, lost {r['lost']:.0f}; peak RSS "
              f"aggregator {r['agg_rss_mb']:.0f} MB, locator {r['loc_rss_mb']:.0f} MB; every "
              f"process: " + ", ".join(f"{k} {v:.0f} MB" for k, v in r["rss"].items()),
              flush=True)
        if r["stages"]:
            st = r["stages"]
            print(f"  stages: the gateway publishes the file in {st['gateway_publish_s']:.2f} s; "
                  f"the aggregator has consumed it {st['aggregator_done_s']:.2f} s after the "
                  f"gateway started; the last estimate comes "
                  f"{st['locator_after_aggregator_s']:.2f} s after that", flush=True)
        for name, table in sorted(r["stage_times"].items()):
            if table:
                # The gateway exits at the end of its stream: its figures
                # are from the last scrape before, so they may fall short.
                what = " (last scrape before it exited)" if name == "gw" else ""
                print(f"  {name} stages{what} (s / items): " + ", ".join(
                    f"{st} {secs:.3f} / {items:.0f}" for st, (secs, items) in table.items()),
                    flush=True)
        if r["killed"]:
            print(f"  killed after {args.stop_timeout:.0f} s of teardown: {', '.join(r['killed'])}")
    perf = ddsperf(args.ddsperf_seconds) if args.ddsperf_seconds > 0 else None
    if perf:
        print(f"ddsperf (Cyclone DDS), 64-byte samples, one publisher to one subscriber: "
              f"{perf:,.0f} samples/s")
        for r in results:
            print(f"  {r['shards']} shard(s): our detections/s = {r['rate'] / perf:.2f} x "
                  f"ddsperf's 64-byte samples/s")
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())} (1, 5, 15 min) "
          f"on {os.cpu_count()} cores")
    print(f"logs in {out}")
    return 0 if all(r["lost"] == 0 for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
