"""Benchmark: a 40 x 40 imposed-speed stability map, stickslip vs a loop of scipy solve_ivp
(bar 100x, aim 1000x).

stickslip   ``run_map("imposed", rpm, wob)`` end to end (prepare, compiled RK4 batch on all
            cores with early exit, metrics, dataset), from rest, 200 s horizon, median of
            --repeats runs after one warm-up; also on one thread, and once without early exit.
baseline    the same points, one ``scipy.integrate.solve_ivp(method="RK45", rtol=1e-6)``
            each (atol at scipy's default 1e-6; the 1-DOF model of docs/model.md §5 in absolute
            coordinates, plain Python right-hand side with ``math``), from rest over 200 s,
            SSS from the bit speed sampled every 0.01 s in the second half. One core.

A full 1600-point baseline takes ~15 minutes, so by default only --baseline-points K points
(drawn without replacement from the grid with --seed) are solved and the time of the whole
grid is extrapolated as (mean time per point) x (number of grid points); the output says so.
--full-baseline solves every point instead. The SSS of both methods at the sampled points is
compared as a sanity check (both integrate the same model; they differ by integration error
only).

    python benchmarks/bench_map.py                          # 64 sampled baseline points
    python benchmarks/bench_map.py --baseline-points 200
    python benchmarks/bench_map.py --full-baseline          # ~15 min
"""
from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp

from stickslip.sweeps.maps import run_map
from stickslip.models.systems import RPM
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings


def _timed(fn, repeats):
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times, out


def baseline_point(rpm, wob, params, duration=200.0, sample=0.01):
    """SSS of one point by solve_ivp (RK45, rtol 1e-6), from rest; returns (sss, seconds)."""
    s, law = params.string, params.bit_rock
    inertia, k, c = s.inertia_bit, s.stiffness, s.damping
    b0, b1, b2, b3, wcal = law.b0, law.b1, law.b2, law.b3, law.wob_calibration
    wr = rpm * RPM
    scale = b0 * wob / wcal

    def rhs(t, y):
        thb, w = y
        tbit = -scale * (math.tanh(b1 * w) + b2 * w / (1.0 + b3 * w * w))
        return [w, (-k * (thb - wr * t) - c * (w - wr) + tbit) / inertia]

    t_eval = np.linspace(duration / 2, duration, int(round(duration / 2 / sample)) + 1)
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, duration), [0.0, 0.0], method="RK45", rtol=1e-6, t_eval=t_eval)
    elapsed = time.perf_counter() - t0
    w = sol.y[1]
    return (w.max() - w.min()) / (2 * wr), elapsed


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--grid", type=int, default=40, help="N for the N x N map (default 40)")
    p.add_argument("--repeats", type=int, default=5, help="stickslip map repeats (median)")
    p.add_argument("--baseline-points", type=int, default=64,
                   help="solve_ivp points sampled from the grid (default 64)")
    p.add_argument("--baseline-repeats", type=int, default=1,
                   help="repeats of the sampled solve_ivp loop (median of its totals)")
    p.add_argument("--full-baseline", action="store_true", help="solve every grid point")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled points")
    a = p.parse_args(argv)

    n = a.grid
    rpm = np.linspace(40.0, 160.0, n)
    wob = np.linspace(100.0, 300.0, n)
    params = Parameters()
    total_points = n * n

    run_map(rpm=rpm[:2], wob=wob[:2], progress=False)  # warm-up: load the compiled kernels
    med, times, result = _timed(lambda: run_map(rpm=rpm, wob=wob, progress=False), a.repeats)
    med1, times1, _ = _timed(lambda: run_map(rpm=rpm, wob=wob, progress=False, workers=1),
                             a.repeats)
    t_full, _, full = _timed(lambda: run_map(rpm=rpm, wob=wob, progress=False,
                                             settings=SimSettings(early_exit=False)), 1)
    status, counts = np.unique(result.status, return_counts=True)

    R, W = np.meshgrid(rpm, wob)
    pts = np.arange(total_points)
    if not a.full_baseline:
        k = min(a.baseline_points, total_points)
        pts = np.sort(np.random.default_rng(a.seed).choice(total_points, size=k, replace=False))
    totals = []
    per_point = None
    base_sss = None
    for _ in range(max(1, a.baseline_repeats)):
        res = [baseline_point(R.flat[i], W.flat[i], params) for i in pts]
        base_sss = np.array([r[0] for r in res])
        per_point = np.array([r[1] for r in res])
        totals.append(per_point.sum())
    sampled_total = statistics.median(totals)
    mean_pp = sampled_total / pts.size
    est_total = mean_pp * total_points
    dsss = np.abs(base_sss - result.sss.flat[pts])

    print(f"imposed-speed stability map, {n} x {n} = {total_points} points, from rest, "
          f"200 s horizon (the study's grid ranges 40-160 RPM, 100-300 kN)")
    print(f"  stickslip run_map, all cores : median {med:.3f} s over {a.repeats} runs "
          f"({', '.join(f'{t:.3f}' for t in times)})")
    print(f"  stickslip run_map, 1 thread  : median {med1:.3f} s")
    print(f"  stickslip without early exit : {t_full:.3f} s (1 run); "
          f"max |SSS difference| vs early exit {np.max(np.abs(full.sss - result.sss)):.2e}")
    print(f"  early-exit status counts     : "
          f"{', '.join(f'{s} {c}' for s, c in zip(status, counts))}")
    if a.full_baseline:
        print(f"  solve_ivp RK45 rtol 1e-6 loop: {sampled_total:.1f} s for all {total_points} "
              f"points (measured, one core)")
    else:
        print(f"  solve_ivp RK45 rtol 1e-6 loop: {sampled_total:.1f} s for {pts.size} sampled "
              f"points (seed {a.seed}), {mean_pp * 1e3:.0f} ms/point mean, "
              f"{np.median(per_point) * 1e3:.0f} ms median, one core")
        print(f"                                 EXTRAPOLATED to {total_points} points: "
              f"{est_total:.0f} s = mean per point x {total_points}")
    print(f"  SSS agreement at the sampled points: max |stickslip - solve_ivp| = "
          f"{dsss.max():.2e}, median {np.median(dsss):.2e}")
    kind = "measured" if a.full_baseline else "extrapolated"
    print(f"  speed-up ({kind} baseline / stickslip median): {est_total / med:.0f}x on all "
          f"cores, {est_total / med1:.0f}x on one thread (bar 100x, aim 1000x)")


if __name__ == "__main__":
    main()
