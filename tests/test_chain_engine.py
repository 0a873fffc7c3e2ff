"""The N-node engine (issue 11) against the independent chain reference (reference_chain.py).

Written against the public API before the engine existed: every test runs the engine FIRST
and skips only while ``simulate`` refuses a string from geometry with the InputError of
``strings.lumped_only_message()``; once the engine lands they run and must pass.

Tolerances are first estimates from the 2-DOF engine's measured accuracy against the scipy
reference (SSS 1.9e-5 imposed and 6.4e-6 under S1 at 60 RPM; bit-speed series 7.2e-5 of its
range; tests/test_reference_chain.py), about 5x that; the reference itself is far tighter
(DOP853 rtol 1e-10; Radau rtol 1e-8 for 104 elements: SSS within 3e-7 of BDF, 8e-8 of
Radau 1e-6). The engine is fixed-step RK4 with its step from the highest natural frequency,
so its error on a chain may differ: the lead sets these after measuring the merged engine
(keep them within ~3-5x of the measured error; never widen past the project's 1e-3 SSS bar).
"""
import functools
import math

import numpy as np
import pytest

import reference_chain as rc
from stickslip.models.bitrock import NoTorqueLaw
from stickslip.control.controllers import ControlLaw
from stickslip.models.parameters import DrillString, Parameters
from stickslip.core.simulation import SimSettings, simulate
from stickslip.models.strings import Damping, GeometryString, Section
from stickslip.validation import InputError

SSS_TOL = 1e-4          # first estimate: 5x the 2-DOF engine's measured 2e-5
SERIES_TOL = 5e-4       # of each channel's largest magnitude (2-DOF measured 7.2e-5)
PERIOD_TOL = 1e-3       # s (2-DOF measured 2e-6)
STICK_TOL = 5e-3        # the engine counts stuck time in whole steps: ~2 h / period
DURATION = 100.0
S1 = ControlLaw(kP1=1e4, kD1=100.0)
FULL = dict(early_exit=False)


def engine(rpm, wob, **kw):
    """simulate(), skipping while the engine refuses a string from geometry."""
    try:
        return simulate(rpm, wob, **kw)
    except InputError as e:
        if "a string from geometry" in str(e):
            pytest.skip("N-node engine not merged yet: simulate() refuses a string from "
                        "geometry (issue 11)")
        raise


SHORT = Parameters(string=rc.short_string(8))


@functools.cache
def short_reference(control):
    return rc.solve(rc.model_from(SHORT, control), 60.0, 245.0, duration=DURATION)


#: SSS tolerance per integrator: rk4 (measured 2.3e-6), implicit (RODAS3 at the 20 ms step
#: cap: measured 5.4e-5 imposed, 1.5e-4 under S1, mostly from sampling the extremes at the
#: step points; tests/test_integrators.py)
SSS_TOLS = {"rk4": SSS_TOL, "implicit": 5e-4}


@pytest.mark.parametrize("integrator", ["rk4", "implicit"])
@pytest.mark.parametrize("control", [None, S1], ids=["imposed", "s1"])
@pytest.mark.slow
def test_short_string_metrics_match_reference(control, integrator):
    run = engine(60.0, 245.0, control=control, params=SHORT, record=False,
                 settings=SimSettings(duration=DURATION, integrator=integrator, **FULL))
    sol = short_reference(control)
    want = sol.sss()
    assert want > 1.0                                            # stick-slip (measured ~2.3)
    assert run.status == "ok"
    assert abs(run.sss - want) < SSS_TOLS[integrator], (run.sss, want)
    assert abs(run.period_s - sol.period()) < PERIOD_TOL, (run.period_s, sol.period())
    assert abs(run.stick_fraction - sol.stick_fraction()) < STICK_TOL


@pytest.mark.parametrize("control", [None, S1], ids=["imposed", "s1"])
@pytest.mark.slow
def test_short_string_time_series_match_reference(control):
    run = engine(60.0, 245.0, control=control, params=SHORT, record=True, sample_interval=0.01,
                 settings=SimSettings(duration=DURATION, **FULL))
    want = short_reference(control).series(run.t)
    n_nodes = SHORT.chain().elements + 1
    assert run.node_speed.shape == (n_nodes, run.t.size)
    # node 0 is the top-drive, node N the bit: the channels are the end nodes' speeds
    np.testing.assert_array_equal(run.node_speed[0], run.series["top_speed"])
    np.testing.assert_array_equal(run.node_speed[-1], run.series["bit_speed"])
    channels = ["bit_speed", "twist", "top_torque"] + ([] if control is None else ["top_speed"])
    for ch in channels:
        scale = np.abs(want[ch]).max()
        err = np.abs(run.series[ch] - want[ch]).max()
        assert err <= SERIES_TOL * scale, (ch, err, scale)
    scale = np.abs(want["node_speed"]).max()
    err = np.abs(run.node_speed - want["node_speed"]).max(axis=1)
    assert np.all(err <= SERIES_TOL * scale), (err, scale)


