"""S3 and S4 on the observer's estimates on the 100-element 5 km string (benchmarks/
bench_chain.py's), on RODAS3 with the observer's states (engine/steppers/observer_block.py),
run as a user runs them (``auto``, early exits on), from rest over 200 s.

REFERENCE holds the SSS of the independent scipy loop of tests/reference_field.py
(``solve_chain_observed``: the chain in absolute coordinates, the observer rebuilt from the
chain's numbers with the package's gain L, Radau at rtol = atol = 1e-9 with the Jacobian's
sparsity; 10 s to 2 minutes each). Each case's tolerance is about 3x its measured error,
within the bar of 1e-4.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

from stickslip.control.controllers import get_strategy
from stickslip.core.simulation import SimSettings, simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_chain  # noqa: E402

DURATION = 200.0
#: (strategy, gains, rpm, wob [kN], dt_max [s]) -> (Radau's SSS, tolerance); measured engine
#: errors: 3.3e-5 (stick-slip), 8.1e-10 (cured), 3.6e-5 (S4's bit terms on the estimates,
#: a limit cycle), 2.0e-5 (the strong weight-on-bit loop below)
REFERENCE = {
    ("s3-observed", (("kP", 1e4), ("kD", 500.0), ("kW", 200.0)), 60.0, 245.0, None):
        (1.6572833, 1e-4),
    ("s3-observed", (("kP", 0.0), ("kD", 1000.0), ("kW", 9.5)), 160.0, 100.0, None):
        (1.7911185e-4, 3e-9),
    ("s4-observed", (("kP1", 3e4), ("kP2", 3e3), ("kD1", 900.0), ("kD2", 300.0),
                     ("kW", 50.0)), 100.0, 150.0, None): (0.2222908, 1e-4),
    # kW = 600 kN·s/rad swings the weight-on-bit across its band (0.2) in ~20 ms: the
    # error control follows it (measured 2.0e-5; a fixed 11.8 ms step left 1.4e-3)
    ("s3-observed", (("kP", 3e4), ("kD", 900.0), ("kW", 600.0)), 100.0, 150.0, None):
        (0.1832868, 1e-4),
}
#: the cured case's Radau solve takes ~13 s: recomputed by the slow test
CHEAP = list(REFERENCE)[1]


@pytest.fixture(scope="module")
def params():
    return bench_chain.params_100()


def _law(name, gains, **kw):
    return get_strategy(name).law(dict(gains), **kw)


def _ids(c):
    return f"{c[0]}-{c[2]:g}-{c[3]:g}" + (f"-dt{c[4]:g}" if c[4] else "")


@pytest.mark.parametrize("case", list(REFERENCE), ids=_ids)
def test_an_observed_law_on_the_5km_chain_has_radaus_sss(case, params):
    name, gains, rpm, wob, dt = case
    settings = SimSettings(duration=DURATION) if dt is None else SimSettings(
        duration=DURATION, dt_max=dt)
    run = simulate(rpm, wob, control=_law(name, gains), params=params, settings=settings,
                   record=False)
    want, tol = REFERENCE[case]
    assert abs(run.sss - want) <= tol, (run.sss, want)


@pytest.mark.slow
def test_the_frozen_reference_is_radaus(params):
    import reference_chain as rc
    import reference_field as rf
    from stickslip.control.observer import engine_observer, engine_scaling
    name, gains, rpm, wob, _ = CHEAP
    o = engine_observer(params.chain())
    gain = o.L / engine_scaling(o.model)[:, None]   # the engine's L in the model's units
    sss, _ = rf.solve_chain_observed(rc.model_from(params), _law(name, gains), gain, rpm,
                                     wob, duration=DURATION)
    assert abs(sss - REFERENCE[CHEAP][0]) <= 1e-11 + 1e-6 * REFERENCE[CHEAP][0]


def test_auto_runs_the_observer_on_the_chain_on_rodas3(params):
    from stickslip.engine.choice import prepare_group
    law = _law("s3-observed", {"kP": 1e4, "kD": 500.0, "kW": 200.0})
    groups = prepare_group(law, params, np.array([6.0, 12.0]), np.array([100.0, 200.0]),
                           "rest", SimSettings(), lazy=False)
    assert [(list(idx), g.stepper.method) for idx, g in groups] == [([0, 1], "implicit")]


def test_a_listening_observer_leaves_the_string_as_it_is(params):
    """Without weight-on-bit feedback S3's law reads no estimate: the string on the
    observer's stepper (its couplings, the bit's tangent among them, through the 5 x 5
    Woodbury matrix) is the string on the measured one's, to the error control's
    tolerance (the observer's states join the error estimate, so the two runs take
    different steps: measured 6.8e-7 of SSS)."""
    gains = {"kP": 1e4, "kD": 100.0, "kW": 0.0}
    runs = [simulate(60.0, 245.0, control=_law(name, gains), params=params,
                     settings=SimSettings(duration=DURATION), record=False)
            for name in ("s3", "s3-observed")]
    assert runs[0].sss > 2.0   # stick-slip
    assert runs[1].sss == pytest.approx(runs[0].sss, rel=3e-6)
