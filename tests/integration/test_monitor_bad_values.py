#!/usr/bin/env python3
"""The accuracy monitor as a real process over real DDS, fed estimates that
no locator of ours writes: one with a coordinate that is not a number, one
without a tag id, between good ones. The bad ones are counted and logged
once, and no figure takes them: the "all" accuracy is that of the good
estimates alone.

usage: test_monitor_bad_values.py MONITOR FIX_PUBLISHER QOS_FILE
"""
import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import tempfile
import unittest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "support"))
from own_domain import own_domain  # noqa: E402

MONITOR = PUBLISHER = QOS = None  # from the command line
DOMAIN = str(own_domain())

SITE = {
    "name": "monitor-bad-values",
    "signal": "RSSI_DBM",
    "readers": [{"id": "r1", "position": {"x": 0, "y": 0, "z": 0}}],
    "reference_tags": [{"id": "ref1", "position": {"x": 1, "y": 1, "z": 0}}],
    # Static tags: the site's positions are their truth.
    "tracking_tags": [{"id": "parked", "position": {"x": 2, "y": 1, "z": 0}},
                      {"id": "shelf", "position": {"x": 0, "y": 3, "z": 0}}],
}

# tag_id,x,y,z,stamp_s: errors 0.5 and 1.0 m for the good ones.
FIXES = """parked,2.5,1,0,1
parked,nan,1,0,2
shelf,0,3,inf,2
,1,1,0,2
shelf,0,4,0,3
"""


class MonitorBadValues(unittest.TestCase):
    def test_bad_estimates_are_counted_logged_and_kept_out_of_every_figure(self):
        with tempfile.TemporaryDirectory() as work:
            site = os.path.join(work, "site.json")
            with open(site, "w") as f:
                json.dump(SITE, f)
            fixes = os.path.join(work, "fixes.csv")
            with open(fixes, "w") as f:
                f.write(FIXES)
            log_path = os.path.join(work, "monitor.log")
            env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=QOS)
            with open(log_path, "w") as log:
                monitor = subprocess.Popen(
                    [MONITOR, "--site", site, "--domain", DOMAIN, "--qos-profiles", QOS,
                     "--transport", "shm", "--http-port", "-1", "--report-period", "0.2",
                     "--id", "monitor-under-test"],
                    stdout=log, stderr=subprocess.STDOUT, env=env)
                try:
                    published = subprocess.run([PUBLISHER, DOMAIN, fixes, "1"], env=env,
                                               capture_output=True, text=True, timeout=60)
                    self.assertEqual(published.returncode, 0, published.stderr)
                finally:
                    monitor.send_signal(signal.SIGTERM)
                    code = monitor.wait(timeout=30)
            with open(log_path) as f:
                text = f.read()
            self.assertEqual(code, 0, text)
            # Every estimate arrived; three were bad, and said so once.
            stopped = re.search(r"stopped: (\d+) estimates \((\d+) duplicates, (\d+) without "
                                r"truth, (\d+) bad values\)", text)
            self.assertIsNotNone(stopped, text)
            self.assertEqual(stopped.groups(), ("5", "0", "0", "3"), text)
            self.assertEqual(text.count("non-finite coordinate"), 1, text)
            # The first one taken (DDS hands samples over by instance, not in
            # the order written) is named.
            self.assertRegex(text, r"tag '(parked|shelf|)': estimate without a tag id")
            # The last summary holds the two good estimates only, and no NaN.
            summaries = re.findall(r"accuracy all: (\d+) mean ([0-9.]+) m, p50 ([0-9.]+), "
                                   r"p90 ([0-9.]+), max ([0-9.]+)", text)
            self.assertTrue(summaries, text)
            count, mean, p50, _, top = summaries[-1]
            self.assertEqual(count, "2", text)
            self.assertAlmostEqual(float(mean), 0.75, places=3)
            self.assertAlmostEqual(float(p50), 0.75, places=3)
            self.assertAlmostEqual(float(top), 1.0, places=3)
            self.assertNotIn("nan", text.lower().split("stopped:")[-1])


if __name__ == "__main__":
    MONITOR, PUBLISHER, QOS = sys.argv[1:4]
    del sys.argv[1:4]
    unittest.main()
