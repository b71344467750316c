#!/usr/bin/env python3
"""Access control of a running landmarc-hub, from outside, with real clients:
TLS (Python's ssl module against --tls-cert; a plain client and a client
that trusts another CA are refused), bearer tokens on writes, reads and the
WebSocket (401 without a valid token, 403 for a read-only token on a write),
CORS configured and not (headers, preflight, WebSocket origins), the request
body limit (413), the connection limit and the idle timeout, and retention
by age and by size deleting old history. Every refusal must be counted on
/metrics under landmarc_connections_rejected_total and logged.

usage: test_hub_access.py HUB FIX_PUBLISHER QOS_FILE [TEST...]
"""
import asyncio
import http.client
import json
import os
import pathlib
import re
import shutil
import socket
import ssl
import subprocess
import sys
import tempfile
import time
import unittest
import warnings

import websockets

import test_hub
from test_hub import wait_for
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "support"))
from own_domain import own_domain  # noqa: E402

HUB = None
DOMAIN = str(own_domain())
WRITE = "access-write-token-0123456789"
READ = "access-read-token-0123456789"
SITE = {
    "name": "hub-access",
    "signal": "RSSI_DBM",
    "readers": [{"id": "r1", "position": {"x": 0, "y": 0, "z": 0}}],
    "reference_tags": [{"id": "ref1", "position": {"x": 1, "y": 1, "z": 0}}],
    "tracking_tags": [{"id": "old"}, {"id": "new"}, {"id": "bulk"}],
}
SQUARE = {"region": {"type": "Polygon", "coordinates": [
    [[10, 10], [12, 10], [12, 12], [10, 12], [10, 10]]]}}


def make_pki(d):
    """A CA, a server certificate for 127.0.0.1/localhost signed by it, and
    an unrelated CA: openssl's command line, as an operator would."""
    def run(*args):
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=d)
    for ca in ("ca", "other-ca"):
        run("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
            "-nodes", "-keyout", f"{ca}.key", "-out", f"{ca}.pem", "-days", "2",
            "-subj", f"/CN=LANDMARC test {ca}",
            "-addext", "basicConstraints=critical,CA:TRUE",
            "-addext", "keyUsage=critical,keyCertSign,cRLSign")
    run("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
        "-keyout", "server.key", "-out", "server.csr", "-subj", "/CN=localhost")
    with open(os.path.join(d, "server.ext"), "w") as f:
        f.write("basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n"
                "extendedKeyUsage=serverAuth\nsubjectAltName=IP:127.0.0.1,DNS:localhost\n")
    run("x509", "-req", "-in", "server.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
        "-CAcreateserial", "-days", "2", "-extfile", "server.ext", "-out", "server.pem")
    return {k: os.path.join(d, v) for k, v in (("ca", "ca.pem"), ("other", "other-ca.pem"),
                                               ("cert", "server.pem"), ("key", "server.key"))}


