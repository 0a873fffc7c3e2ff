"""Benchmark: the N-node chain engine on a long string (issue 11).

string      examples/land_well_5km.toml discretised to 100 elements (96 over the 5000 m of
            drill pipe, 4 over the 200 m of collars), its modal damping (xi = 0.05)
case        60 RPM, 200 kN, imposed top-drive speed, from rest, 200 s (SSS over the second
            half), one core
stickslip   ``simulate(..., record=False)`` with workers=1: prepare (the step from the chain
            Jacobian's spectral radius, the equilibrium, kappa) + compiled RK4 + metrics;
            median of --repeats after a warm-up; also the run alone (engine.run_arrays) and
            its step count, with early exit on (default) and off
scipy       ``solve_ivp`` on the same chain and bit law (numpy right-hand side, O(N) with
            array slices): BDF with the Jacobian's sparsity pattern given (what a Python user
            would pick for a stiff chain) and RK45, rtol 1e-6, over --scipy-horizon seconds
            (default 10 s, since a 200 s run takes minutes); its time per simulated second is
            scaled to 200 s for the ratio (stated as such in the output)

    python benchmarks/bench_chain.py             # 3 repeats, scipy over 10 s
    python benchmarks/bench_chain.py --quick     # 1 repeat, scipy over 2 s
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.integrate import solve_ivp

from stickslip import engine as E
from stickslip.models import RPM
from stickslip.parameters import Parameters
from stickslip.simulation import SimSettings, prepare, simulate

ROOT = Path(__file__).resolve().parents[1]
RPM_, WOB = 60.0, 200.0
DURATION = 200.0


def params_100():
    p = Parameters.from_toml(ROOT / "examples" / "land_well_5km.toml")
    g = p.string
    secs = (replace(g.sections[0], elements=96), replace(g.sections[1], elements=4))
    return replace(p, string=replace(g, sections=secs))


def time_engine(p, repeats, early_exit=True):
    s = SimSettings(duration=DURATION, early_exit=early_exit)
    simulate(RPM_, WOB, params=p, settings=s, record=False)  # warm-up (compile, caches)
    whole, run = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = simulate(RPM_, WOB, params=p, settings=s, record=False)
        whole.append(time.perf_counter() - t0)
        fp, ip, z0 = prepare(RPM_, WOB, params=p, settings=s)
        t0 = time.perf_counter()
        out, st, _ = E.run_arrays(fp, ip, z0, workers=1)
        run.append(time.perf_counter() - t0)
    return statistics.median(whole), statistics.median(run), int(out[0, E.O_STEPS]), r, fp[0, E.F_DT]


def scipy_rhs(p):
    c = p.chain()
    n = c.inertia.size
    k, cr, ca, inv = c.stiffness, c.damping, c.absolute_damping, 1.0 / c.inertia
    law = p.bit_rock
    wr = RPM_ * RPM

    def f(t, y):
        th, w = y[:n - 1], y[n - 1:]  # free nodes 1..N (node 0 turns at w_ref)
        th_all = np.concatenate([[wr * t], th])
        w_all = np.concatenate([[wr], w])
        te = k * (th_all[:-1] - th_all[1:]) + cr * (w_all[:-1] - w_all[1:])
        acc = np.empty(n)
        acc[:-1] = 0.0
        acc[1:-1] = te[:-1] - te[1:]
        acc[-1] = te[-1] + law.torque(w_all[-1], WOB)
        acc -= ca * w_all
        return np.concatenate([w, (acc * inv)[1:]])

    m = n - 1
    pattern = sp.lil_matrix((2 * m, 2 * m))
    for i in range(m):
        pattern[i, m + i] = 1
        for j in (i - 1, i, i + 1):
            if 0 <= j < m:
                pattern[m + i, j] = 1
                pattern[m + i, m + j] = 1
    return f, np.zeros(2 * m), pattern.tocsr()


def time_scipy(p, horizon, method):
    f, y0, pattern = scipy_rhs(p)
    kw = {"jac_sparsity": pattern} if method in ("BDF", "Radau") else {}
    t0 = time.perf_counter()
    sol = solve_ivp(f, (0.0, horizon), y0, method=method, rtol=1e-6, **kw)
    return time.perf_counter() - t0, sol.nfev, sol.status


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scipy-horizon", type=float, default=10.0)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    if a.quick:
        a.repeats, a.scipy_horizon = 1, 2.0
    p = params_100()
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"string: {p.chain().elements} elements, {p.chain().inertia.size} nodes")
    for ee in (True, False):
        whole, run, steps, r, dt = time_engine(p, a.repeats, ee)
        print(f"stickslip early_exit={ee}: {whole * 1e3:.0f} ms per run (run alone "
              f"{run * 1e3:.0f} ms), {steps} steps of {dt * 1e3:.3f} ms, "
              f"{run / steps / p.chain().inertia.size * 1e9:.1f} ns per node-step; "
              f"SSS {r.sss:.4f} ({r.status})")
        if ee:
            base = whole
    for method in ("BDF", "RK45"):
        t, nfev, status = time_scipy(p, a.scipy_horizon, method)
        per_run = t / a.scipy_horizon * DURATION
        print(f"scipy {method} (rtol 1e-6) over {a.scipy_horizon:g} s: {t:.2f} s, {nfev} RHS "
              f"calls, status {status}; scaled to {DURATION:g} s: {per_run:.0f} s per run, "
              f"{per_run / base:.0f}x the engine's")
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
