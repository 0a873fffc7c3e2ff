"""Benchmark: ``compare`` of s1, s2, s3, s4 and imposed on a 10 x 10 grid of the study's
string (target: six strategies, the field controllers among them, under 2
minutes on this machine).

Times ``run_compare(strategies, rpm, wob)`` end to end at the study's defaults (grid 40-160
RPM x 100-300 kN, 10 x 10; 200 s from rest; every strategy with free gains tuned per point
as ``stickslip map`` tunes it), after a warm-up on a 2 x 2 grid (numba's compiled code
loaded), all cores unless --workers. Prints the time of each strategy's map, the total and
the scoreboard; the CPU time (``time.process_time``, all threads) is printed too, since on
a shared machine the wall clock also counts the time waited for a core. The field's
controllers are added with --strategies (``pi``, ``softtorque``, ``ztorque`` at their rules,
``pi-tuned`` tuned per point); --config runs on another string.

    python benchmarks/bench_compare.py
    python benchmarks/bench_compare.py --strategies s1,s3,pi-tuned,softtorque,ztorque,s3-observed
    python benchmarks/bench_compare.py --config examples/land_well_5km.toml --n 4 \
        --strategies imposed,s1,s3,s3-observed,pi,softtorque,ztorque
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from stickslip.sweeps.compare import run_compare


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--strategies", default="s1,s2,s3,s4,imposed")
    p.add_argument("--n", type=int, default=10, help="grid points per axis (default 10)")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--config", default=None, help="a string's TOML (default the study's)")
    a = p.parse_args()
    names = a.strategies.split(",")
    params = None
    if a.config:
        from stickslip.models.parameters import Parameters
        params = Parameters.from_toml(a.config)
    rpm, wob = np.linspace(40.0, 160.0, a.n), np.linspace(100.0, 300.0, a.n)
    run_compare(names, rpm[:2], wob[:2], params=params, workers=a.workers,
                progress=False)  # warm-up
    times = {}
    t_all = time.perf_counter()
    maps = {}
    for s in names:  # one at a time, to time each; the same calls run_compare makes
        t0, c0 = time.perf_counter(), time.process_time()
        maps[s] = run_compare([s], rpm, wob, params=params, workers=a.workers,
                              progress=False).maps[s]
        times[s] = (time.perf_counter() - t0, time.process_time() - c0)
    total = time.perf_counter() - t_all
    from stickslip.sweeps.compare import CompareResult, SCORE_KEYS
    board = CompareResult(maps).scoreboard()
    string = a.config or "the study's string"
    print(f"compare of {len(names)} strategies on a {a.n} x {a.n} grid of {string}, "
          f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")
    for s in names:
        print(f"  {s:>10}: {times[s][0]:7.1f} s (CPU {times[s][1]:7.1f} s)  " + "  ".join(
            f"{k} {board[s][k]:.4g}" for k in SCORE_KEYS))
    cpu = sum(c for _, c in times.values())
    print(f"total {total:.1f} s wall clock, {cpu:.1f} s CPU (all threads; on an idle machine "
          f"the wall clock is about CPU / threads)")


if __name__ == "__main__":
    main()