class Hub:
    """A landmarc-hub with the flags a test gives; the port from its log."""

    def __init__(self, workdir, name, *flags, tls=None):
        self.name = name
        self.log_path = os.path.join(workdir, f"{name}.log")
        self.db = os.path.join(workdir, f"{name}.sqlite")
        self.tls = tls  # an ssl.SSLContext trusting the hub's CA
        env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=test_hub.QOS)
        with open(self.log_path, "w") as log:
            self.proc = subprocess.Popen(
                [HUB, "--site", os.path.join(workdir, "site.json"), "--domain", DOMAIN,
                 "--qos-profiles", test_hub.QOS, "--id", name, "--db", self.db,
                 "--http-port", "0", "--batch-ms", "20", *flags],
                stdout=log, stderr=subprocess.STDOUT, cwd=workdir, env=env)
        self.port = int(wait_for(self.poll_port, 30, f"{name}'s API line"))

    def poll_port(self):
        if self.proc.poll() is not None:
            raise AssertionError(f"{self.name} exited with {self.proc.returncode}:\n{self.text()}")
        m = re.search(r"omlox hub API on https?://[^:]+:(\d+)/v2", self.text())
        return m.group(1) if m else None

    def text(self):
        with open(self.log_path) as f:
            return f.read()

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=20)
        return self.proc.returncode

    def request(self, method, path, body=None, token=None, headers=None, raw=None):
        """(status, headers, body) of one request on a new connection."""
        if self.tls:
            conn = http.client.HTTPSConnection("127.0.0.1", self.port, context=self.tls,
                                               timeout=10)
        else:
            conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=10)
        h = dict(headers or {})
        if token:
            h["Authorization"] = f"Bearer {token}"
        data = raw if raw is not None else (json.dumps(body).encode() if body is not None
                                            else None)
        if data is not None:
            h["Content-Type"] = "application/json"
        try:
            conn.request(method, path, body=data, headers=h)
            r = conn.getresponse()
            text = r.read().decode()
            return r.status, {k.lower(): v for k, v in r.getheaders()}, text
        finally:
            conn.close()

    def metric(self, cause):
        status, _, text = self.request("GET", "/metrics")
        assert status == 200, text
        m = re.search(r'landmarc_connections_rejected_total\{[^}]*cause="%s"[^}]*\} (\d+)'
                      % cause, text)
        return int(m.group(1)) if m else 0

    def metric_value(self, name):
        _, _, text = self.request("GET", "/metrics")
        m = re.search(r"^%s(?:\{[^}]*\})? (\d+(?:\.\d+)?)$" % name, text, re.M)
        return float(m.group(1)) if m else None


def ws_url(hub):
    return f"{'wss' if hub.tls else 'ws'}://127.0.0.1:{hub.port}/v2/ws/socket"


async def ws_subscribe(hub, header_token=None, param_token=None, origin=None):
    """The reply to one subscribe, or ('http', status) when the upgrade is refused."""
    headers = {"Authorization": f"Bearer {header_token}"} if header_token else {}
    params = {"token": param_token} if param_token else {}
    try:
        async with websockets.connect(ws_url(hub), extra_headers=headers, origin=origin,
                                      ssl=hub.tls, open_timeout=10) as ws:
            await ws.send(json.dumps({"event": "subscribe", "topic": "location_updates",
                                      "params": params}))
            return json.loads(await asyncio.wait_for(ws.recv(), 10))
    except websockets.exceptions.InvalidStatusCode as e:
        return ("http", e.status_code)


def subscribe(hub, **kw):
    return asyncio.run(ws_subscribe(hub, **kw))


class AccessTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.dir = tempfile.mkdtemp(prefix="landmarc-test-hub-access-")
        cls.site = os.path.join(cls.dir, "site.json")
        with open(cls.site, "w") as f:
            json.dump(SITE, f)
        cls.write_tokens = os.path.join(cls.dir, "write.tokens")
        cls.read_tokens = os.path.join(cls.dir, "read.tokens")
        with open(cls.write_tokens, "w") as f:
            f.write(f"{WRITE}\n")
        with open(cls.read_tokens, "w") as f:
            f.write(f"{READ}\n")
        cls.pki = make_pki(cls.dir)
        cls.hubs = []

    @classmethod
    def tearDownClass(cls):
        for h in cls.hubs:
            h.stop()
        shutil.rmtree(cls.dir, ignore_errors=True)

    def hub(self, name, *flags, tls=None):
        h = Hub(self.dir, name, *flags, tls=tls)
        self.hubs.append(h)
        self.addCleanup(h.stop)
        return h

    def test_tls(self):
        trust = ssl.create_default_context(cafile=self.pki["ca"])
        hub = self.hub("tls", "--tls-cert", self.pki["cert"], "--tls-key", self.pki["key"],
                       "--token-file", self.write_tokens, tls=trust)
        self.assertIn(f"https://127.0.0.1:{hub.port}/v2", hub.text())
        status, _, body = hub.request("GET", "/v2/fences")
        self.assertEqual((status, json.loads(body)), (200, []))
        status, _, body = hub.request("POST", "/v2/fences", dict(SQUARE, id="tls-zone"),
                                      token=WRITE)
        self.assertEqual(status, 201, body)
        self.assertEqual(subscribe(hub)["event"], "subscribed")  # WSS
        # A client that speaks plain HTTP to the TLS port gets no HTTP answer.
        with socket.create_connection(("127.0.0.1", hub.port), timeout=10) as s:
            s.sendall(b"GET /v2/fences HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            got = b""
            while True:
                chunk = s.recv(4096)
                if not chunk:
                    break
                got += chunk
        self.assertNotIn(b"HTTP/1.1", got)
        self.assertNotIn(b"tls-zone", got)
        # A client that trusts another CA refuses the hub's certificate.
        other = ssl.create_default_context(cafile=self.pki["other"])
        with self.assertRaises(ssl.SSLCertVerificationError):
            with socket.create_connection(("127.0.0.1", hub.port), timeout=10) as s:
                other.wrap_socket(s, server_hostname="127.0.0.1")
        # A TLS 1.0/1.1 client finds no protocol in common.
        old = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
        old.load_verify_locations(self.pki["ca"])
        try:
            warnings.simplefilter("ignore", DeprecationWarning)  # that is the point
            old.minimum_version = ssl.TLSVersion.TLSv1
            old.maximum_version = ssl.TLSVersion.TLSv1_1
            old.set_ciphers("ALL:@SECLEVEL=0")
            with self.assertRaises(ssl.SSLError):
                with socket.create_connection(("127.0.0.1", hub.port), timeout=10) as s:
                    old.wrap_socket(s, server_hostname="127.0.0.1")
        except ValueError:
            pass  # this OpenSSL cannot even offer TLS 1.1
        failed = wait_for(lambda: hub.metric("tls_failed") >= 2 and hub.metric("tls_failed"), 10,
                          "the failed handshakes on /metrics")
        self.assertGreaterEqual(failed, 2)
        self.assertGreaterEqual(len(re.findall(r"TLS handshake with 127\.0\.0\.1:\d+ failed",
                                               hub.text())), 2, hub.text())

    def test_tokens_on_writes_reads_and_websocket(self):
        hub = self.hub("tokens", "--token-file", self.write_tokens,
                       "--read-token-file", self.read_tokens)
        unauth, forbidden, ws = (hub.metric(c) for c in
                                 ("unauthenticated", "forbidden", "ws_not_authorized"))
        # Reads need a token: none or a bad one is 401, either file's token reads.
        self.assertEqual(hub.request("GET", "/v2/fences")[0], 401)
        self.assertEqual(hub.request("GET", "/v2/trackables", token="x" * 20)[0], 401)
        self.assertEqual(hub.request("GET", "/v2/fences", token=READ)[0], 200)
        self.assertEqual(hub.request("GET", "/v2/fences", token=WRITE)[0], 200)
        # Writes: none or bad 401, a read-only token 403, a write token 201.
        zone = dict(SQUARE, id="tokens-zone")
        status, _, body = hub.request("POST", "/v2/fences", zone)
        self.assertEqual((status, json.loads(body)["message"]), (401, "missing bearer token"))
        status, _, body = hub.request("DELETE", "/v2/fences/x", token="not-a-token-at-all!")
        self.assertEqual((status, json.loads(body)["message"]), (401, "bad bearer token"))
        status, _, body = hub.request("POST", "/v2/fences", zone, token=READ)
        self.assertEqual((status, json.loads(body)["message"]), (403, "this token may only read"))
        self.assertEqual(hub.request("POST", "/v2/fences", zone, token=WRITE)[0], 201)
        # The scheme is case-insensitive; a token alone, without it, is not a token.
        self.assertEqual(hub.request("GET", "/v2/fences",
                                     headers={"Authorization": f"bearer {READ}"})[0], 200)
        self.assertEqual(hub.request("GET", "/v2/fences", headers={"Authorization": READ})[0],
                         401)
        # WebSocket: a bad token in the upgrade is 401; a good one or a
        # token in the subscribe params subscribes; none gets omlox 10005.
        self.assertEqual(subscribe(hub, header_token="y" * 20), ("http", 401))
        self.assertEqual(subscribe(hub, header_token=READ)["event"], "subscribed")
        self.assertEqual(subscribe(hub, param_token=READ)["event"], "subscribed")
        no_token = subscribe(hub)
        self.assertEqual((no_token["event"], no_token["payload"]["code"]), ("error", 10005))
        bad = subscribe(hub, param_token="z" * 20)
        self.assertEqual((bad["event"], bad["payload"]["code"]), ("error", 10005))
        # Counted, each under its cause.
        self.assertEqual(hub.metric("forbidden") - forbidden, 1)
        # 401s: 2 reads, 2 writes, 1 without the scheme, the upgrade, 2 subscribes.
        self.assertEqual(hub.metric("unauthenticated") - unauth, 8)
        self.assertEqual(hub.metric("ws_not_authorized") - ws, 3)
        log = hub.text()
        self.assertRegex(log, r"refused POST /v2/fences from 127\.0\.0\.1:\d+: read-only token "
                              r"\(403\)")
        self.assertRegex(log, r"refused GET /v2/fences from 127\.0\.0\.1:\d+: no bearer token "
                              r"\(401\)")
        self.assertRegex(log, r"refused DELETE /v2/fences/x from 127\.0\.0\.1:\d+: unknown "
                              r"bearer token \(401\)")
        self.assertNotIn(READ, log)
        self.assertNotIn(WRITE, log)

    def test_open_reads_and_no_token_file(self):
        hub = self.hub("open-reads", "--token-file", self.write_tokens)
        self.assertEqual(hub.request("GET", "/v2/fences")[0], 200)
        self.assertEqual(subscribe(hub)["event"], "subscribed")
        self.assertEqual(hub.request("POST", "/v2/fences", dict(SQUARE, id="z"))[0], 401)
        read_only = self.hub("read-only")
        status, _, body = read_only.request("POST", "/v2/fences", dict(SQUARE, id="z"),
                                            token=WRITE)
        self.assertEqual(status, 401)
        self.assertIn("--token-file", json.loads(body)["message"])
        self.assertEqual(read_only.request("GET", "/v2/fences")[0], 200)
        # --auth-reads without any token file is a configuration error (exit 2).
        out = subprocess.run([HUB, "--site", self.site, "--domain", DOMAIN, "--db",
                              os.path.join(self.dir, "x.sqlite"), "--http-port", "0",
                              "--auth-reads"], capture_output=True, text=True, timeout=60)
        self.assertEqual(out.returncode, 2, out.stderr)
        self.assertIn("--auth-reads", out.stdout + out.stderr)

    def test_cors(self):
        allowed, foreign = "http://dash.example:8080", "http://evil.example"
        hub = self.hub("cors", "--token-file", self.write_tokens, "--cors-origin", allowed)
        _, h, _ = hub.request("GET", "/v2/fences", headers={"Origin": allowed})
        self.assertEqual(h.get("access-control-allow-origin"), allowed)
        self.assertIn("Origin", h.get("vary", ""))
        # A refusal carries the headers too, so the page can read why.
        status, h, _ = hub.request("POST", "/v2/fences", dict(SQUARE, id="c"),
                                   headers={"Origin": allowed})
        self.assertEqual((status, h.get("access-control-allow-origin")), (401, allowed))
        _, h, _ = hub.request("GET", "/v2/fences", headers={"Origin": foreign})
        self.assertNotIn("access-control-allow-origin", h)
        preflight = {"Origin": allowed, "Access-Control-Request-Method": "PUT",
                     "Access-Control-Request-Headers": "authorization, content-type"}
        status, h, body = hub.request("OPTIONS", "/v2/fences/c", headers=preflight)
        self.assertEqual((status, body), (204, ""))
        self.assertEqual(h.get("access-control-allow-origin"), allowed)
        self.assertIn("PUT", h.get("access-control-allow-methods", ""))
        self.assertIn("authorization", h.get("access-control-allow-headers", "").lower())
        status, h, _ = hub.request("OPTIONS", "/v2/fences/c",
                                   headers=dict(preflight, Origin=foreign))
        self.assertEqual(status, 204)
        self.assertNotIn("access-control-allow-origin", h)
        self.assertNotIn("access-control-allow-methods", h)
        # WebSockets have no CORS: the hub itself refuses a foreign page.
        before = hub.metric("origin_not_allowed")
        self.assertEqual(subscribe(hub, origin=allowed)["event"], "subscribed")
        self.assertEqual(subscribe(hub, origin=foreign), ("http", 403))
        self.assertEqual(subscribe(hub)["event"], "subscribed")  # not a browser
        self.assertEqual(hub.metric("origin_not_allowed") - before, 1)
        self.assertIn("origin 'http://evil.example' not allowed", hub.text())

        plain = self.hub("no-cors")
        _, h, _ = plain.request("GET", "/v2/fences", headers={"Origin": allowed})
        self.assertFalse([k for k in h if k.startswith("access-control-")], h)
        status, h, _ = plain.request("OPTIONS", "/v2/fences", headers=preflight)
        self.assertFalse([k for k in h if k.startswith("access-control-")], h)
        self.assertEqual(subscribe(plain, origin=allowed), ("http", 403))

        anyone = self.hub("cors-any", "--cors-origin", "*")
        _, h, _ = anyone.request("GET", "/v2/fences", headers={"Origin": foreign})
        self.assertEqual(h.get("access-control-allow-origin"), "*")
        self.assertEqual(subscribe(anyone, origin=foreign)["event"], "subscribed")

    def test_body_and_connection_limits(self):
        hub = self.hub("limits", "--token-file", self.write_tokens, "--max-body", "2048",
                       "--max-connections", "4", "--idle-timeout", "2")
        before = hub.metric("body_too_large")
        status, _, body = hub.request("POST", "/v2/fences", raw=b"x" * 3000, token=WRITE)
        self.assertEqual(status, 413, body)
        self.assertIn("2048", json.loads(body)["message"])
        # Just under the limit is read and judged (not JSON: 400).
        status, _, _ = hub.request("POST", "/v2/fences", raw=b"x" * 2000, token=WRITE)
        self.assertEqual(status, 400)
        # A chunked body is held to the same limit, whatever it announces.
        with socket.create_connection(("127.0.0.1", hub.port), timeout=10) as s:
            s.sendall(b"POST /v2/fences HTTP/1.1\r\nHost: h\r\nAuthorization: Bearer "
                      + WRITE.encode() + b"\r\nTransfer-Encoding: chunked\r\n\r\n")
            for _ in range(3):
                s.sendall(b"400\r\n" + b"y" * 1024 + b"\r\n")
            s.sendall(b"0\r\n\r\n")
            reply = s.recv(4096)
        self.assertTrue(reply.startswith(b"HTTP/1.1 413"), reply)
        self.assertEqual(hub.metric("body_too_large") - before, 2)
        self.assertRegex(hub.text(), r"refused a request from 127\.0\.0\.1:\d+: body over 2048 "
                                     r"bytes \(413\)")

        # Four idle connections take every place: a fifth is closed at once.
        refused = hub.metric("too_many_connections")
        time.sleep(0.5)  # the hub has seen the metrics connection close
        idle = [socket.create_connection(("127.0.0.1", hub.port), timeout=10) for _ in range(4)]
        try:
            time.sleep(0.3)
            with socket.create_connection(("127.0.0.1", hub.port), timeout=10) as s:
                s.sendall(b"GET /v2/fences HTTP/1.1\r\nHost: h\r\n\r\n")
                try:
                    self.assertEqual(s.recv(4096), b"")
                except ConnectionResetError:
                    pass
            # The idle ones are closed by the hub after --idle-timeout.
            t0 = time.monotonic()
            for c in idle:
                c.settimeout(10)
                self.assertEqual(c.recv(1), b"")
            self.assertLess(time.monotonic() - t0, 9)
        finally:
            for c in idle:
                c.close()
        status = wait_for(lambda: hub.request("GET", "/v2/fences")[0], 10, "a place again")
        self.assertEqual(status, 200)
        self.assertEqual(hub.metric("too_many_connections") - refused, 1)
        self.assertIn("refused a connection: 4 open (--max-connections)", hub.text())

    def publish(self, name, fixes, readers=1):
        test_hub.publish(self.dir, name, fixes, readers)

    def track(self, hub, tag):
        status, _, body = hub.request("GET", f"/v2/trackables/{tag}/locations?limit=100000")
        self.assertEqual(status, 200, body)
        return json.loads(body)

    def test_retention_by_age(self):
        hub = self.hub("retain-age", "--retention-age", "3600", "--retention-interval", "0.5")
        now = time.time()
        fixes = [("old", 1 + 0.01 * i, 1, now - 7200 + i) for i in range(100)]
        fixes += [("new", 2 + 0.01 * i, 1, now - 60 + i) for i in range(10)]
        self.publish("age", fixes)
        wait_for(lambda: len(self.track(hub, "new")) == 10, 20, "the recent locations")
        wait_for(lambda: not self.track(hub, "old"), 20, "the old locations to go")
        self.assertEqual(len(self.track(hub, "new")), 10)
        removed = sum(int(n) for n in re.findall(r"retention: (\d+) rows removed", hub.text()))
        self.assertEqual(removed, 100, hub.text())

    def test_retention_by_size(self):
        # The schema (seven tables) and about half of the rows' pages.
        bound = 128 * 1024
        hub = self.hub("retain-size", "--retention-bytes", str(bound), "--retention-interval",
                       "0.5", "--batch-max", "500")
        t0 = time.time() - 3000
        n = 2000
        self.publish("size", [("bulk", 0.001 * i, 0.5, t0 + i) for i in range(n)])
        wait_for(lambda: (hub.metric_value("landmarc_detections_out_total") or 0) >= n, 20,
                 "every location stored")

        def trimmed():
            track = self.track(hub, "bulk")
            return track if 0 < len(track) < n else None
        wait_for(trimmed, 20, "retention by size")
        time.sleep(1.5)  # later rounds find the store within its bound
        track = self.track(hub, "bulk")
        times = [l["position"]["coordinates"][0] for l in track]
        # The oldest went, the newest stayed, in order.
        self.assertAlmostEqual(times[-1], 0.001 * (n - 1))
        self.assertGreater(times[0], 0.0)
        self.assertEqual(times, sorted(times))
        self.assertIn("retention:", hub.text())
        removed = sum(int(x) for x in re.findall(r"retention: (\d+) rows removed", hub.text()))
        self.assertEqual(removed + len(track), n)

    def start_broker(self, name, conf):
        """mosquitto on a free loopback port with these configuration lines; its port."""
        for tool in ("mosquitto", "mosquitto_sub"):
            self.assertIsNotNone(shutil.which(tool), f"{tool} is not installed (./deploy/install-deps.sh "
                                 "installs mosquitto and mosquitto-clients)")
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        path = os.path.join(self.dir, f"mosquitto-{name}.conf")
        with open(path, "w") as f:
            f.write(f"listener {port} 127.0.0.1\npersistence false\n{conf}")
            if os.geteuid() == 0:  # else it drops to a user that cannot read its files
                f.write("user root\n")
        broker_log = open(os.path.join(self.dir, f"mosquitto-{name}.log"), "w")
        broker = subprocess.Popen(["mosquitto", "-c", path], stdout=broker_log,
                                  stderr=subprocess.STDOUT)
        self.addCleanup(lambda: (broker.terminate(), broker.wait(10), broker_log.close()))

        def accepting():
            with socket.socket() as s:
                return s.connect_ex(("127.0.0.1", port)) == 0
        wait_for(accepting, 20, f"the MQTT broker ({name})")
        return port

    def subscribe_mqtt(self, name, port, count, *flags):
        """mosquitto_sub on landmarc/hub/#, subscribed, stopping after `count`
        messages; the process and the file it writes to."""
        out_path = os.path.join(self.dir, f"mqtt-{name}.out")
        with open(out_path, "w") as out:
            sub = subprocess.Popen(
                ["stdbuf", "-oL", "mosquitto_sub", "-h", "127.0.0.1", "-p", str(port), *flags,
                 "-t", "landmarc/hub/#", "-v", "-d", "-C", str(count), "-W", "60",
                 "-i", f"hub-sub-{name}"],
                stdout=out, stderr=subprocess.STDOUT)
        self.addCleanup(lambda: sub.poll() is None and sub.kill())

        def subscribed():
            with open(out_path) as f:
                return sub.poll() is None and "SUBACK" in f.read()
        wait_for(subscribed, 20, f"mosquitto_sub ({name})")
        return sub, out_path

    def received_mqtt(self, sub, out_path, tag):
        """The x coordinates of `tag`'s location updates mosquitto_sub got."""
        rc = sub.wait(60)
        with open(out_path) as f:
            self.assertEqual(rc, 0, f.read()[-2000:])
        with open(out_path) as f:
            return [json.loads(line.split(" ", 1)[1])["position"]["coordinates"][0] for line in f
                    if line.startswith(f"landmarc/hub/location_updates/{tag} ")]

    def test_mqtt_over_tls(self):
        port = self.start_broker(
            "tls", f"allow_anonymous true\ncafile {self.pki['ca']}\ncertfile {self.pki['cert']}\n"
                   f"keyfile {self.pki['key']}\ntls_version tlsv1.2\n")
        fixes = [("new", 0.5 * i, 1.0, time.time() - 100 + i) for i in range(10)]
        sub, out_path = self.subscribe_mqtt("tls", port, len(fixes), "--cafile", self.pki["ca"])
        url = f"mqtts://127.0.0.1:{port}"
        hub = self.hub("mqtt-tls", "--mqtt-url", url, "--mqtt-ca", self.pki["ca"])
        wait_for(lambda: "MQTT output connected" in hub.text(), 20, "the hub's MQTT TLS link")
        self.publish("mqtt-tls", fixes)
        self.assertEqual(self.received_mqtt(sub, out_path, "new"), [0.5 * i for i in range(10)])

        # A broker whose certificate another CA signed is refused, and the log says why.
        wrong = self.hub("mqtt-wrong-ca", "--mqtt-url", url, "--mqtt-ca", self.pki["other"])
        wait_for(lambda: "certificate verify failed" in wrong.text(), 20,
                 "the hub's refusal of the broker's certificate")
        self.assertRegex(wrong.text(), r"MQTT output mqtts://127\.0\.0\.1:\d+: .*certificate "
                                       r"verify failed")
        self.assertNotIn("MQTT output connected", wrong.text())
        # Without --mqtt-ca the system's CAs are trusted, and they did not sign it either.
        system = self.hub("mqtt-system-ca", "--mqtt-url", url)
        wait_for(lambda: "certificate verify failed" in system.text(), 20,
                 "the refusal with the system's CAs")
        # Unusable TLS settings stop the hub at start (exit 2), naming the flag.
        base = [HUB, "--site", self.site, "--domain", DOMAIN, "--http-port", "0",
                "--db", os.path.join(self.dir, "bad-mqtt.sqlite")]
        for flags, says in ((["--mqtt-url", url, "--mqtt-ca", self.site], "no PEM certificate"),
                            (["--mqtt-url", f"mqtt://127.0.0.1:{port}", "--mqtt-ca",
                              self.pki["ca"]], "mqtts://"),
                            (["--mqtt-url", url, "--mqtt-ca", self.pki["ca"], "--mqtt-cert",
                              self.pki["cert"]], "--mqtt-key")):
            out = subprocess.run(base + flags, capture_output=True, text=True, timeout=60)
            self.assertEqual(out.returncode, 2, (flags, out.stdout, out.stderr))
            self.assertIn(says, out.stdout + out.stderr, flags)


    def test_mqtt_with_a_password(self):
        self.assertIsNotNone(shutil.which("mosquitto_passwd"), "mosquitto_passwd is not installed "
                             "(./deploy/install-deps.sh installs mosquitto)")
        users = os.path.join(self.dir, "mosquitto.passwd")
        subprocess.run(["mosquitto_passwd", "-b", "-c", users, "hub", "right horse"], check=True,
                       capture_output=True, timeout=30)
        port = self.start_broker("auth", f"allow_anonymous false\npassword_file {users}\n")
        right = os.path.join(self.dir, "mqtt-right.secret")
        wrong = os.path.join(self.dir, "mqtt-wrong.secret")
        with open(right, "w") as f:
            f.write("right horse\n")
        with open(wrong, "w") as f:
            f.write("battery staple\n")
        fixes = [("authed", 0.25 * i, 1.0, time.time() - 50 + i) for i in range(6)]
        sub, out_path = self.subscribe_mqtt("auth", port, len(fixes), "-u", "hub", "-P",
                                            "right horse")
        url = f"mqtt://127.0.0.1:{port}"
        hub = self.hub("mqtt-auth", "--mqtt-url", url, "--mqtt-username", "hub",
                       "--mqtt-password-file", right)
        wait_for(lambda: "MQTT output connected" in hub.text(), 20, "the hub's MQTT login")
        # The password crosses a plain connection here, and the log says so.
        self.assertIn("unencrypted", hub.text())
        self.assertNotIn("right horse", hub.text())
        self.publish("mqtt-auth", fixes)
        self.assertEqual(self.received_mqtt(sub, out_path, "authed"),
                         [0.25 * i for i in range(6)])

        # A wrong password, and none at all, are refused by the broker; the log says why.
        for name, flags in (("mqtt-bad-password", ["--mqtt-username", "hub",
                                                   "--mqtt-password-file", wrong]),
                            ("mqtt-anonymous", [])):
            refused = self.hub(name, "--mqtt-url", url, *flags)
            wait_for(lambda: "broker refused the connection" in refused.text(), 20,
                     f"the broker's refusal ({name})")
            self.assertRegex(refused.text(), r"broker refused the connection: .*not authori[sz]ed")
            self.assertNotIn("MQTT output connected", refused.text())
        # A password without a user name, or an unreadable file, stops the hub at start.
        base = [HUB, "--site", self.site, "--domain", DOMAIN, "--http-port", "0",
                "--db", os.path.join(self.dir, "bad-mqtt-auth.sqlite"), "--mqtt-url", url]
        unreadable = os.path.join(self.dir, "mqtt-unreadable.secret")
        os.mkdir(unreadable)  # a folder: it exists, but is no file to read
        for flags, says in ((["--mqtt-password-file", right], "needs --mqtt-username"),
                            (["--mqtt-username", "hub", "--mqtt-password-file", unreadable],
                             "--mqtt-password-file")):
            out = subprocess.run(base + flags, capture_output=True, text=True, timeout=60)
            self.assertEqual(out.returncode, 2, (flags, out.stdout, out.stderr))
            self.assertIn(says, out.stdout + out.stderr, flags)

if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    HUB, test_hub.PUBLISHER, test_hub.QOS = (os.path.abspath(a) for a in sys.argv[1:4])
    test_hub.HUB = HUB
    test_hub.DOMAIN = DOMAIN
    unittest.main(argv=[sys.argv[0], "-v", *sys.argv[4:]])  # then test names, if any
