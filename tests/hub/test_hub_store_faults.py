#!/usr/bin/env python3
"""The running hub when its history cannot be written: a real landmarc-hub
process fed over DDS, its SQLite file on a real file system mounted for the
test (root, as CI runs; without the right to mount the test fails and says
so).

1. Disk full: a 3 MiB tmpfs fills while the hub stores. The hub logs the
   error naming the file and "no space left", counts refused batches
   (landmarc_hub_store_failures_total), answers /healthz 503, and after
   SIGTERM the file passes PRAGMA integrity_check and holds exactly the
   locations the hub reported stored.
2. Read-only: the same history on a read-only bind mount. The hub refuses to
   start (exit 2) with a message naming the file; the file is unchanged.

usage: test_hub_store_faults.py HUB STREAM_PUBLISHER QOS SITE
"""
import os
import pathlib
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
import unittest
import urllib.error
import urllib.request

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "support"))
from free_port import free_port  # noqa: E402
from own_domain import own_domain  # noqa: E402

HUB = PUBLISHER = QOS = SITE = None
DOMAIN = str(own_domain())


def get(port, path):
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=3) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode()
    except OSError:
        return None, ""


def mount(*args):
    out = subprocess.run(["mount", *args], capture_output=True, text=True)
    if out.returncode != 0:
        raise AssertionError(f"mount {' '.join(args)} failed: {out.stderr.strip()} -- this test "
                             "needs root (CI runs as root) and is not skipped")


def stored_rows(path):
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        check = db.execute("PRAGMA integrity_check").fetchone()[0]
        # The newest slot's rows wait in recent_batches, 64 bytes each.
        rows = (db.execute("SELECT count(*) FROM locations").fetchone()[0] +
                db.execute("SELECT coalesce(sum(length(rows)), 0) / 64 FROM recent_batches")
                .fetchone()[0])
        return check, rows
    finally:
        db.close()


class HubStoreFaults(unittest.TestCase):
    def setUp(self):
        self.dir = tempfile.mkdtemp(prefix="hub-faults-")
        self.mounts = []
        self.env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=QOS)

    def tearDown(self):
        for m in reversed(self.mounts):
            subprocess.run(["umount", "-l", m], capture_output=True)
        shutil.rmtree(self.dir, ignore_errors=True)

    def mounted(self, name, *args):
        path = os.path.join(self.dir, name)
        os.makedirs(path, exist_ok=True)
        mount(*args, path)
        self.mounts.append(path)
        return path

    def hub(self, db, port, log):
        return subprocess.Popen([HUB, "--site", SITE, "--domain", DOMAIN, "--qos-profiles", QOS,
                                 "--id", "faults", "--db", db, "--http-port", str(port)],
                                env=self.env, stdout=log, stderr=subprocess.STDOUT, text=True)

    def test_full_disk_and_read_only_mount(self):
        small = self.mounted("small", "-t", "tmpfs", "-o", "size=3m", "tmpfs")
        db = os.path.join(small, "hub.db")
        port = free_port()
        log_path = os.path.join(self.dir, "hub.log")
        with open(log_path, "w") as log:
            hub = self.hub(db, port, log)
            try:
                deadline = time.time() + 30
                while get(port, "/metrics")[0] is None:
                    self.assertIsNone(hub.poll(), "the hub did not start")
                    self.assertLess(time.time(), deadline, "the hub did not start")
                    time.sleep(0.2)
                # 5,000 tags at 5,000 updates/s: about 72 bytes a row plus the
                # log, so 3 MiB is full within the 60,000 updates.
                pub = subprocess.run([PUBLISHER, DOMAIN, "5000", "60000", "5000"], env=self.env,
                                     capture_output=True, text=True, timeout=120)
                self.assertEqual(pub.returncode, 0, pub.stderr)
                deadline = time.time() + 30
                failures = 0
                while time.time() < deadline and failures == 0:
                    m = re.search(r"^landmarc_hub_store_failures_total(?:\{[^}]*\})? ([0-9.e+]+)$",
                                  get(port, "/metrics")[1], re.M)
                    failures = float(m.group(1)) if m else 0
                    time.sleep(0.2)
                self.assertGreater(failures, 0, "the store never refused a batch")
                status, body = get(port, "/healthz")
                self.assertEqual(status, 503, body)
                self.assertIn("failing", body)
            finally:
                hub.send_signal(signal.SIGTERM)
                code = hub.wait(30)
        with open(log_path) as f:
            text = f.read()
        self.assertEqual(code, 0, text[-2000:])
        self.assertRegex(text, re.escape(f"sqlite {db}: ") + r".*(full|no space left)")
        self.assertIn("no space left", text)
        stopped = re.search(r"stopped: \d+ locations in, (\d+) stored", text)
        self.assertIsNotNone(stopped, text[-2000:])
        acknowledged = int(stopped.group(1))
        self.assertGreater(acknowledged, 0)
        check, rows = stored_rows(db)
        self.assertEqual(check, "ok")
        self.assertEqual(rows, acknowledged, "the history differs from what the hub reported stored")

        # The same history, read-only: the hub refuses to start.
        data = os.path.join(self.dir, "data")
        os.makedirs(data)
        for suffix in ("", "-wal", "-shm"):
            if os.path.exists(db + suffix):
                shutil.copy(db + suffix, os.path.join(data, "hub.db" + suffix))
        ro = self.mounted("ro", "--bind", data)
        mount("-o", "remount,bind,ro", ro)
        ro_db = os.path.join(ro, "hub.db")
        out = subprocess.run([HUB, "--site", SITE, "--domain", DOMAIN, "--qos-profiles", QOS,
                              "--db", ro_db, "--http-port", "0"], env=self.env,
                             capture_output=True, text=True, timeout=60)
        self.assertEqual(out.returncode, 2, out.stdout + out.stderr)
        self.assertIn(ro_db, out.stdout + out.stderr)
        self.assertIn("read-only", out.stdout + out.stderr)
        check, rows = stored_rows(os.path.join(data, "hub.db"))
        self.assertEqual(check, "ok")
        self.assertEqual(rows, acknowledged)


if __name__ == "__main__":
    HUB, PUBLISHER, QOS, SITE = (os.path.abspath(a) for a in sys.argv[1:5])
    unittest.main(argv=sys.argv[:1], verbosity=2)
