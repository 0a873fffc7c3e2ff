"""Benchmark: which optimiser tunes the gains best per unit of time (docs/model.md §8).

Every candidate minimises the same cost (:class:`stickslip.sweeps.tuning.CostFunction`: the study's
J on the full 200 s horizon, from rest, unit-cube gains) from the same starts (the study's
guess plus seeded Latin-hypercube points), at the same operating points:

  pattern      stickslip.sweeps.tuning: lockstep multi-start compass search, one engine call/round
  pattern-4    the same with 4 starts instead of 8
  pattern-nocut  the same (8 starts) with the cost cutoff off: every run to its end
  de           scipy differential_evolution, vectorized=True (one engine call per
               generation), polish=False, popsize 10 (x n), maxiter 30, x0 = study's guess
  nelder-mead  scipy minimize(method="Nelder-Mead", bounds) from each start in turn, one
               simulation per call
  lbfgsb-fd    scipy L-BFGS-B from each start in turn; each gradient by forward differences
               (step 1e-3 of the range) evaluated with the cost in one batch of n + 1 cases
  direct       scipy.optimize.direct (locally biased), maxfun 400, one simulation per call

Reported per (strategy, point, method): the final cost J [rad/s], its gap to the best J any
method found, the number of simulations, and the wall time (median of --repeats). Then the
speed targets: tuning one point with the default method for s1..s4, and, with --map, a
10 x 10 tuned map (cold and warm start); each against the same search without the cost
cutoff (the baseline, same run), which must give the same gains and cost.

    python benchmarks/bench_tuning.py                 # optimiser comparison + one-point times
    python benchmarks/bench_tuning.py --map           # also the 10 x 10 map timings
    python benchmarks/bench_tuning.py --quick         # one point per strategy, 1 repeat
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from scipy import optimize

from stickslip.sweeps import tuning as T
from stickslip.control.controllers import get_strategy
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings

POINTS = [(60.0, 245.0), (100.0, 245.0), (140.0, 150.0)]
SEED = 0
STARTS = 8


def _cost(strategy, rpm, wob, workers=None):
    return T.CostFunction(get_strategy(strategy), [rpm], [wob], params=Parameters(),
                          settings=SimSettings(), init="rest", workers=workers)


def _starts(cost, k=STARTS):
    X, _ = T.start_points(cost, k, SEED)
    return X


def run_pattern(strategy, rpm, wob, starts=STARTS, cutoff=True):
    r = T.tune(strategy, rpm, wob, starts=starts, seed=SEED, options={"cutoff": cutoff})
    return r.cost, r.evaluations


def run_de(strategy, rpm, wob):
    cost = _cost(strategy, rpm, wob)
    n = cost.span.size
    x0 = _starts(cost, 1)[0]

    def f(x):  # x: (n, S) -> (S,)
        X = np.atleast_2d(x.T) if x.ndim > 1 else x[None]
        return cost(np.zeros(len(X), dtype=int), X)

    res = optimize.differential_evolution(f, [(0.0, 1.0)] * n, popsize=10, maxiter=30,
                                          tol=1e-3, polish=False, vectorized=True,
                                          updating="deferred", init="latinhypercube",
                                          seed=SEED, x0=x0)
    return float(res.fun), int(cost.evaluations[0])


def _single(cost):
    return lambda x: float(cost(np.zeros(1, dtype=int), np.asarray(x)[None])[0])


def run_nelder_mead(strategy, rpm, wob):
    cost = _cost(strategy, rpm, wob)
    f = _single(cost)
    best = np.inf
    for x0 in _starts(cost):
        res = optimize.minimize(f, x0, method="Nelder-Mead", bounds=[(0, 1)] * x0.size,
                                options={"xatol": 2e-3, "fatol": 1e-5, "maxfev": 150})
        best = min(best, res.fun)
    return float(best), int(cost.evaluations[0])


def run_lbfgsb(strategy, rpm, wob):
    cost = _cost(strategy, rpm, wob)
    n = cost.span.size
    eps = 1e-3

    def fg(x):
        x = np.clip(x, 0, 1)
        steps = np.where(x + eps <= 1.0, eps, -eps)  # stay inside the box
        X = np.vstack([x, x + np.diag(steps)])
        j = cost(np.zeros(n + 1, dtype=int), X)
        return float(j[0]), (j[1:] - j[0]) / steps

    best = np.inf
    for x0 in _starts(cost):
        res = optimize.minimize(fg, x0, jac=True, method="L-BFGS-B", bounds=[(0, 1)] * n,
                                options={"maxfun": 60})
        best = min(best, res.fun)
    return float(best), int(cost.evaluations[0])


def run_direct(strategy, rpm, wob):
    cost = _cost(strategy, rpm, wob)
    n = cost.span.size
    res = optimize.direct(_single(cost), [(0.0, 1.0)] * n, maxfun=400, locally_biased=True)
    return float(res.fun), int(cost.evaluations[0])


METHODS = {"pattern": run_pattern, "pattern-4": lambda s, r, w: run_pattern(s, r, w, 4),
           "pattern-nocut": lambda s, r, w: run_pattern(s, r, w, cutoff=False),
           "de": run_de, "nelder-mead": run_nelder_mead, "lbfgsb-fd": run_lbfgsb,
           "direct": run_direct}


def timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, statistics.median(times)


def compare(strategies, points, methods, repeats):
    print(f"{'strategy':8} {'RPM':>5} {'kN':>5} {'method':12} {'J rad/s':>10} {'gap %':>7} "
          f"{'sims':>6} {'wall s':>7}")
    summary = {}
    for s in strategies:
        for rpm, wob in points:
            rows = []
            for m in methods:
                (j, ev), wall = timed(lambda: METHODS[m](s, rpm, wob), repeats)
                rows.append((m, j, ev, wall))
            best = min(r[1] for r in rows)
            for m, j, ev, wall in rows:
                gap = 100.0 * (j - best) / best
                summary.setdefault((s, m), []).append((gap, ev, wall))
                print(f"{s:8} {rpm:5.0f} {wob:5.0f} {m:12} {j:10.6f} {gap:7.2f} {ev:6d} "
                      f"{wall:7.2f}", flush=True)
    print("\nmean over points: gap to best J [%], simulations, wall time [s]")
    for (s, m), rows in summary.items():
        g, e, w = np.mean(rows, axis=0)
        print(f"  {s:4} {m:12} gap {g:6.2f}  sims {e:6.0f}  wall {w:6.2f}")


def one_point_speed(repeats):
    print("\ntune() with defaults (starts=8), wall time median of", repeats,
          "; baseline: the cutoff off")
    for s in ("s1", "s2", "s3", "s4"):
        for rpm, wob in POINTS:
            r, wall = timed(lambda: T.tune(s, rpm, wob, seed=SEED), repeats)
            b, base = timed(lambda: T.tune(s, rpm, wob, seed=SEED, options={"cutoff": False}),
                            repeats)
            same = "same result" if (b.gains, b.cost) == (r.gains, r.cost) else "DIFFERENT"
            print(f"  {s} {rpm:5.0f} RPM {wob:5.0f} kN  {wall:6.2f} s  sims {r.evaluations:4d}  "
                  f"J {r.cost:.5f}  SSS {r.sss:.3g}  | no cutoff {base:6.2f} s  "
                  f"x{base / wall:.2f}  {same}", flush=True)


def map_speed(strategies):
    rpm = np.linspace(40, 160, 10)
    wob = np.linspace(100, 300, 10)
    W, R = np.meshgrid(wob, rpm, indexing="ij")
    print("\n10 x 10 tuned map (defaults), wall time of one run each")
    for s in strategies:
        walls = {}
        for warm, cut in ((False, True), (True, True), (False, False)):
            t = time.perf_counter()
            g = T.tune_grid(s, R.ravel(), W.ravel(), warm_start=warm, seed=SEED,
                            options={"cutoff": cut})
            walls[warm, cut] = wall = time.perf_counter() - t
            extra = ""
            if not cut:
                extra = (f"  baseline: cold with the cutoff is x{wall / walls[False, True]:.2f} "
                         f"faster")
            print(f"  {s} warm_start={warm!s:5} cutoff={cut!s:5}  {wall:6.1f} s  "
                  f"sims {g['evaluations'].sum():6d}  mean J {g['cost'].mean():.5f}  "
                  f"stable {np.mean(g['sss'] < 0.1):.2f}{extra}", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--strategies", default="s1,s2,s3,s4")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--map", action="store_true")
    ap.add_argument("--no-compare", action="store_true")
    ap.add_argument("--no-speed", action="store_true", help="skip the one-point timings")
    a = ap.parse_args()
    T.tune("s1", 100, 245, starts=1)  # compile / load the engine outside the timings
    points = POINTS[1:2] if a.quick else POINTS
    repeats = 1 if a.quick else a.repeats
    if not a.no_compare:
        compare(a.strategies.split(","), points, a.methods.split(","), repeats)
    if not a.no_speed:
        one_point_speed(repeats)
    if a.map:
        map_speed(a.strategies.split(","))


if __name__ == "__main__":
    main()
