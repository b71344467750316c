#!/usr/bin/env python3
"""The location hub as a real process over real DDS and real sockets: a test
publisher writes LocationEstimates with known positions on landmarc/locations,
a WebSocket client (python3-websockets) subscribes to location_updates and
fence_events, and REST calls check the history, the fences and the access
control. Then the hub is killed with SIGKILL and restarted: every location
the WebSocket reported (the hub reports only what is stored) is still there.

usage: test_hub.py HUB FIX_PUBLISHER QOS_FILE
"""
import asyncio
import json
import os
import pathlib
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import unittest
from datetime import datetime
import urllib.error
import urllib.request

import websockets
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "support"))
from own_domain import own_domain  # noqa: E402

HUB = PUBLISHER = QOS = None  # from the command line
DOMAIN = str(own_domain())
WRITE_TOKEN = "write-token-0123456789abcdef"
READ_TOKEN = "read-token-0123456789abcdef"

SITE = {
    "name": "hub-test",
    "signal": "RSSI_DBM",
    "readers": [{"id": "r1", "position": {"x": 0, "y": 0, "z": 0}}],
    "reference_tags": [{"id": "ref1", "position": {"x": 1, "y": 1, "z": 0}}],
    "tracking_tags": [{"id": "walker"}, {"id": "parked"}, {"id": "kept"}],
    "zones": [{
        "id": "room",
        "name": "Room",
        "polygon": [{"x": 0, "y": 0}, {"x": 4, "y": 0}, {"x": 4, "y": 4}, {"x": 0, "y": 4}],
        "tolerance_m": 0.3,
    }],
}


def wait_for(predicate, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


class Hub:
    """One landmarc-hub process with its log; the API port read from the log."""

    def __init__(self, workdir, name, db="hub.sqlite", extra=(), site="site.json"):
        self.log_path = os.path.join(workdir, f"{name}.log")
        self.log = open(self.log_path, "w")
        env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=QOS)
        self.proc = subprocess.Popen(
            [HUB, "--site", os.path.join(workdir, site), "--domain", DOMAIN,
             "--qos-profiles", QOS, "--id", name, "--db", os.path.join(workdir, db),
             "--http-port", "0", "--token-file", os.path.join(workdir, "write.tokens"),
             "--read-token-file", os.path.join(workdir, "read.tokens"), "--batch-ms", "50",
             "--max-body", "4096", "--cors-origin", "http://localhost:8080", *extra],
            stdout=self.log, stderr=subprocess.STDOUT, cwd=workdir, env=env)
        match = wait_for(lambda: self.poll_port(), 30, "the hub's API line")
        self.port = int(match)

    def poll_port(self):
        if self.proc.poll() is not None:
            raise AssertionError(f"hub exited with {self.proc.returncode}:\n{self.text()}")
        m = re.search(r"omlox hub API on http://[^:]+:(\d+)/v2", self.text())
        return m.group(1) if m else None

    def text(self):
        with open(self.log_path) as f:
            return f.read()

    def stop(self, sig=signal.SIGTERM):
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            self.proc.wait(timeout=20)
        self.log.close()
        return self.proc.returncode


def request(hub, method, path, body=None, token=READ_TOKEN, raw=None):
    data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
    req = urllib.request.Request(f"http://127.0.0.1:{hub.port}{path}", data=data, method=method)
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    if data is not None:
        req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            text = r.read().decode()
            return r.status, (json.loads(text) if text and r.headers.get_content_type() ==
                              "application/json" else text)
    except urllib.error.HTTPError as e:
        text = e.read().decode()
        try:
            return e.code, json.loads(text)
        except ValueError:
            return e.code, text


def publish(workdir, name, fixes, readers=1):
    path = os.path.join(workdir, f"{name}.csv")
    with open(path, "w") as f:
        for tag, x, y, t in fixes:
            f.write(f"{tag},{x},{y},0,{t:.3f}\n")
    env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=QOS)
    out = subprocess.run([PUBLISHER, DOMAIN, path, str(readers)], env=env, capture_output=True, text=True,
                         timeout=120)
    if out.returncode != 0:
        raise AssertionError(f"fix_publisher failed: {out.stderr}")