@pytest.mark.slow
def test_wave_front_through_the_engine():
    """The pulse test (test_reference_chain.test_wave_front_reaches_the_bit_after_L_over_c)
    through the engine: the top started at 60 RPM from rest, no bit torque, no damping."""
    g, c = rc.uniform_string(100)
    params = Parameters(string=g, bit_rock=NoTorqueLaw())
    t_wave = 5000.0 / c
    t_elem = t_wave / 100
    run = engine(60.0, 0.0, params=params, record=True, sample_interval=t_elem / 20,
                 settings=SimSettings(duration=1.5 * t_wave, **FULL))
    w_ref = 60.0 * math.pi / 30.0
    arrival, first_signal = rc.front_arrival(run.t, run.series["bit_speed"], w_ref)
    assert abs(arrival - t_wave) < t_elem, (arrival, t_wave, t_elem)
    assert first_signal > 0.8 * t_wave



def land_well():
    from pathlib import Path
    return Parameters.from_toml(Path(__file__).parents[1] / "examples" / "land_well_5km.toml")


@pytest.mark.slow
def test_land_well_runs_and_matches_reference():
    """examples/land_well_5km.toml (104 elements at 50 m), 60 RPM, 245 kN, from rest. A
    100 s horizon (window its second half, ~3 cycles of the ~15.5 s period) keeps the
    reference (Radau with the exact sparse Jacobian, ~10 s) short."""
    params = land_well()
    assert params.chain().elements == 104
    run = engine(60.0, 245.0, params=params, record=False,
                 settings=SimSettings(duration=DURATION, **FULL))
    sol = rc.solve(rc.model_from(params), 60.0, 245.0, duration=DURATION, method="Radau",
                   rtol=1e-8, atol=1e-8)
    want = sol.sss()
    assert want > 1.0                                        # measured 2.55 (60 s horizon)
    assert run.status == "ok"
    assert abs(run.sss - want) < SSS_TOL, (run.sss, want)
    assert abs(run.period_s - sol.period()) < PERIOD_TOL


def one_element_geometry():
    """One element whose chain has the study's numbers: pipe inertia 10 kg·m² (5 on each
    node), k = 276.72 N·m/rad, the rest on the top-drive and the bit; modal_ratio 0.25 gives
    c = 2 xi wn I (docs/model.md §13.3)."""
    d = DrillString()
    length, od = 1000.0, 0.1
    j = math.pi / 32 * od ** 4
    pipe = Section(length, od, 0.0, shear_modulus=d.stiffness * length / j,
                   density=10.0 / (j * length), elements=1)
    return GeometryString((pipe,), top_drive_inertia=d.inertia_top - 5.0,
                          bit_inertia=d.inertia_bit - 5.0, damping=Damping("modal_ratio", (0.25,)))


@pytest.mark.parametrize("control", [None, S1], ids=["imposed", "s1"])
def test_one_element_geometry_equals_the_lumped_string(control):
    """N = 1 from geometry against the lumped 2-DOF string with the same chain numbers. The
    tolerance is the engine's accuracy bar; if both paths take the same RK4 step the results
    agree to round-off, and the lead may tighten it to that once measured."""
    g = one_element_geometry()
    chain = g.chain()
    lumped = Parameters(string=DrillString(inertia_bit=chain.inertia[1],
                                           inertia_top=chain.inertia[0],
                                           stiffness=chain.stiffness[0],
                                           damping=chain.damping[0]))
    np.testing.assert_allclose([lumped.string.inertia_top, lumped.string.inertia_bit,
                                lumped.string.stiffness, lumped.string.damping],
                               [9.58, 383.0, 383.0 * 0.85 ** 2, 2 * 0.25 * 0.85 * 383.0],
                               rtol=1e-12)
    settings = SimSettings(duration=DURATION, **FULL)
    run = engine(60.0, 245.0, control=control, params=Parameters(string=g), settings=settings)
    want = simulate(60.0, 245.0, control=control, params=lumped, settings=settings)
    assert want.sss > 1.0
    assert abs(run.sss - want.sss) < SSS_TOL, (run.sss, want.sss)
    for ch in ("top_speed", "bit_speed", "twist", "top_torque", "bit_torque"):
        scale = np.abs(want.series[ch]).max()
        assert np.abs(run.series[ch] - want.series[ch]).max() <= SERIES_TOL * scale, ch
