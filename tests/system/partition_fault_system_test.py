#!/usr/bin/env python3
"""Network partition between two "hosts" (issue 9), run under tools/netns-run.

This test's own network namespace (host A: metrics store, learner, policy
server, safety filter) and a second namespace it creates (host B: the
env-sim) are joined by one veth pair, 10.77.0.1/30 <-> 10.77.0.2/30; Fast
DDS runs over it with unicast discovery (a profile per host, allowed by
libs/transport/netns_guard.h: both namespaces hold only lo and the veth).
During a training run the link is cut for CUT_S seconds:

  * the learner stalls: its training step does not move while the link is
    down (no transition crosses), and nothing fails;
  * after the link is restored the run resumes and FINISHES, with a
    training-metric point at every logging step (nothing lost or corrupted).

Exit code 0 when every check holds; the checks print what they measured.
"""

import glob
import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time

SOURCE_DIR = os.environ["COSAFE_SOURCE_DIR"]
BUILD_DIR = os.environ["COSAFE_BUILD_DIR"]
CUT_S = float(os.environ.get("COSAFE_PARTITION_SECONDS", "8"))
STEPS = 12000
METRICS_EVERY = 1000
ADDR_A, ADDR_B = "10.77.0.1", "10.77.0.2"
BASE_PORT = 56051

FAILURES = []


def check(condition, message):
    print(("ok   " if condition else "FAIL ") + message, flush=True)
    if not condition:
        FAILURES.append(message)


def binary(name):
    for pattern in (f"{BUILD_DIR}/services/*/{name}", f"{BUILD_DIR}/clients/cli/{name}"):
        found = sorted(glob.glob(pattern))
        if found:
            return found[0]
    raise SystemExit(f"{name} not found under {BUILD_DIR}")


def sh(*argv):
    subprocess.run(list(argv), check=True)


def fastdds_profile(path, own, peers):
    locator = lambda a: f"<locator><udpv4><address>{a}</address></udpv4></locator>"
    with open(path, "w", encoding="utf-8") as f:
        f.write(f"""<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>
 <transport_descriptors><transport_descriptor>
  <transport_id>cosafe_udpv4_veth</transport_id><type>UDPv4</type>
  <interfaceWhiteList><address>{own}</address></interfaceWhiteList>
  <maxInitialPeersRange>32</maxInitialPeersRange>
  <sendBufferSize>4194304</sendBufferSize><receiveBufferSize>4194304</receiveBufferSize>
 </transport_descriptor></transport_descriptors>
 <participant profile_name="cosafe_participant"><rtps>
  <useBuiltinTransports>false</useBuiltinTransports>
  <userTransports><transport_id>cosafe_udpv4_veth</transport_id></userTransports>
  <defaultUnicastLocatorList>{locator(own)}</defaultUnicastLocatorList>
  <builtin>
   <discovery_config><discoveryProtocol>SIMPLE</discoveryProtocol></discovery_config>
   <avoid_builtin_multicast>true</avoid_builtin_multicast>
   <metatrafficUnicastLocatorList>{locator(own)}</metatrafficUnicastLocatorList>
   <initialPeersList>{"".join(locator(p) for p in peers)}</initialPeersList>
  </builtin>
 </rtps></participant>
</profiles></dds>
""")


def train_points(db, run_id):
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
        return [r[0] for r in c.execute(
            "SELECT step FROM metrics WHERE run_id = ? AND key = 'train/mean_return' "
            "ORDER BY step", (run_id,))]


def newest_run(db):
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
            row = c.execute("SELECT run_id, status, status_reason FROM runs "
                            "ORDER BY start_time_ms DESC LIMIT 1").fetchone()
            return row
    except sqlite3.Error:
        return None


