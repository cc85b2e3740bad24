#!/usr/bin/python3
"""System test of deploy/local/cosafe-local-cluster (CTest
deploy_local_cluster_system_test, label system, run inside netns-run).

With the binaries of the build tree in COSAFE_BUILD_DIR: start the cluster,
check cluster.json and every process's grpc.health.v1 status, `status`,
`restart` (kill -9 and start again on the same port), and a clean `stop`
(every process exits 0). Only the services whose binaries already serve the
--listen host mode are started (the metrics store always does; the others
are probed: `--listen 127.0.0.1:0 --transport inproc` must print
"listening on"), and the learner only when it takes the cluster flags
(--metrics-store, --env-sim, ...): the test prints which. Launcher error
paths (a process that exits, one that never gets healthy, DDS outside a
network namespace, bad arguments) use stand-in scripts beside the real
metrics store.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import unittest

SOURCE_DIR = os.environ.get("COSAFE_SOURCE_DIR",
                            os.path.dirname(os.path.dirname(os.path.dirname(
                                os.path.abspath(__file__)))))
BUILD_DIR = os.environ.get("COSAFE_BUILD_DIR", os.path.join(SOURCE_DIR, "build", "release"))
LAUNCHER = os.path.join(SOURCE_DIR, "deploy", "local", "cosafe-local-cluster")
BASE_PORT = 51051
HOSTS = {"env-sim": "cosafe-env-sim", "policy-server": "cosafe-policy-server",
         "safety-filter": "cosafe-safety-filter"}
MIXED = {"env-sim": "fastdds", "safety-filter": "fastdds", "policy-server": "cyclonedds",
         "learner": "fastdds"}


def binary(name):
    for sub in ("metrics_store", "env_sim", "policy_server", "safety_filter", "learner", "common"):
        path = os.path.join(BUILD_DIR, "services", sub, name)
        if os.access(path, os.X_OK):
            return path
    return None


def serves_host_mode(path):
    """True when `path --listen 127.0.0.1:0 --transport inproc` prints
    "listening on" within 10 s (the --listen host mode is implemented)."""
    if path is None:
        return False
    p = subprocess.Popen([path, "--listen", "127.0.0.1:0", "--transport", "inproc"],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        deadline = time.monotonic() + 10
        line = ""
        while time.monotonic() < deadline and p.poll() is None:
            line = p.stdout.readline()
            if "listening on" in line:
                return True
            if not line:
                break
        return False
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        p.stdout.close()


def learner_takes_cluster_flags(path):
    if path is None:
        return False
    r = subprocess.run([path, "--help"], capture_output=True, text=True, check=False)
    return all(flag in r.stdout for flag in ("--metrics-store", "--policy-server",
                                              "--safety-filter", "--env-sim", "--transport"))


def launcher(*args, env=None):
    return subprocess.run([sys.executable, LAUNCHER] + list(args), capture_output=True,
                          text=True, check=False, env=env, timeout=300)


def pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def health(address, service):
    return subprocess.run([binary("cosafe-health"), address, "--service", service,
                           "--timeout-ms", "2000"], capture_output=True, text=True,
                          check=False).returncode


def write_script(path, body):
    with open(path, "w", encoding="ascii") as f:
        f.write("#!/bin/sh\n" + body + "\n")
    os.chmod(path, 0o755)


class LocalClusterTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.metrics_store = binary("cosafe-metrics-store")
        if cls.metrics_store is None or binary("cosafe-health") is None:
            raise unittest.SkipTest(f"cosafe-metrics-store / cosafe-health not built in {BUILD_DIR}")
        cls.roles = ["metrics-store"] + [r for r, b in HOSTS.items()
                                         if serves_host_mode(binary(b))]
        if len(cls.roles) == 4 and learner_takes_cluster_flags(binary("cosafe-learner")):
            cls.roles.append("learner")
        missing = [r for r in list(HOSTS) + ["learner"] if r not in cls.roles]
        print(f"local cluster test: starting {', '.join(cls.roles)}"
              + (f"; not yet serving the cluster contract: {', '.join(missing)}" if missing
                 else ""), file=sys.stderr, flush=True)

    def setUp(self):
        self.workdir = tempfile.mkdtemp(prefix="cosafe_cluster_")
        self.addCleanup(self.cleanup)

    def cleanup(self):
        path = os.path.join(self.workdir, "cluster.json")
        if os.path.exists(path):
            launcher("stop", "--workdir", self.workdir, "--timeout", "10")
        shutil.rmtree(self.workdir, ignore_errors=True)

    def only_flags(self):
        return [] if "learner" in self.roles else ["--only", ",".join(self.roles)]

    def load(self):
        with open(os.path.join(self.workdir, "cluster.json"), encoding="utf-8") as f:
            return json.load(f)

    def fake_bin_dir(self, env_sim_body):
        """A bin dir: the real metrics store and cosafe-health, and a stand-in
        cosafe-env-sim running `env_sim_body`."""
        d = os.path.join(self.workdir, "bin")
        os.makedirs(d)
        os.symlink(self.metrics_store, os.path.join(d, "cosafe-metrics-store"))
        os.symlink(binary("cosafe-health"), os.path.join(d, "cosafe-health"))
        write_script(os.path.join(d, "cosafe-env-sim"), env_sim_body)
        return d

    def test_start_health_restart_stop(self):
        env_sims = 2 if "env-sim" in self.roles else 1
        r = launcher("start", "--bin-dir", BUILD_DIR, "--workdir", self.workdir,
                     "--transport", "mixed", "--env-sims", str(env_sims),
                     "--base-port", str(BASE_PORT), "--timeout", "60", *self.only_flags())
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        if "learner" in self.roles:
            self.assertEqual(r.stdout.strip().splitlines()[-1], f"127.0.0.1:{BASE_PORT}")

        cluster = self.load()
        self.assertEqual(cluster["state"], "running")
        expected = {"metrics-store": BASE_PORT + 1}
        if "env-sim" in self.roles:
            expected.update({"env-sim-0": BASE_PORT + 10, "env-sim-1": BASE_PORT + 20})
        if "policy-server" in self.roles:
            expected["policy-server"] = BASE_PORT + 11
        if "safety-filter" in self.roles:
            expected["safety-filter"] = BASE_PORT + 12
        if "learner" in self.roles:
            expected["learner"] = BASE_PORT
        by_name = {p["name"]: p for p in cluster["processes"]}
        self.assertEqual(set(by_name), set(expected))
        pids = set()
        for name, port in expected.items():
            p = by_name[name]
            self.assertEqual(p["address"], f"127.0.0.1:{port}", name)
            self.assertTrue(pid_alive(p["pid"]), name)
            pids.add(p["pid"])
            role = p["role"]
            self.assertEqual(p["transport"], None if role == "metrics-store" else MIXED[role], name)
            if role != "metrics-store":
                self.assertEqual(os.path.basename(p["dds_profile"]),
                                 f"{MIXED[role]}_loopback.xml", name)
            self.assertEqual(health(p["address"], p["health_service"]), 0, name)
            self.assertTrue(os.path.getsize(p["log"]) > 0, f"{name}: empty log {p['log']}")
        self.assertEqual(len(pids), len(expected), "one process per service")
        if "learner" in self.roles:
            argv = by_name["learner"]["argv"]
            self.assertEqual(argv.count("--env-sim"), 2, argv)

        status = launcher("status", "--workdir", self.workdir)
        self.assertEqual(status.returncode, 0, status.stdout + status.stderr)
        for name in expected:
            self.assertIn(name, status.stdout)
        self.assertEqual(status.stdout.count("SERVING"), len(expected), status.stdout)

        # A killed policy-server (the metrics store when there is none yet)
        # comes back on the same port.
        victim = "policy-server" if "policy-server" in self.roles else "metrics-store"
        old_pid = by_name[victim]["pid"]
        r = launcher("restart", victim, "--workdir", self.workdir)
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        self.assertIn("killed by signal 9", r.stdout)
        restarted = {p["name"]: p for p in self.load()["processes"]}[victim]
        self.assertNotEqual(restarted["pid"], old_pid)
        self.assertFalse(pid_alive(old_pid))
        self.assertTrue(pid_alive(restarted["pid"]))
        self.assertEqual(restarted["address"], by_name[victim]["address"])
        self.assertEqual(restarted["restarts"], 1)
        self.assertEqual(health(restarted["address"], restarted["health_service"]), 0)
        with open(restarted["log"], encoding="utf-8") as f:
            self.assertIn("restarted after pid", f.read())
        if victim != "metrics-store":
            self.assertTrue(pid_alive(by_name["metrics-store"]["pid"]),
                            "the other processes keep running")

        r = launcher("stop", "--workdir", self.workdir, "--timeout", "30")
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        for name in expected:
            self.assertIn(f"{name}: exit 0", r.stdout)
        cluster = self.load()
        self.assertEqual(cluster["state"], "stopped")
        for p in cluster["processes"]:
            self.assertEqual(p["exit_code"], 0, p["name"])
            self.assertFalse(pid_alive(p["pid"]), p["name"])

    def test_each_vendor(self):
        if len(self.roles) == 1:
            self.skipTest("no DDS service serves --listen yet")
        for transport in ("fastdds", "cyclonedds"):
            with self.subTest(transport=transport):
                r = launcher("start", "--bin-dir", BUILD_DIR, "--workdir", self.workdir,
                             "--transport", transport, "--base-port", str(BASE_PORT + 100),
                             "--domain", "7", "--timeout", "60", *self.only_flags())
                self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
                for p in self.load()["processes"]:
                    if p["role"] != "metrics-store":
                        self.assertEqual(p["transport"], transport)
                        self.assertIn("7", p["argv"][p["argv"].index("--domain") + 1])
                r = launcher("stop", "--workdir", self.workdir)
                self.assertEqual(r.returncode, 0, r.stdout + r.stderr)

    def test_a_process_that_exits_is_named_with_its_log_and_the_rest_stopped(self):
        bin_dir = self.fake_bin_dir('echo "stand-in env-sim got: $*"\nexit 3')
        r = launcher("start", "--bin-dir", bin_dir, "--workdir", self.workdir,
                     "--only", "metrics-store,env-sim", "--base-port", str(BASE_PORT + 200),
                     "--timeout", "30")
        self.assertEqual(r.returncode, 1, r.stdout + r.stderr)
        self.assertIn("env-sim-0", r.stderr)
        self.assertIn("exit 3", r.stderr)
        self.assertIn("stand-in env-sim got: --listen 127.0.0.1:", r.stderr)  # the log's tail
        cluster = self.load()
        self.assertEqual(cluster["state"], "failed")
        for p in cluster["processes"]:
            self.assertFalse(pid_alive(p["pid"]), f"{p['name']} left running")

    def test_a_process_that_never_gets_healthy_times_out(self):
        bin_dir = self.fake_bin_dir('echo "stand-in env-sim, never serving"\nexec sleep 600')
        started = time.monotonic()
        r = launcher("start", "--bin-dir", bin_dir, "--workdir", self.workdir,
                     "--only", "env-sim", "--base-port", str(BASE_PORT + 300), "--timeout", "2")
        self.assertEqual(r.returncode, 1, r.stdout + r.stderr)
        self.assertLess(time.monotonic() - started, 30)
        self.assertIn("env-sim-0", r.stderr)
        self.assertIn("was not healthy within 2 s", r.stderr)
        self.assertIn("never serving", r.stderr)
        for p in self.load()["processes"]:
            self.assertFalse(pid_alive(p["pid"]), f"{p['name']} left running")

    def test_dds_refused_outside_a_network_namespace(self):
        bin_dir = self.fake_bin_dir("exec sleep 600")
        env = dict(os.environ, COSAFE_LOCAL_CLUSTER_INTERFACES="lo,eth0")
        r = launcher("start", "--bin-dir", bin_dir, "--workdir", self.workdir,
                     "--only", "metrics-store,env-sim", env=env)
        self.assertEqual(r.returncode, 1, r.stdout + r.stderr)
        self.assertIn("refusing to start DDS processes", r.stderr)
        self.assertIn("netns-run", r.stderr)
        self.assertFalse(os.path.exists(os.path.join(self.workdir, "cluster.json")))
        # Without DDS (the metrics store alone) the host network is fine.
        r = launcher("start", "--bin-dir", bin_dir, "--workdir", self.workdir,
                     "--only", "metrics-store", "--base-port", str(BASE_PORT + 400), env=env)
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        self.assertEqual(launcher("stop", "--workdir", self.workdir).returncode, 0)

    def test_bad_arguments_and_a_second_start_are_refused(self):
        for args, message in ((["--env-sims", "0"], "--env-sims must be >= 1"),
                              (["--only", "learner"], "the learner needs"),
                              (["--only", "nope"], "unknown service 'nope'"),
                              (["--transport", "mixed", "--dds-profile", LAUNCHER],
                               "--transport mixed")):
            r = launcher("start", "--bin-dir", BUILD_DIR, "--workdir", self.workdir, *args)
            self.assertEqual(r.returncode, 1, args)
            self.assertIn(message, r.stderr, args)
        r = launcher("start", "--bin-dir", BUILD_DIR, "--workdir", self.workdir,
                     "--only", "metrics-store", "--base-port", str(BASE_PORT + 500))
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        r = launcher("start", "--bin-dir", BUILD_DIR, "--workdir", self.workdir,
                     "--only", "metrics-store", "--base-port", str(BASE_PORT + 600))
        self.assertEqual(r.returncode, 1)
        self.assertIn("already runs", r.stderr)
        r = launcher("restart", "no-such", "--workdir", self.workdir)
        self.assertEqual(r.returncode, 1)
        self.assertIn("no process named 'no-such'", r.stderr)


if __name__ == "__main__":
    unittest.main(verbosity=2)
