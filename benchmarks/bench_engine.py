"""Benchmark: the compiled batch engine against a plain loop of scipy solve_ivp
(target >= 100x per simulation on one core at equal SSS accuracy, more on all cores).

cases       N imposed-speed operating points spread over the study's default grid (40..160 RPM
            x 100..300 kN; default 20 = 5 speeds x 4 weights), from rest, 200 s horizon,
            SSS over the second half (docs/model.md §6).
stickslip   ``simulate_batch`` over all cases in one call (prepare, compiled RK4, metrics),
            on 1 thread and on all cores, with early exit on (default) and off; median of
            --repeats batches after one warm-up (JIT compile excluded), divided by N.
baseline    one ``solve_ivp(method="RK45", rtol=1e-6)`` per case (scipy's default atol 1e-6)
            on the study's 1-DOF equations in absolute coordinates, plain Python right-hand side
            with ``math``, SSS from the bit speed sampled every 0.01 s in the second half
            (t_eval). One core; median of --repeats loops, divided by N.
accuracy    each method's |SSS - SSS_ref| per case, SSS_ref from DOP853 at rtol = atol = 1e-10
            with dense output sampled every 1 ms over the window (solved once, not timed).

    python benchmarks/bench_engine.py            # 20 cases, 5 repeats (~1-2 min on 2 cores)
    python benchmarks/bench_engine.py --quick    # 6 cases, 2 repeats (~20 s)
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time

import numba
import numpy as np
import scipy
from scipy.integrate import solve_ivp

import stickslip
from stickslip.models.systems import RPM
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, simulate_batch

DURATION = 200.0


def cases(n_rpm, n_wob):
    r, w = np.meshgrid(np.linspace(40.0, 160.0, n_rpm), np.linspace(100.0, 300.0, n_wob))
    return r.ravel(), w.ravel()


def make_rhs(rpm, wob, params):
    """The study's 1-DOF model (§3, §5): I thb'' + k (thb - w t) + c (thb' - w) = T_bit(thb')."""
    s, law = params.string, params.bit_rock
    inertia, k, c = s.inertia_bit, s.stiffness, s.damping
    b1, b2, b3 = law.b1, law.b2, law.b3
    scale = law.b0 * wob / law.wob_calibration
    wr = rpm * RPM

    def rhs(t, y):
        thb, w = y
        tbit = -scale * (math.tanh(b1 * w) + b2 * w / (1.0 + b3 * w * w))
        return [w, (-k * (thb - wr * t) - c * (w - wr) + tbit) / inertia]
    return rhs


def scipy_sss(rpm, wob, params, sample=0.01):
    t_eval = np.linspace(DURATION / 2, DURATION, int(round(DURATION / 2 / sample)) + 1)
    sol = solve_ivp(make_rhs(rpm, wob, params), (0.0, DURATION), [0.0, 0.0], method="RK45",
                    rtol=1e-6, t_eval=t_eval)
    w = sol.y[1]
    return (w.max() - w.min()) / (2 * rpm * RPM)


def reference_sss(rpm, wob, params):
    sol = solve_ivp(make_rhs(rpm, wob, params), (0.0, DURATION), [0.0, 0.0], method="DOP853",
                    rtol=1e-10, atol=1e-10, dense_output=True)
    t = np.linspace(DURATION / 2, DURATION, int(round(DURATION / 2 / 1e-3)) + 1)
    w = sol.sol(t)[1]
    return (w.max() - w.min()) / (2 * rpm * RPM)


def timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def cpu_name():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="6 cases, 2 repeats")
    p.add_argument("--repeats", type=int, default=None, help="timing repeats (median; default 5)")
    a = p.parse_args(argv)
    n_rpm, n_wob = (3, 2) if a.quick else (5, 4)
    repeats = a.repeats or (2 if a.quick else 5)
    params = Parameters()
    rpm, wob = cases(n_rpm, n_wob)
    n = rpm.size
    cores = numba.config.NUMBA_NUM_THREADS

    print(f"stickslip {stickslip.__version__}, numpy {np.__version__}, scipy {scipy.__version__}, "
          f"numba {numba.__version__}, Python {platform.python_version()}")
    print(f"machine: {cpu_name()}, {os.cpu_count()} logical cores (numba threads {cores})")
    print(f"cases: {n} imposed-speed points ({n_rpm} speeds 40..160 RPM x {n_wob} weights "
          f"100..300 kN), from rest, {DURATION:g} s horizon; median of {repeats} repeats\n")

    t0 = time.perf_counter()
    simulate_batch([100.0], [245.0], settings=SimSettings(duration=1.0))  # JIT warm-up
    print(f"engine warm-up (JIT compile or cache load): {time.perf_counter() - t0:.2f} s")

    engine = {}
    for early in (True, False):
        settings = SimSettings(duration=DURATION, early_exit=early)
        for workers in (1, cores):
            med, res = timed(lambda: simulate_batch(rpm, wob, settings=settings,
                                                    workers=workers), repeats)
            engine[(early, workers)] = (med / n, res.metrics["sss"], res.steps)

    med, scipy_vals = timed(lambda: np.array([scipy_sss(r, w, params) for r, w in zip(rpm, wob)]),
                            repeats)
    scipy_per = med / n

    t0 = time.perf_counter()
    ref = np.array([reference_sss(r, w, params) for r, w in zip(rpm, wob)])
    print(f"reference (DOP853, rtol 1e-10, untimed in the comparison): {time.perf_counter() - t0:.1f} s\n")

    def err(x):
        e = np.abs(x - ref)
        return f"{e.max():9.2e} {np.median(e):9.2e}"

    print(f"{'method':<38} {'ms/sim':>9} {'speed-up':>9} {'max|dSSS|':>9} {'median':>9}")
    print(f"{'scipy solve_ivp RK45 rtol 1e-6, 1 core':<38} {scipy_per * 1e3:9.3f} {1.0:9.1f} "
          f"{err(scipy_vals)}")
    for (early, workers), (per, sss, steps) in engine.items():
        label = f"stickslip, early exit {'on ' if early else 'off'}, {workers} core{'s' if workers > 1 else ''}"
        print(f"{label:<38} {per * 1e3:9.3f} {scipy_per / per:9.1f} {err(sss)}")
    on, off = engine[(True, 1)][2], engine[(False, 1)][2]
    print(f"\nRK4 steps per case: {off.mean():.0f} without early exit, {on.mean():.0f} with "
          f"(early exit skips {1 - on.sum() / off.sum():.0%} of the steps)")
    stick = int((ref > 0.1).sum())
    print(f"regimes: {stick} of {n} cases in stick-slip (SSS_ref > 0.1), {n - stick} stable; "
          f"SSS_ref from {ref.min():.3g} to {ref.max():.3g}")
    print("speed-up = scipy ms/sim / stickslip ms/sim (all-core rows: throughput of the batch "
          "per simulation against the one-core scipy loop)")


if __name__ == "__main__":
    main()
