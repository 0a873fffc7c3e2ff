"""Freeze the lumped (N = 1) engine's numbers into tests/data/n1_regression.json, the
regression that tests/test_n1_regression.py holds the engine to (issue 11: the study's
2-DOF and imposed-speed models are the chain's N = 1 case and give the same numbers).

Generated once on main's code before the N-node engine (commit 82d45e8); regenerate only
with a change that is meant to move the study's results:

    .venv/bin/python tests/data/make_n1_regression.py
"""
import json
from pathlib import Path

import numpy as np

from stickslip.control.controllers import get_strategy
from stickslip.sweeps.maps import run_map
from stickslip.core.simulation import SimSettings, simulate_batch
from stickslip.sweeps.tuning import tune

HERE = Path(__file__).resolve().parent
OUT = HERE / "n1_regression.json"

#: operating points: stick-slip, settled and in between
POINTS = [(40.0, 150.0), (60.0, 200.0), (80.0, 260.0), (120.0, 100.0), (30.0, 300.0)]
#: gain sets inside the study's bounds, each strategy once at a stick-slip and a damped set
GAINS = {
    "s1": [{"kP": 50.0, "kD": 200.0}, {"kP": 1000.0, "kD": 900.0}],
    "s2": [{"kP": 100.0, "kD": 500.0, "kW": 2.0}, {"kP": 1000.0, "kD": 900.0, "kW": 10.0}],
    "s3": [{"kP": 100.0, "kD": 500.0, "kW": 2.0}, {"kP": 1000.0, "kD": 900.0, "kW": 10.0}],
    "s4": [{"kP1": 100.0, "kP2": 50.0, "kD1": 500.0, "kD2": 200.0, "kW": 2.0},
           {"kP1": 1000.0, "kP2": 0.0, "kD1": 900.0, "kD2": 800.0, "kW": 10.0}],
}
KEYS = ("sss", "status", "period_s", "stick_fraction", "bit_rpm_mean")


def _num(x):
    if isinstance(x, str):
        return x
    x = float(x)
    return x if np.isfinite(x) else None


def cases():
    """(label, kwargs of simulate_batch) of every frozen batch."""
    rpm = [p[0] for p in POINTS]
    wob = [p[1] for p in POINTS]
    out = []
    for init in ("rest", "steady"):
        out.append((f"imposed/{init}", dict(rpm=rpm, wob=wob, init=init)))
        for name, sets in GAINS.items():
            s = get_strategy(name)
            for j, g in enumerate(sets):
                out.append((f"{name}/{j}/{init}",
                            dict(rpm=rpm, wob=wob, init=init, control=s.law(g))))
    return out


def run_case(kw):
    r = simulate_batch(**kw, workers=1)
    return {"rpm": list(map(float, r.rpm)), "wob": list(map(float, r.wob)),
            **{k: [_num(x) for x in r.metrics[k]] for k in KEYS},
            "steps": [int(s) for s in r.steps]}


SHORT = SimSettings(duration=40.0)


def run_tune():
    t = tune("s2", 70, 260, settings=SHORT, starts=2, seed=5, workers=1)
    return {"gains": t.gains, "cost": t.cost}


def run_small_map():
    m = run_map("s1", rpm=[40.0, 80.0], wob=[150.0, 260.0], gains={"kP": 100.0, "kD": 500.0},
                settings=SHORT, workers=1, progress=False, checkpoint=False)
    return {"sss": [[_num(x) for x in row] for row in m.sss],
            "status": [[str(x) for x in row] for row in m.status]}


def generate():
    return {"cases": {label: run_case(kw) for label, kw in cases()},
            "tune_s2": run_tune(), "map_s1": run_small_map()}


if __name__ == "__main__":
    OUT.write_text(json.dumps(generate(), indent=1) + "\n")
    print(f"wrote {OUT}")