def main():
    work = tempfile.mkdtemp(prefix="cosafe_partition_")
    db = os.path.join(work, "cosafe.db")
    procs = []
    holder = subprocess.Popen(["unshare", "--net", "sleep", "3600"])
    nsenter = ["nsenter", f"--net=/proc/{holder.pid}/ns/net"]
    try:
        time.sleep(0.2)
        sh("ip", "link", "add", "cosafe-a", "type", "veth", "peer", "name", "cosafe-b")
        sh("ip", "link", "set", "cosafe-b", "netns", str(holder.pid))
        sh("ip", "addr", "add", f"{ADDR_A}/30", "dev", "cosafe-a")
        sh("ip", "link", "set", "cosafe-a", "up")
        sh(*nsenter, "ip", "link", "set", "lo", "up")
        sh(*nsenter, "ip", "addr", "add", f"{ADDR_B}/30", "dev", "cosafe-b")
        sh(*nsenter, "ip", "link", "set", "cosafe-b", "up")
        profile_a, profile_b = os.path.join(work, "a.xml"), os.path.join(work, "b.xml")
        fastdds_profile(profile_a, ADDR_A, [ADDR_A, ADDR_B])
        fastdds_profile(profile_b, ADDR_B, [ADDR_B, ADDR_A])
        dds_a = ["--transport", "fastdds", "--dds-profile", profile_a]
        dds_b = ["--transport", "fastdds", "--dds-profile", profile_b]
        metrics = f"127.0.0.1:{BASE_PORT + 1}"
        policy = f"127.0.0.1:{BASE_PORT + 11}"
        filt = f"127.0.0.1:{BASE_PORT + 12}"
        env = f"{ADDR_B}:{BASE_PORT + 10}"
        learner = f"127.0.0.1:{BASE_PORT}"
        services = [
            ("metrics-store", [binary("cosafe-metrics-store"), "--listen", metrics, "--db", db],
             metrics, "cosafe.metrics.v1.MetricsStore"),
            ("policy-server", [binary("cosafe-policy-server"), "--listen", policy] + dds_a,
             policy, "cosafe.policy.v1.PolicyServer"),
            ("safety-filter", [binary("cosafe-safety-filter"), "--listen", filt] + dds_a,
             filt, "cosafe.safetyfilter.v1.SafetyFilter"),
            ("env-sim", nsenter + [binary("cosafe-env-sim"), "--listen", env, "--insecure"] + dds_b,
             env, "cosafe.envsim.v1.EnvSim"),
            ("learner", [binary("cosafe-learner"), "--listen", learner, "--metrics-store", metrics,
                         "--policy-server", policy, "--safety-filter", filt, "--env-sim", env]
             + dds_a, learner, "cosafe.experiments.v1.Experiments"),
        ]
        # The opt-in of libs/transport/netns_guard.h for the veth addresses.
        env = dict(os.environ, COSAFE_DDS_ALLOW_VETH="1")
        for name, argv, address, health in services:
            log = open(os.path.join(work, f"{name}.log"), "wb")
            procs.append((name, subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                                 env=env)))
            r = subprocess.run([binary("cosafe-health"), address, "--service", health,
                                "--wait-ms", "30000"], capture_output=True, text=True)
            if r.returncode != 0:
                print(open(os.path.join(work, f"{name}.log")).read())
                raise SystemExit(f"{name} did not become healthy: {r.stderr}")
            print(f"{name}: SERVING on {address}", flush=True)

        submit_out = os.path.join(work, "submit.out")
        submit = subprocess.Popen(
            [binary("cosafe"), "submit", f"{SOURCE_DIR}/examples/quickstart.yaml", "--variant",
             "quick", "--set", f"budget.total_steps={STEPS}", "--watch", "--server", learner],
            stdout=open(submit_out, "w"), stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 120
        run_id = None
        while time.monotonic() < deadline:
            row = newest_run(db)
            if row:
                run_id = row[0]
                if len(train_points(db, run_id)) >= 2:
                    break
            time.sleep(0.5)
        check(run_id is not None and len(train_points(db, run_id)) >= 2,
              "the run trains across the veth link before the cut")

        sh("ip", "link", "set", "cosafe-a", "down")
        t_cut = time.monotonic()
        time.sleep(1.0)  # what was in flight is consumed
        before = len(train_points(db, run_id))
        time.sleep(max(0.0, CUT_S - 1.0))
        during = len(train_points(db, run_id))
        sh("ip", "link", "set", "cosafe-a", "up")
        print(f"link down for {time.monotonic() - t_cut:.1f} s: training points {before} -> "
              f"{during}", flush=True)
        check(during == before, "the learner stalls while the link is down")
        check(submit.poll() is None, "the run is still alive during the cut")

        t_up = time.monotonic()
        resumed = None
        while time.monotonic() < t_up + 60:
            if len(train_points(db, run_id)) > during:
                resumed = time.monotonic() - t_up
                break
            time.sleep(0.2)
        check(resumed is not None, "training resumes after the link is restored"
              + (f" ({resumed:.1f} s)" if resumed is not None else ""))
        submit.wait(timeout=300)
        out = open(submit_out).read()
        check("RUN_STATUS_FINISHED" in out, "the run FINISHES")
        row = newest_run(db)
        check(row is not None and row[1] == "FINISHED", f"stored status FINISHED ({row})")
        steps = train_points(db, run_id)
        gaps = [(a, b) for a, b in zip(steps, steps[1:])
                if b // METRICS_EVERY != a // METRICS_EVERY + 1]
        check(not gaps and steps and steps[-1] >= STEPS - METRICS_EVERY,
              f"a training point at every logging step ({len(steps)} points, gaps {gaps})")
    finally:
        for name, p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
            print(f"{name}: exit {p.returncode}", flush=True)
        holder.kill()
        holder.wait()
        subprocess.run(["ip", "link", "del", "cosafe-a"], stderr=subprocess.DEVNULL)
        if FAILURES:
            print(f"logs kept in {work}")
    if FAILURES:
        print(f"{len(FAILURES)} check(s) failed")
        return 1
    print("all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
