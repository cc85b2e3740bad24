"""The Python client (clients/python) against a learner and a metrics store.

Starts cosafe-learner --listen 127.0.0.1:0 and cosafe-metrics-store --listen
127.0.0.1:0 on one SQLite file, submits the quickstart's quick variant
through the Experiments API, follows it to FINISHED, and reads its metrics
through the MetricsStore API; bad input and unknown runs are clear errors.
"""

import argparse
import os
import re
import select
import signal
import subprocess
import sys
import tempfile
import time
import unittest

import grpc

from cosafe_client import CosafeClient, CosafeError

ARGS = None


def start(cmd, timeout_s=30.0):
    # Unbuffered bytes: readline reads no further than the line, so select()
    # sees every line still to come.
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, bufsize=0)
    banner, match = "", None
    deadline = time.monotonic() + timeout_s
    for _ in range(5):  # the banner naming the bound address is among the first lines
        ready, _, _ = select.select([proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break  # no line in time: fail below instead of hanging
        banner = proc.stdout.readline().decode(errors="replace")
        match = re.search(r"(?:serving .* on|listening on) 127\.0\.0\.1:(\d+)", banner)
        if match or not banner:
            break
    if not match:
        proc.kill()
        raise RuntimeError(f"no address in {banner!r}")
    print(banner.strip(), flush=True)
    return proc, f"127.0.0.1:{match.group(1)}"


class PythonClientTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.dir = tempfile.mkdtemp(prefix="cosafe_python_client_")
        db = os.path.join(cls.dir, "cosafe.db")
        cls.store, store_addr = start([ARGS.metrics_store, "--listen", "127.0.0.1:0", "--db", db])
        cls.learner, learner_addr = start([ARGS.learner, "--listen", "127.0.0.1:0", "--db", db])
        cls.client = CosafeClient(learner_addr, store_addr)

    @classmethod
    def tearDownClass(cls):
        cls.client.close()
        for proc in (cls.learner, cls.store):
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=30) == 0

    def test_submit_watch_and_read_metrics(self):
        quickstart = os.path.join(ARGS.examples, "quickstart.yaml")
        runs = self.client.submit(quickstart, variant="quick",
                                  overrides=["budget.total_steps=1200",
                                             "safety.q_filter.eps2.fixed=1",
                                             "output.value_grid=11"])
        self.assertEqual(len(runs), 1)
        run = runs[0]
        steps = [p.steps for p in self.client.watch(run, timeout=300)]
        self.assertGreaterEqual(len(steps), 2)
        self.assertEqual(steps, sorted(steps))
        info = self.client.get(run)
        self.assertEqual(info.experiment_name, "quickstart")
        self.assertEqual(info.status, 2)  # RUN_STATUS_FINISHED
        keys = self.client.metric_keys(run)
        self.assertIn("train/mean_return", keys)
        self.assertIn("eval/filtered/safety_rate", keys)
        safety = self.client.latest_metric(run, "eval/filtered/safety_rate")
        self.assertGreaterEqual(safety, 0.0)
        self.assertLessEqual(safety, 1.0)
        series = self.client.metrics(run, "train/mean_return")
        self.assertGreater(len(series), 0)
        self.assertEqual([s for s, _ in series], sorted(s for s, _ in series))

    def test_errors_are_clear(self):
        quickstart = os.path.join(ARGS.examples, "quickstart.yaml")
        with self.assertRaises(CosafeError) as bad:
            self.client.submit(quickstart, overrides=["budget.total_steps=-1"])
        self.assertEqual(bad.exception.code, grpc.StatusCode.INVALID_ARGUMENT)
        self.assertIn("total_steps", str(bad.exception))
        with self.assertRaises(CosafeError) as unknown:
            self.client.metric_keys("0123456789abcdef0123456789abcdef")
        self.assertEqual(unknown.exception.code, grpc.StatusCode.NOT_FOUND)
        down = CosafeClient("127.0.0.1:1", "127.0.0.1:1", timeout=2.0)
        with self.assertRaises(CosafeError) as unavailable:
            down.get("x")
        self.assertEqual(unavailable.exception.code, grpc.StatusCode.UNAVAILABLE)
        down.close()


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--learner", required=True)
    parser.add_argument("--metrics-store", required=True)
    parser.add_argument("--examples", required=True)
    ARGS, rest = parser.parse_known_args()
    unittest.main(argv=[sys.argv[0]] + rest, verbosity=2)
