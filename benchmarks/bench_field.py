"""Benchmark: the field controllers against S1 on the study's 2-DOF string, the
same run (target: a softtorque or ztorque run costs at most 1.5x an S1 run), and against
imposed speed on the 100-element 5 km string (target: at most 2x the imposed run).

cases      N operating points of the study's grid (40..160 RPM x 100..300 kN; default 6 =
           3 x 2), from rest, 200 s, early exits off (every run to the horizon: the same
           work whatever the dynamics), one thread.
strategies s1 (kP = 1e4, kD = 100: the tuner's initial guess, the study's order of gains),
           pi, softtorque, ztorque (their rules' defaults: field_control, docs/model.md §14).
reported   median wall time of --repeats rounds after a warm-up (compile excluded; each
           round runs every strategy once, interleaved), per run
           and per step, each with its ratio to S1. The step is each case's own (chosen
           from its spectral radius bound): the stiff PI's pole -Kp/I_TD and ZTorque's 1 ms
           filters force small RK4 steps, so the per-run ratio is mostly the step count's and
           the per-step ratio the cost of the controller's states in the right-hand side.
           The stepper is the engine's choice (SimSettings.integrator "auto",
           stickslip.engine.choice: IMEX where RK4's step would be more than STEP_COST times
           shorter), whose step count the steps/run column shows.

chain      (--string chain) the same cases on bench_chain.py's 100-element string
           (examples/land_well_5km.toml), against imposed speed instead of S1 (the
           engine's choice there is RODAS3 for every top).

    python benchmarks/bench_field.py                 # 6 cases, 5 repeats
    python benchmarks/bench_field.py --quick         # 2 cases, 3 repeats
    python benchmarks/bench_field.py --string chain  # the 5 km string, against imposed
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

DURATION = 200.0
S1_GAINS = {"kP1": 1e4, "kD1": 100.0}
FIELD = ("pi", "softtorque", "ztorque")


def points(quick=False):
    """The cases' (rpm, wob): 3 x 2 (--quick: 2 x 1) of the study's grid."""
    n_rpm, n_wob = (2, 1) if quick else (3, 2)
    r, w = np.meshgrid(np.linspace(40.0, 160.0, n_rpm), np.linspace(100.0, 300.0, n_wob))
    return r.ravel(), w.ravel()


def laws(controllers):
    """``{name: law}``: S1 and the field strategies, from ``controllers`` (the module
    ``stickslip.control.controllers``, or a renamed tree's: bench_trees.py)."""
    out = {"s1": controllers.ControlLaw(**S1_GAINS)}
    for name in FIELD:
        out[name] = controllers.get_strategy(name).law({})
    return out


def main():
    from stickslip.control import controllers
    from stickslip.core.simulation import SimSettings, simulate_batch

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--string", choices=("lumped", "chain"), default="lumped")
    a = ap.parse_args()
    repeats = a.repeats or (3 if a.quick else 5)
    r, w = points(a.quick)
    st = SimSettings(duration=DURATION, early_exit=False)
    laws_ = laws(controllers)
    params, base_name = None, "s1"
    if a.string == "chain":
        import bench_chain
        params, base_name = bench_chain.params_100(), "imposed"
        laws_ = {"imposed": None, **{k: x for k, x in laws_.items() if k != "s1"}}
    for law in laws_.values():  # warm-up (compile)
        simulate_batch(r, w, control=law, params=params, settings=st, workers=1)
    # interleaved: each round runs every strategy once, so a change of the machine's load
    # during the benchmark shifts them alike and the ratios stay comparable
    times = {name: [] for name in laws_}
    steps = {}
    for _ in range(repeats):
        for name, law in laws_.items():
            t0 = time.perf_counter()
            b = simulate_batch(r, w, control=law, params=params, settings=st, workers=1,
                               record=False)
            times[name].append(time.perf_counter() - t0)
            steps[name] = b.steps.sum()
    rows = {}
    for name in laws_:
        t = statistics.median(times[name])
        rows[name] = (t / r.size, t / steps[name], steps[name] / r.size, None)
    base = rows[base_name]
    label = "x S1" if base_name == "s1" else "x imp"
    string = "the study's string" if params is None else \
        f"the {params.chain().elements}-element 5 km string"
    print(f"{r.size} runs of 200 s from rest on {string}, early exits off, 1 thread, "
          f"median of {repeats}")
    print(f"{'strategy':>10} {'ms/run':>9} {label:>6} {'ns/step':>8} {label:>6} "
          f"{'steps/run':>10}")
    for name, (per_run, per_step, n, _) in rows.items():
        print(f"{name:>10} {1e3 * per_run:9.2f} {per_run / base[0]:6.2f} {1e9 * per_step:8.1f} "
              f"{per_step / base[1]:6.2f} {n:10.0f}")


if __name__ == "__main__":
    main()