class Listener:
    """A WebSocket client on its own event loop thread, collecting messages."""

    def __init__(self, port, subscriptions, token=READ_TOKEN):
        import threading
        self.messages = []
        self.replies = []
        self.ready = threading.Event()
        self.stop_flag = False
        self.error = None
        self.thread = threading.Thread(target=lambda: asyncio.run(
            self.run(port, subscriptions, token)), daemon=True)
        self.thread.start()
        if not self.ready.wait(20):
            raise AssertionError(f"WebSocket subscriptions not confirmed: {self.replies}")
        if self.error:
            raise AssertionError(self.error)

    async def run(self, port, subscriptions, token):
        try:
            async with websockets.connect(
                    f"ws://127.0.0.1:{port}/v2/ws/socket",
                    extra_headers={"Authorization": f"Bearer {token}"}) as ws:
                for topic, params in subscriptions:
                    await ws.send(json.dumps({"event": "subscribe", "topic": topic,
                                              "params": params}))
                confirmed = 0
                while not self.stop_flag:
                    try:
                        text = await asyncio.wait_for(ws.recv(), 0.2)
                    except asyncio.TimeoutError:
                        continue
                    msg = json.loads(text)
                    if msg["event"] == "message":
                        self.messages.append(msg)
                    else:
                        self.replies.append(msg)
                        if msg["event"] == "subscribed":
                            confirmed += 1
                            if confirmed == len(subscriptions):
                                self.ready.set()
        except Exception as e:  # reported to the test thread
            self.error = repr(e)
            self.ready.set()

    def items(self, topic):
        return [item for m in self.messages if m["topic"] == topic for item in m["payload"]]

    def close(self):
        self.stop_flag = True
        self.thread.join(10)


class HubTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.dir = tempfile.mkdtemp(prefix="landmarc-test-hub-")
        with open(os.path.join(cls.dir, "site.json"), "w") as f:
            json.dump(SITE, f)
        with open(os.path.join(cls.dir, "write.tokens"), "w") as f:
            f.write(f"# read-write\n{WRITE_TOKEN}\n")
        with open(os.path.join(cls.dir, "read.tokens"), "w") as f:
            f.write(f"{READ_TOKEN}\n")
        cls.hub = Hub(cls.dir, "hub-a")
        cls.t0 = float(int(time.time()) - 3600)

    @classmethod
    def tearDownClass(cls):
        cls.hub.stop()
        shutil.rmtree(cls.dir, ignore_errors=True)

    def test_1_crossings_and_parked_tag(self):
        # The walker crosses the room's west and east walls twice each way
        # (0.25 m steps, 1 s apart); the parked tag sits on the east wall,
        # 0.1 m either side of it, inside the 0.3 m tolerance.
        fixes, t = [], self.t0
        xs = [-2 + 0.25 * i for i in range(33)]  # -2 .. 6
        for x in xs + xs[::-1]:
            fixes.append(("walker", x, 2.0, t))
            t += 1
        for i in range(40):
            fixes.append(("parked", 4.1 if i % 2 == 0 else 3.9, 2.0, t))
            t += 1
        ws = Listener(self.hub.port, [("location_updates", {}), ("fence_events", {}),
                                      ("location_updates", {"provider_id": "parked"})])
        try:
            publish(self.dir, "walk", fixes)
            wait_for(lambda: len(ws.items("location_updates")) >= len(fixes) + 40, 30,
                     "every location on the WebSocket")
            time.sleep(0.5)  # a late, wrong event would arrive by now
            events = ws.items("fence_events")
        finally:
            ws.close()
        walker = [(e["trackable_id"], e["fence_id"], e["event_type"]) for e in events]
        self.assertEqual(walker, [("walker", "room", "region_entry"),
                                  ("walker", "room", "region_exit"),
                                  ("walker", "room", "region_entry"),
                                  ("walker", "room", "region_exit")], events)
        # The filtered subscription got the parked tag's updates only.
        by_sub = {}
        for m in ws.messages:
            by_sub.setdefault(m["subscription_id"], []).extend(m["payload"])
        filtered = [items for items in by_sub.values()
                    if items and all(i["provider_id"] == "parked" for i in items)]
        self.assertEqual(len(filtered), 1)
        self.assertEqual(len(filtered[0]), 40)
        loc = ws.items("location_updates")[0]
        self.assertEqual(loc["position"]["type"], "Point")
        self.assertEqual(loc["crs"], "local")
        self.assertEqual(loc["provider_type"], "ibeacon")
        self.assertEqual(loc["source"], "test-locator")
        for key in ("provider_id", "timestamp_generated", "timestamp_sent", "floor"):
            self.assertIn(key, loc)

        # The same through REST: events of the fence, the history and the newest.
        status, stored = request(self.hub, "GET", "/v2/fences/room/events")
        self.assertEqual(status, 200)
        self.assertEqual([e["event_type"] for e in stored],
                         ["region_entry", "region_exit", "region_entry", "region_exit"])
        status, track = request(self.hub, "GET", "/v2/trackables/walker/locations?limit=1000")
        self.assertEqual(status, 200)
        self.assertEqual(len(track), 66)
        self.assertEqual(track[0]["position"]["coordinates"][0], -2)
        status, newest = request(self.hub, "GET", "/v2/trackables/walker/location")
        self.assertEqual((status, newest["position"]["coordinates"][0]), (200, -2))
        status, part = request(
            self.hub, "GET",
            f"/v2/trackables/walker/locations?from={self.t0 + 10}&to={self.t0 + 19.5}")
        self.assertEqual((status, len(part)), (200, 10))
        status, providers = request(self.hub, "GET", "/v2/providers")
        self.assertIn("parked", [p["id"] for p in providers])
        status, _ = request(self.hub, "GET", "/v2/providers/parked/location")
        self.assertEqual(status, 200)

    def test_2_rest_refusals(self):
        square = {"id": "dock", "region": {"type": "Polygon", "coordinates": [
            [[10, 10], [12, 10], [12, 12], [10, 12], [10, 10]]]}, "exit_tolerance": 0.2}
        # Tokens: none, unknown, read-only; a write token is needed.
        self.assertEqual(request(self.hub, "POST", "/v2/fences", square, token=None)[0], 401)
        self.assertEqual(request(self.hub, "POST", "/v2/fences", square,
                                 token="not-a-valid-token-at-all")[0], 401)
        self.assertEqual(request(self.hub, "POST", "/v2/fences", square)[0], 403)
        self.assertEqual(request(self.hub, "GET", "/v2/fences", token=None)[0], 401)
        # Bad polygons: self-intersecting, too few points, NaN, not JSON.
        bowtie = dict(square, id="bowtie", region={"type": "Polygon", "coordinates": [
            [[0, 0], [2, 2], [2, 0], [0, 2], [0, 0]]]})
        status, why = request(self.hub, "POST", "/v2/fences", bowtie, token=WRITE_TOKEN)
        self.assertEqual(status, 400, why)
        self.assertIn("polygon", why["message"])
        two = dict(square, id="two", region={"type": "Polygon", "coordinates": [[[0, 0], [1, 1]]]})
        status, why = request(self.hub, "POST", "/v2/fences", two, token=WRITE_TOKEN)
        self.assertEqual(status, 400, why)
        self.assertIn("polygon", why["message"])
        # JSON has no NaN (nor Infinity, nor 1e999): the parser refuses it
        # and says where.
        for bad in ("NaN", "Infinity", "1e999"):
            text = json.dumps(square).replace("12, 10]", f"{bad}, 10]")
            status, why = request(self.hub, "POST", "/v2/fences", raw=text.encode(),
                                  token=WRITE_TOKEN)
            self.assertEqual(status, 400, why)
            if bad == "1e999":
                self.assertIn("number out of range", why["message"])
                continue
            where = re.search(r"not valid JSON at byte (\d+)", why["message"])
            self.assertTrue(where, why)
            self.assertIn(int(where.group(1)), range(text.index(bad) + 1,
                                                     text.index(bad) + len(bad) + 1), why)
        status, why = request(self.hub, "POST", "/v2/fences", dict(square, timeout=-5),
                              token=WRITE_TOKEN)
        self.assertEqual(status, 400, why)
        self.assertIn("timeout", why["message"])
        for floor in (2 ** 32, -(2 ** 31) - 1, 2 ** 64):
            status, why = request(self.hub, "POST", "/v2/fences", dict(square, floor=floor),
                                  token=WRITE_TOKEN)
            self.assertEqual(status, 400, why)
            self.assertIn("floor", why["message"])
        status, why = request(self.hub, "POST", "/v2/fences",
                              dict(square, region={"type": "Point", "coordinates": [1, 1]},
                                   radius=-1), token=WRITE_TOKEN)
        self.assertEqual(status, 400, why)
        status, why = request(self.hub, "POST", "/v2/fences", raw=b"x" * 5000, token=WRITE_TOKEN)
        self.assertEqual(status, 413, why)
        # Unknown ids.
        for method, path in (("GET", "/v2/fences/nope"), ("DELETE", "/v2/fences/nope"),
                             ("GET", "/v2/fences/nope/events"), ("GET", "/v2/trackables/nope"),
                             ("GET", "/v2/trackables/nope/location"),
                             ("GET", "/v2/providers/nope/location")):
            token = WRITE_TOKEN if method == "DELETE" else READ_TOKEN
            self.assertEqual(request(self.hub, method, path, token=token)[0], 404, path)
        self.assertEqual(request(self.hub, "GET", "/v2/trackables/walker/locations?from=soon")[0],
                         400)
        # Create, read, change, delete.
        status, made = request(self.hub, "POST", "/v2/fences", square, token=WRITE_TOKEN)
        self.assertEqual(status, 201, made)
        self.assertEqual(request(self.hub, "POST", "/v2/fences", square, token=WRITE_TOKEN)[0],
                         409)
        status, got = request(self.hub, "GET", "/v2/zones/dock")
        self.assertEqual((status, got["exit_tolerance"]), (200, 0.2))
        status, changed = request(self.hub, "PUT", "/v2/fences/dock",
                                  dict(square, exit_tolerance=0.5), token=WRITE_TOKEN)
        self.assertEqual((status, changed["exit_tolerance"]), (200, 0.5), changed)
        self.assertEqual(request(self.hub, "DELETE", "/v2/fences/dock", token=WRITE_TOKEN)[0], 204)
        self.assertEqual(request(self.hub, "GET", "/v2/fences/dock")[0], 404)
        # Refusals are counted on /metrics.
        status, metrics = request(self.hub, "GET", "/metrics", token=None)
        self.assertEqual(status, 200)
        m = re.search(r'landmarc_connections_rejected_total\{[^}]*cause="unauthenticated"[^}]*\} (\d+)',
                      metrics)
        self.assertTrue(m and int(m.group(1)) >= 3, metrics[:2000])

    def test_2b_bad_locations_are_refused_and_counted(self):
        # Any DDS program may publish: a coordinate that is not a number and
        # a missing tag id are not stored, and the good location after is.
        t = self.t0 + 15000
        path = os.path.join(self.dir, "bad-locations.csv")
        with open(path, "w") as f:
            f.write(f"accuracy,odd,nan\naccuracy,odd,-1\naccuracy,odd,inf\n"
                    f"odd,nan,1,0,{t:.3f}\n,1,1,0,{t:.3f}\nodd,1,1,inf,{t + 1:.3f}\n"
                    f"odd,1.5,2.5,0,{t + 2:.3f}\n")
        env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=QOS)
        out = subprocess.run([PUBLISHER, DOMAIN, path, "1"], env=env, capture_output=True,
                             text=True, timeout=120)
        self.assertEqual(out.returncode, 0, out.stderr)

        def stored():
            status, track = request(self.hub, "GET", "/v2/trackables/odd/locations")
            return track if status == 200 and track else None
        track = wait_for(stored, 20, "odd's good location")
        self.assertEqual(len(track), 1, track)
        self.assertEqual(track[0]["position"]["coordinates"][:2], [1.5, 2.5])
        def refused():  # /metrics mirrors the counters on the observer's tick
            metrics = request(self.hub, "GET", "/metrics", token=None)[1]
            m = re.search(r'landmarc_detections_rejected_total\{[^}]*cause="bad_value"[^}]*\} '
                          r'(\d+)', metrics)
            return int(m.group(1)) if m and int(m.group(1)) >= 3 else None
        self.assertEqual(wait_for(refused, 10, "three refusals on /metrics"), 3)
        self.assertEqual(self.hub.text().count("non-finite coordinate"), 1)
        # Nor is an accuracy that JSON cannot hold or that means nothing.
        self.assertEqual(self.hub.text().count("is not a finite number >= 0; ignored"), 1)
        status, latest = request(self.hub, "GET", "/v2/trackables/odd/location")
        self.assertEqual(status, 200)
        self.assertNotIn("accuracy", latest)

    def test_3_websocket_refusals(self):
        async def check():
            async with websockets.connect(f"ws://127.0.0.1:{self.hub.port}/v2/ws/socket") as ws:
                await ws.send(json.dumps({"event": "subscribe", "topic": "location_updates"}))
                no_token = json.loads(await ws.recv())
                await ws.send(json.dumps({"event": "subscribe", "topic": "fence_events",
                                          "params": {"token": READ_TOKEN}}))
                ok = json.loads(await ws.recv())
                await ws.send(json.dumps({"event": "subscribe", "topic": "weather",
                                          "params": {"token": READ_TOKEN}}))
                unknown = json.loads(await ws.recv())
                await ws.send(json.dumps({"event": "unsubscribe",
                                          "subscription_id": ok["subscription_id"]}))
                gone = json.loads(await ws.recv())
                await ws.send("not json")
                bad = json.loads(await ws.recv())
                return no_token, ok, unknown, gone, bad
        no_token, ok, unknown, gone, bad = asyncio.run(check())
        self.assertEqual((no_token["event"], no_token["payload"]["code"]), ("error", 10005))
        self.assertEqual((ok["event"], ok["topic"]), ("subscribed", "fence_events"))
        self.assertEqual((unknown["event"], unknown["payload"]["code"]), ("error", 10002))
        self.assertEqual((gone["event"], gone["subscription_id"]),
                         ("unsubscribed", ok["subscription_id"]))
        self.assertEqual((bad["event"], bad["payload"]["code"]), ("error", 10000))

    def test_4_history_survives_kill_9(self):
        status, made = request(self.hub, "POST", "/v2/fences", {
            "id": "kept-zone", "region": {"type": "Point", "coordinates": [20, 20]},
            "radius": 2}, token=WRITE_TOKEN)
        self.assertEqual(status, 201, made)
        # A changed zone and a deleted one persist as such.
        status, made = request(self.hub, "POST", "/v2/fences", {
            "id": "gone-zone", "region": {"type": "Point", "coordinates": [40, 40]},
            "radius": 1}, token=WRITE_TOKEN)
        self.assertEqual(status, 201, made)
        status, changed = request(self.hub, "PUT", "/v2/fences/kept-zone", {
            "id": "kept-zone", "region": {"type": "Point", "coordinates": [20, 20]},
            "radius": 2.5, "timeout": 4000}, token=WRITE_TOKEN)
        self.assertEqual(status, 200, changed)
        self.assertEqual(request(self.hub, "DELETE", "/v2/fences/gone-zone", token=WRITE_TOKEN)[0],
                         204)
        t = self.t0 + 5000
        fixes = [("kept", 30 + 0.01 * i, 1.0, t + i) for i in range(200)]
        ws = Listener(self.hub.port, [("location_updates", {"provider_id": "kept"})])
        try:
            publish(self.dir, "kept", fixes)
            wait_for(lambda: len(ws.items("location_updates")) >= len(fixes), 30,
                     "the kept tag's locations on the WebSocket")
        finally:
            ws.close()
        reported = len(ws.items("location_updates"))
        self.assertEqual(self.hub.stop(signal.SIGKILL), -signal.SIGKILL)
        type(self).hub = Hub(self.dir, "hub-b")
        status, track = request(self.hub, "GET", "/v2/trackables/kept/locations?limit=1000")
        self.assertEqual(status, 200)
        self.assertEqual(len(track), reported)
        status, zone = request(self.hub, "GET", "/v2/fences/kept-zone")
        self.assertEqual((status, zone["radius"], zone["timeout"]), (200, 2.5, 4000), zone)
        self.assertEqual(request(self.hub, "GET", "/v2/fences/gone-zone")[0], 404)
        # The newest location is answered at once after the restart.
        status, newest = request(self.hub, "GET", "/v2/trackables/kept/location")
        self.assertEqual(status, 200)
        self.assertAlmostEqual(newest["position"]["coordinates"][0], 30 + 0.01 * 199)
        # A graceful stop exits 0.
        self.assertEqual(self.hub.stop(), 0)
        type(self).hub = Hub(self.dir, "hub-c")

    def test_4b_kill_9_in_the_middle_of_a_stream(self):
        # The hub is killed while locations pour in: every location it had
        # reported on the WebSocket (it reports only what it has stored) is in
        # its history after the restart.
        t = self.t0 + 7000
        path = os.path.join(self.dir, "stream.csv")
        with open(path, "w") as f:
            for i in range(5000):
                f.write(f"stream,{0.001 * i},1,0,{t + 0.1 * i:.3f}\n")
        ws = Listener(self.hub.port, [("location_updates", {"provider_id": "stream"})])
        env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=QOS)
        publisher = subprocess.Popen([PUBLISHER, DOMAIN, path], env=env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            wait_for(lambda: len(ws.items("location_updates")) >= 300, 60,
                     "300 stored locations reported")
            self.assertEqual(self.hub.stop(signal.SIGKILL), -signal.SIGKILL)
        finally:
            publisher.kill()
            publisher.wait(10)
            ws.close()
        reported = {m["timestamp_generated"] for m in ws.items("location_updates")}
        self.assertGreaterEqual(len(reported), 300)
        type(self).hub = Hub(self.dir, "hub-d")
        status, track = request(self.hub, "GET", "/v2/trackables/stream/locations?limit=100000")
        self.assertEqual(status, 200)
        stored = {m["timestamp_generated"] for m in track}
        self.assertEqual(reported - stored, set())
        self.assertLess(len(stored), 5000)  # it was killed in the middle

    def test_5_bad_site_zones_exit_2_naming_the_field(self):
        cases = [
            ({"id": "c", "center": {"x": 1, "y": 1}, "radius_m": -1}, "zones[0].radius_m"),
            ({"id": "p", "polygon": [{"x": 0, "y": 0}, {"x": 1, "y": 1}]}, "zones[0].polygon"),
            ({"id": "p", "polygon": [{"x": 0, "y": 0}, {"x": 1, "y": 1}], "center": {"x": 0}},
             "zones[0]: a zone is either"),
            ({"id": "t", "tolerance_m": -0.5, "center": {"x": 1, "y": 1}, "radius_m": 1},
             "zones[0].tolerance_m"),
            ({"id": "s", "timeout_s": -1, "center": {"x": 1, "y": 1}, "radius_m": 1},
             "zones[0].timeout_s"),
            ({"id": "bowtie", "polygon": [{"x": 0, "y": 0}, {"x": 2, "y": 2}, {"x": 2, "y": 0},
                                          {"x": 0, "y": 2}]}, "zones[0] ('bowtie'): polygon"),
        ]
        for zone, field in cases:
            site = dict(SITE, zones=[zone])
            path = os.path.join(self.dir, "bad-site.json")
            with open(path, "w") as f:
                json.dump(site, f)
            out = subprocess.run([HUB, "--site", path, "--domain", DOMAIN, "--db",
                                  os.path.join(self.dir, "bad.sqlite"), "--http-port", "0"],
                                 capture_output=True, text=True, timeout=60)
            self.assertEqual(out.returncode, 2, out.stderr)
            self.assertIn(field, out.stderr + out.stdout)

    def test_6_mqtt_output(self):
        for tool in ("mosquitto", "mosquitto_sub"):
            self.assertIsNotNone(shutil.which(tool), f"{tool} is not installed (./deploy/install-deps.sh "
                                 "installs mosquitto and mosquitto-clients)")
        import socket
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        conf = os.path.join(self.dir, "mosquitto.conf")
        with open(conf, "w") as f:
            f.write(f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n")
        broker = subprocess.Popen(["mosquitto", "-c", conf], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)

        def accepting():
            with socket.socket() as s:
                return s.connect_ex(("127.0.0.1", port)) == 0
        wait_for(accepting, 20, "the MQTT broker")
        sub_out = os.path.join(self.dir, "mqtt.out")
        fixes = [("mqtt-walker", -2 + 0.5 * i, 2.0, self.t0 + 9000 + i) for i in range(17)]
        hub = None
        try:
            def subscribed():
                with open(sub_out) as f:
                    return "SUBACK" in f.read()
            with open(sub_out, "w") as out:
                sub = subprocess.Popen(
                    ["stdbuf", "-oL", "mosquitto_sub", "-h", "127.0.0.1", "-p", str(port), "-t", "landmarc/hub/#",
                     "-v", "-d", "-C", str(len(fixes) + 2), "-W", "60", "-i", "hub-test-sub"],
                    stdout=out, stderr=subprocess.STDOUT)
                wait_for(lambda: sub.poll() is None and subscribed(), 20, "mosquitto_sub")
            hub = Hub(self.dir, "hub-mqtt", db="mqtt.sqlite",
                      extra=("--mqtt-url", f"mqtt://127.0.0.1:{port}"))
            wait_for(lambda: "MQTT output connected" in hub.text(), 20, "the hub's MQTT link")
            publish(self.dir, "mqtt", fixes, readers=2)  # this hub and the class's
            with open(sub_out) as f:
                self.assertEqual(sub.wait(60), 0, f.read()[-3000:] + hub.text()[-3000:])
        finally:
            if hub:
                hub.stop()
            broker.terminate()
            broker.wait(10)
        messages = []
        with open(sub_out) as f:
            for line in f:
                if line.startswith("landmarc/hub/"):
                    topic, payload = line.rstrip("\n").split(" ", 1)
                    messages.append((topic, json.loads(payload)))
        locations = [m for t, m in messages if t == "landmarc/hub/location_updates/mqtt-walker"]
        events = [m["event_type"] for t, m in messages if t == "landmarc/hub/fence_events/room"]
        self.assertEqual(len(locations), len(fixes))
        self.assertEqual(locations[0]["position"]["coordinates"], [-2, 2, 0])
        self.assertEqual(events, ["region_entry", "region_exit"])

    def test_7_location_fields_and_instant(self):
        # The monitor's figures: the tag's own p90 where it has one, else "all".
        t = self.t0 + 20000
        pl_site = dict(SITE, signal="POWER_LEVEL", zones=[])
        with open(os.path.join(self.dir, "pl-site.json"), "w") as f:
            json.dump(pl_site, f)
        power = Hub(self.dir, "hub-pl", db="pl.sqlite", site="pl-site.json", extra=("--floor", "2"))
        wifi = Hub(self.dir, "hub-wifi", db="wifi.sqlite", extra=("--provider-type", "wifi"))
        try:
            path = os.path.join(self.dir, "accuracy.csv")
            with open(path, "w") as f:
                f.write("accuracy,acc-a,0.75\naccuracy,all,1.5\n")
                f.write(f"acc-a,1,1,0,{t:.3f}\nacc-b,2,2,0,{t + 5:.3f}\nacc-a,3,3,0,{t + 10:.3f}\n")
            env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=QOS)
            out = subprocess.run([PUBLISHER, DOMAIN, path, "3"], env=env, capture_output=True,
                                 text=True, timeout=120)
            self.assertEqual(out.returncode, 0, out.stderr)
            def stored_both(hub):
                status, track = request(hub, "GET", "/v2/trackables/acc-a/locations")
                return status == 200 and len(track) == 2
            for hub in (self.hub, power, wifi):
                wait_for(lambda: stored_both(hub), 20, "both of acc-a's locations")
            status, a = request(self.hub, "GET", "/v2/trackables/acc-a/location")
            self.assertEqual(status, 200)
            self.assertEqual(a["accuracy"], 0.75)
            self.assertEqual(a["provider_id"], "acc-a")
            self.assertEqual(a["provider_type"], "ibeacon")
            self.assertEqual(a["floor"], 0)
            generated = datetime.fromisoformat(a["timestamp_generated"].replace("Z", "+00:00"))
            sent = datetime.fromisoformat(a["timestamp_sent"].replace("Z", "+00:00"))
            self.assertAlmostEqual(generated.timestamp(), t + 10, places=3)
            self.assertLess(abs(sent.timestamp() - time.time()), 60)  # when it was answered
            status, b = request(self.hub, "GET", "/v2/trackables/acc-b/location")
            self.assertEqual((status, b["accuracy"]), (200, 1.5))
            status, p = request(power, "GET", "/v2/trackables/acc-a/location")
            self.assertEqual((status, p["provider_type"], p["floor"]), (200, "rfid", 2))
            status, w = request(wifi, "GET", "/v2/trackables/acc-a/location")
            self.assertEqual((status, w["provider_type"]), (200, "wifi"))
            # Every tag at an instant: acc-a's first fix and acc-b's at t + 7 s;
            # acc-a's second at t + 12 s; nothing older than max_age.
            def at(when, max_age=60):
                status, items = request(self.hub, "GET", f"/v2/locations?at={when}&max_age={max_age}")
                self.assertEqual(status, 200, items)
                return {i["provider_id"]: i["position"]["coordinates"][:2] for i in items
                        if i["provider_id"].startswith("acc-")}
            self.assertEqual(at(t + 7), {"acc-a": [1, 1], "acc-b": [2, 2]})
            self.assertEqual(at(t + 12), {"acc-a": [3, 3], "acc-b": [2, 2]})
            self.assertEqual(at(t + 12, max_age=3), {"acc-a": [3, 3]})
            self.assertEqual(at(t - 1), {})
            self.assertEqual(request(self.hub, "GET", "/v2/locations?at=later")[0], 400)
        finally:
            power.stop()
            wifi.stop()

    def test_8_exit_delay_timeout_and_event_ranges(self):
        # Over the real hub: an exit waits for the zone's delay, a tag that
        # goes silent inside leaves after the timeout, and the events of a
        # time range come back alone.
        status, made = request(self.hub, "POST", "/v2/fences", {
            "id": "ward", "region": {"type": "Polygon", "coordinates": [
                [[100, 0], [110, 0], [110, 10], [100, 10], [100, 0]]]},
            "exit_tolerance": 0.5, "exit_delay": 3000, "timeout": 8000}, token=WRITE_TOKEN)
        self.assertEqual(status, 201, made)
        t = self.t0 + 30000
        # "leaver": in at t, out from t + 10 s (one fix a second): exit due at t + 13 s.
        # "sleeper": in at t + 1 s, last heard inside at t + 20 s: exit due at t + 28 s
        # (the timeout is well beyond any pause of the publisher between fixes,
        # which the hub's clock would take for a silence).
        fixes = [("leaver", 105, 5, t + i) for i in range(10)]
        fixes += [("leaver", 115, 5, t + 10 + i) for i in range(11)]
        fixes += [("sleeper", 104, 4, t + 1 + i) for i in range(20)]
        fixes.sort(key=lambda f: f[3])
        ws = Listener(self.hub.port, [("fence_events", {"fence_id": "ward"})])
        try:
            publish(self.dir, "ward", fixes)
            events = wait_for(lambda: ws.items("fence_events")
                              if len(ws.items("fence_events")) >= 4 else None, 30,
                              "two entries and two exits")
            time.sleep(0.5)
            events = ws.items("fence_events")
        finally:
            ws.close()
        def when(e):
            stamp = e.get("entry_time") or e["exit_time"]
            return datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()
        got = sorted((e["trackable_id"], e["event_type"], round(when(e) - t, 3)) for e in events)
        self.assertEqual(got, [("leaver", "region_entry", 0.0), ("leaver", "region_exit", 13.0),
                               ("sleeper", "region_entry", 1.0), ("sleeper", "region_exit", 28.0)],
                         events)
        # The fence's events in a range: only the two exits lie in [t + 12, t + 30].
        status, ranged = request(self.hub, "GET",
                                 f"/v2/fences/ward/events?from={t + 12}&to={t + 30}")
        self.assertEqual(status, 200, ranged)
        self.assertEqual(sorted((e["trackable_id"], e["event_type"]) for e in ranged),
                         [("leaver", "region_exit"), ("sleeper", "region_exit")])
        status, everything = request(self.hub, "GET", "/v2/fences/ward/events")
        self.assertEqual((status, len(everything)), (200, 4))

    def test_9_help(self):
        out = subprocess.run([HUB, "--help"], capture_output=True, text=True, timeout=30)
        self.assertEqual(out.returncode, 0, out.stderr)
        for flag in ("--http-port", "--db", "--token-file", "--mqtt-url", "--log-level"):
            self.assertIn(flag, out.stdout)
        self.assertIn("docs/hub.md", out.stdout)
        bad = subprocess.run([HUB, "--http-port", "seventy"], capture_output=True, text=True,
                             timeout=30)
        self.assertEqual(bad.returncode, 2)
        self.assertIn("--http-port", bad.stderr + bad.stdout)


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    HUB, PUBLISHER, QOS = (os.path.abspath(a) for a in sys.argv[1:4])
    unittest.main(argv=[sys.argv[0], "-v"])
