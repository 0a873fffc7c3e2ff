"""Benchmark: the N-node engine on a 100-element string against scipy solve_ivp
(targets: <= 50 ms per run on one core, >= 100x scipy).

string      examples/land_well_5km.toml (5000 m of 5" pipe over 200 m of 6 1/2" collars,
            modal_ratio 0.05) with max_element_length = 52.1 m: 96 + 4 = 100 elements, 101
            nodes (the file's own 50 m gives 104).
case        imposed top-drive speed 60 RPM, 245 kN, from rest, 200 s, SSS over the second half.
stickslip   ``simulate_batch([60], [245], workers=1, record=False)`` with each integrator
            (SimSettings.integrator "rk4" and "implicit", docs/model.md §13.7), median of
            --repeats after one warm-up (JIT compile excluded); its set-up (``prepare``: the
            parts' records, step rule, as run_batch builds them: a long string's settle test
            deferred, its eigen-decomposition only if the run comes near its equilibrium; and
            the kernel's input built from them) and kernel (``run_cases``) timed apart. Wall clock and CPU time (``time.process_time``: one thread, so on a
            shared machine the CPU time is the number to compare; both printed).
scipy       what a Python user would write: the free nodes' M θ'' + C θ' + K θ = τ with the
            dense (M, K, C) of ``Chain.matrices()`` (node 0 prescribed at w_ref t), a numpy
            right-hand side, SSS from the bit speed every 0.01 s of the window (t_eval):
            * BDF, rtol 1e-6 (scipy's default atol), with the banded ``jac_sparsity`` pattern
              (the stiff solver a user would pick for a stiff chain),
            * LSODA, rtol 1e-6 (automatic stiffness switching, finite-difference Jacobian),
            * RK45, rtol 1e-6 (the default method; --rk45, slow: the stuck bit is stiff).
            One core (OMP/OPENBLAS threads 1); median of --repeats (wall clock and CPU time).
accuracy    each method's SSS against BDF at rtol = atol = 1e-9 (not timed).
paired      --paired rounds of one BDF run next to stickslip implicit: the median of the
            rounds' ratios (the machine's speed drifts between the medians above).

    python benchmarks/bench_chain.py                 # BDF and LSODA, 5 repeats, 5 paired rounds
    python benchmarks/bench_chain.py --repeats 1 --rk45
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import math
import platform
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy
import scipy.sparse as sp
from scipy.integrate import solve_ivp

RPM_60, WOB, DURATION, ELEMENT_LENGTH = 60.0, 245.0, 200.0, 52.1
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "land_well_5km.toml"


def params_100(parameters=None):
    """The 100-element string; ``parameters``: the Parameters class that reads it (default
    stickslip's; bench_trees.py passes each tree's)."""
    if parameters is None:
        from stickslip.models.parameters import Parameters as parameters
    p = parameters.from_toml(EXAMPLE)
    p = replace(p, string=replace(p.string, max_element_length=ELEMENT_LENGTH))
    assert p.chain().elements == 100, p.chain().elements
    return p


def user_problem(params, w_ref, wob):
    """rhs(t, u), u0, jac_sparsity of the free nodes 1..N, u = (θ_1..N, θ'_1..N)."""
    M, K, C = params.chain().matrices()
    n = K.shape[0] - 1
    inv_m = 1.0 / np.diag(M)[1:]
    kff, cff = K[1:, 1:], C[1:, 1:]
    k0, c0 = K[1:, 0], C[1:, 0]
    law = params.bit_rock

    def rhs(t, u):
        th, om = u[:n], u[n:]
        tau = -(kff @ th) - (cff @ om) - k0 * (w_ref * t) - c0 * w_ref
        tau[-1] += law.torque(om[-1], wob)
        return np.concatenate([om, tau * inv_m])

    band = sp.diags([1.0, 1.0, 1.0], [-1, 0, 1], shape=(n, n))
    sparsity = sp.bmat([[None, sp.identity(n)], [band, band]]).toarray() != 0
    return rhs, np.zeros(2 * n), sparsity


def scipy_run(params, method, rtol, atol=1e-6):
    w_ref = RPM_60 * math.pi / 30.0
    rhs, u0, sparsity = user_problem(params, w_ref, WOB)
    n = u0.size // 2
    t_eval = np.linspace(DURATION / 2, DURATION, round(DURATION / 2 / 0.01) + 1)
    kw = {"jac_sparsity": sparsity} if method == "BDF" else {}
    t0, c0 = time.perf_counter(), time.process_time()
    r = solve_ivp(rhs, (0.0, DURATION), u0, method=method, rtol=rtol, atol=atol,
                  t_eval=t_eval, **kw)
    el, cpu = time.perf_counter() - t0, time.process_time() - c0
    if not r.success:
        raise RuntimeError(f"{method}: {r.message}")
    w = r.y[2 * n - 1]
    return el, (w.max() - w.min()) / (2 * w_ref), r.nfev, cpu


def engine_runs(params, repeats, integrator):
    """(median s of a whole simulate_batch run, of its set-up (prepare: the parts' records,
    equilibrium, step rule, the kernel's input), of the kernel alone (run_cases, which runs
    a deferred settle test if it comes due); SSS; status; steps; median CPU s of the whole
    run, of its set-up, of its kernel)."""
    from stickslip.core.simulation import (
        SimSettings,
        prepare,
        run_cases,
        simulate_batch,
    )
    settings = SimSettings(duration=DURATION, integrator=integrator)
    go = lambda: simulate_batch([RPM_60], [WOB], params=params, settings=settings,
                                record=False, workers=1)
    go()  # warm-up: JIT compile (or load from the kernel cache)
    wall, cpu, res = [], [], None
    for _ in range(repeats):
        t, c = [time.perf_counter()], [time.process_time()]
        res = go()
        t.append(time.perf_counter())
        c.append(time.process_time())
        # the cases as run_batch prepares them (a long string's settle test deferred)
        cases = prepare([RPM_60], [WOB], params=params, settings=settings, lazy_settle=True)
        for _, prep in cases.groups:
            prep.loop()  # the kernel's input (records of the parts, steps, case values)
        t.append(time.perf_counter())
        c.append(time.process_time())
        run_cases(cases, settings, workers=1)
        t.append(time.perf_counter())
        c.append(time.process_time())
        wall.append(np.diff(t))
        cpu.append(np.diff(c))
    w, c = np.median(wall, axis=0), np.median(cpu, axis=0)
    return (w[0], w[1], w[2], float(res.metrics["sss"][0]), str(res.metrics["status"][0]),
            int(res.steps[0]), c[0], c[1], c[2])


def paired_ratios(params, rounds):
    """Per-round CPU-time ratios BDF / stickslip implicit: a round is one BDF run and, next
    to it in time, the median of 3 ``simulate_batch`` calls (the order alternating between
    rounds). The machine's speed drifts over seconds to minutes and moves both, so it
    cancels in each round's ratio, where the medians above are taken tens of seconds
    apart."""
    from stickslip.core.simulation import SimSettings, simulate_batch
    settings = SimSettings(duration=DURATION, integrator="implicit")

    def ours():
        c = time.process_time()
        simulate_batch([RPM_60], [WOB], params=params, settings=settings, record=False,
                       workers=1)
        return time.process_time() - c

    ours()  # warm-up: JIT compile
    ratios = []
    for r in range(rounds):
        if r % 2 == 0:
            bdf = scipy_run(params, "BDF", 1e-6)[3]
            mine = statistics.median(ours() for _ in range(3))
        else:
            mine = statistics.median(ours() for _ in range(3))
            bdf = scipy_run(params, "BDF", 1e-6)[3]
        ratios.append(bdf / mine)
    return ratios


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rk45", action="store_true", help="also time RK45 (slow)")
    ap.add_argument("--paired", type=int, default=5,
                    help="rounds of BDF next to stickslip implicit (0: none)")
    a = ap.parse_args()
    params = params_100()
    print(f"python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
          f"{platform.processor() or platform.machine()}")
    print(f"string: {EXAMPLE.name}, max_element_length {ELEMENT_LENGTH} m -> "
          f"{params.chain().elements} elements; imposed {RPM_60:g} RPM, {WOB:g} kN, "
          f"{DURATION:g} s from rest")
    _, sss_ref, nfev, _ = scipy_run(params, "BDF", 1e-9, 1e-9)
    print(f"reference SSS (BDF rtol=atol=1e-9, untimed): {sss_ref:.8f} ({nfev} evaluations)")
    methods = [("BDF", 1e-6), ("LSODA", 1e-6)] + ([("RK45", 1e-6)] if a.rk45 else [])
    best, best_cpu = math.inf, math.inf
    for method, rtol in methods:
        runs = [scipy_run(params, method, rtol) for _ in range(a.repeats)]
        t = statistics.median(r[0] for r in runs)
        tc = statistics.median(r[3] for r in runs)
        best, best_cpu = min(best, t), min(best_cpu, tc)
        print(f"scipy {method:5s} rtol {rtol:g}: {t * 1e3:9.1f} ms/run (CPU {tc * 1e3:.1f})  "
              f"SSS {runs[0][1]:.6f} (|err| {abs(runs[0][1] - sss_ref):.1e}), "
              f"{runs[0][2]} evaluations")
    for integrator in ("rk4", "implicit"):
        t, t_set, t_run, sss, status, steps, c, c_set, c_run = engine_runs(
            params, a.repeats, integrator)
        print(f"stickslip {integrator:8s} (1 thread): {t * 1e3:7.1f} ms/run (set-up "
              f"{t_set * 1e3:.1f}, kernel {t_run * 1e3:.1f}; CPU {c * 1e3:.1f}: set-up "
              f"{c_set * 1e3:.1f}, kernel {c_run * 1e3:.1f}; {steps} steps)  SSS {sss:.6f} "
              f"(|err| {abs(sss - sss_ref):.1e}), status {status}; target <= 50 ms; "
              f"{best / t:.1f}x the fastest scipy method (CPU time: {best_cpu / c:.1f}x; "
              f"target >= 100x)")
    if a.paired > 0:
        r = paired_ratios(params, a.paired)
        print(f"paired rounds (BDF rtol 1e-6 next to stickslip implicit, CPU time): median "
              f"ratio {statistics.median(r):.1f}x over {len(r)} rounds (range "
              f"{min(r):.1f}-{max(r):.1f}x); target >= 100x")
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} on "
          f"{os.cpu_count()} cores")


if __name__ == "__main__":
    main()
