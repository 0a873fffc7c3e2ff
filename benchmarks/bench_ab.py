"""Before/after timing of the study's 2-DOF paths on two source trees (interleaved).

    python benchmarks/bench_ab.py OLD_SRC NEW_SRC [--rounds 3] [--calls 7] [--cpu] [--chain]

Each round runs, for OLD then NEW, a fresh interpreter with ``PYTHONPATH=<src>`` that times
(after a warm-up, one thread, the median of --calls calls): a 20-case imposed batch, a
10 x 10 imposed map, a 10 x 10 S3 map at fixed gains (200 s, from rest) and one S2 tuning
(40 s horizon, 3 starts). Medians over the rounds, and the median of the rounds' after/before ratios (one round's
two trees run minutes apart at most); the load average is printed with each round (the machine may be shared).
``--chain`` times instead the 100-element string of ``bench_chain.py`` (the implicit
integrator, one ``simulate_batch`` call: the whole run, its set-up and its kernel, medians
of --calls; both trees must know strings from geometry).
``--cpu`` times the child's CPU time (``time.process_time``) instead of the wall clock: on a
shared machine the wall clock also counts the time the child waited for a core.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys

CHILD = r'''
import json, sys, time, numpy as np
clock = time.process_time if "--cpu" in sys.argv else time.perf_counter
CALLS = int(sys.argv[sys.argv.index("--calls") + 1])
# the flat layout's module names: they import in every tree, before and after the
# subpackages (stickslip.MOVED), so one child script times both
from stickslip.simulation import simulate_batch, SimSettings
from stickslip.maps import run_map
from stickslip.tuning import tune
rpm = np.linspace(40, 160, 10); wob = np.linspace(100, 300, 10)
R, W = np.meshgrid(rpm[::2], wob[::3])
def batch():
    return simulate_batch(R.ravel(), W.ravel(), workers=1)
def imap():
    return run_map("imposed", rpm, wob, workers=1, progress=False, checkpoint=False)
def s3map():
    return run_map("s3", rpm, wob, gains={"kP": 100.0, "kD": 500.0, "kW": 2.0}, workers=1,
                   progress=False, checkpoint=False)
def tun():
    return tune("s2", 70, 260, settings=SimSettings(duration=40.0), starts=3, seed=5, workers=1)
out = {}
for name, f in (("batch20", batch), ("map_imposed_10x10", imap), ("map_s3_10x10", s3map),
                ("tune_s2", tun)):
    f()
    ts = []
    for _ in range(CALLS):  # a single call of tens of ms scatters by 30 % on a shared VM
        t = clock(); f(); ts.append(clock() - t)
    out[name] = sorted(ts)[len(ts) // 2]
print(json.dumps(out))
'''


CHAIN_CHILD = r'''
import json, os, sys
for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[v] = "1"
sys.path.insert(0, sys.argv[sys.argv.index("--bench") + 1])
import bench_chain as B
CALLS = int(sys.argv[sys.argv.index("--calls") + 1])
r = B.engine_runs(B.params_100(), CALLS, "implicit")
w = dict(zip(("run", "setup", "kernel"), r[6:9] if "--cpu" in sys.argv else r[0:3]))
print(json.dumps(w))
'''


def run(src, cpu=False, calls=7, chain=False):
    env = {**os.environ, "PYTHONPATH": src}
    extra = ["--bench", os.path.dirname(os.path.abspath(__file__))] if chain else []
    r = subprocess.run([sys.executable, "-c", CHAIN_CHILD if chain else CHILD, "--calls",
                        str(calls)] + (["--cpu"] if cpu else []) + extra, env=env,
                       capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main():
    old, new = sys.argv[1], sys.argv[2]
    rounds = int(sys.argv[sys.argv.index("--rounds") + 1]) if "--rounds" in sys.argv else 3
    calls = int(sys.argv[sys.argv.index("--calls") + 1]) if "--calls" in sys.argv else 7
    res = {"old": [], "new": []}
    for k in range(rounds):
        for tag, src in (("old", old), ("new", new)):
            res[tag].append(run(src, "--cpu" in sys.argv, calls, "--chain" in sys.argv))
            print(f"round {k} {tag}: {res[tag][-1]}  load {os.getloadavg()[0]:.2f}", flush=True)
    # the machine's speed drifts over minutes: the ratio of the two trees within a round
    # (adjacent in time) is steadier than the ratio of the two medians
    print(f"{'case':22s} {'before s':>9s} {'after s':>9s} {'after/before':>12s} "
          f"{'median of rounds':>16s}")
    for name in res["old"][0]:
        a = statistics.median(r[name] for r in res["old"])
        b = statistics.median(r[name] for r in res["new"])
        paired = statistics.median(n[name] / o[name] for o, n in zip(res["old"], res["new"]))
        print(f"{name:22s} {a:9.3f} {b:9.3f} {b / a:12.3f} {paired:16.3f}")


if __name__ == "__main__":
    main()
