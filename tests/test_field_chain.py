"""The field controllers (pi, softtorque, ztorque, each by its rule) on the 100-element 5 km
string (benchmarks/bench_chain.py's), run as a user runs them (``auto``: RODAS3 on a chain;
early exits on), against the independent scipy closed loop of tests/reference_field.py
(``solve_chain``: the chain in absolute coordinates with the controller on node 0, Radau at
rtol = atol = 1e-9 with the Jacobian's sparsity), from rest over 200 s, at a stick-slip and
a stable point each.

REFERENCE holds the Radau SSS (2 minutes of Radau in all, the stick-slip ones ~30 s each:
``python -c "import reference_field as rf; ..."`` as in test_the_frozen_references_are_radaus
regenerates them); the slow test recomputes the three cheap ones. Measured engine errors:
pi 1.4e-5 / 6.6e-8, softtorque 1.7e-5 / 5.0e-9, ztorque 3.1e-7 / 8.2e-11 (stick-slip /
stable); the tolerance, 5e-5, is 3x the largest (the bar is 1e-4).
"""
import sys
from pathlib import Path

import pytest

import reference_chain as rc
import reference_field as rf
from stickslip.control.controllers import get_strategy
from stickslip.core.simulation import SimSettings, simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_chain  # noqa: E402

DURATION = 200.0
SSS_TOL = 5e-5
#: (strategy, rpm, wob [kN]) -> Radau's SSS
REFERENCE = {
    ("pi", 80.0, 200.0): 1.6956750,
    ("pi", 160.0, 20.0): 0.0273557,
    ("softtorque", 80.0, 200.0): 1.7491198,
    ("softtorque", 120.0, 100.0): 0.0009646,
    ("ztorque", 40.0, 200.0): 2.3732912,
    ("ztorque", 120.0, 100.0): 0.0000001,
}
#: the ones the slow test recomputes (seconds of Radau each)
CHEAP = [("pi", 160.0, 20.0), ("softtorque", 120.0, 100.0), ("ztorque", 40.0, 200.0)]


@pytest.fixture(scope="module")
def params():
    return bench_chain.params_100()


@pytest.mark.parametrize("case", list(REFERENCE), ids=lambda c: f"{c[0]}-{c[1]:g}-{c[2]:g}")
def test_a_field_controller_on_the_5km_chain_has_radaus_sss(case, params):
    name, rpm, wob = case
    run = simulate(rpm, wob, control=get_strategy(name).law({}), params=params,
                   settings=SimSettings(duration=DURATION), record=False)
    want = REFERENCE[case]
    assert abs(run.sss - want) <= SSS_TOL, (run.sss, want)
    # the points are what they are said to be
    assert (want > 1.0) if wob >= 200.0 else (want < 0.03)


def test_auto_runs_every_field_controller_on_the_chain_on_rodas3(params):
    """On a chain, ``auto`` takes RODAS3 for a field controller as for every other top
    (no spectral radius computed to choose: docs/choices.md)."""
    import numpy as np
    from stickslip.engine.choice import prepare_group
    for name in ("pi", "softtorque", "ztorque"):
        groups = prepare_group(get_strategy(name).law({}), params, np.array([6.0, 12.0]),
                               np.array([100.0, 200.0]), "rest", SimSettings(), lazy=False)
        assert [(list(idx), g.stepper.method) for idx, g in groups] == [([0, 1], "implicit")]


@pytest.mark.slow
@pytest.mark.parametrize("case", CHEAP, ids=lambda c: c[0])
def test_the_frozen_references_are_radaus(case, params):
    name, rpm, wob = case
    loop = rf.loop_from_rule(None, get_strategy(name).law({}).rules(params)[0])
    sss, _ = rf.solve_chain(rc.model_from(params), loop, rpm, wob, duration=DURATION)
    assert abs(sss - REFERENCE[case]) <= 1e-7 + 1e-6 * REFERENCE[case]
