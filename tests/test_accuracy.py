"""The engine against the independent scipy reference (tests/reference.py: DOP853, rtol 1e-10,
absolute coordinates), at the spec's default horizon (200 s) and window (second half).

* imposed speed: points across the default 10 x 10 grid, stick-slip and stable, both inits;
* 2-DOF: S1..S4-style gains, mid-range and at their upper bounds (kP 1e5, kD 1e3, kW 1e3);
* recorded time series close to the reference;
* early exit (settled / periodic) against full-length runs.

Measured on the development machine: SSS errors ~1e-5 (imposed) and <= 1e-5 (2-DOF); the
spec's bar, asserted here, is 1e-3.
"""
import functools

import numpy as np
import pytest

import reference as ref
from stickslip.controllers import ControlLaw
from stickslip.parameters import Parameters
from stickslip.simulation import SimSettings, simulate, simulate_batch

SSS_TOL = 1e-3                                   # issue 2: SSS within 1e-3 of solve_ivp
GRID_RPM = np.linspace(40.0, 160.0, 10)          # the spec's default grid (§9)
GRID_WOB = np.linspace(100.0, 300.0, 10)
PARAMS = Parameters()


@functools.cache
def reference(control, rpm, wob, init):
    return ref.solve(ref.model_from(PARAMS, control), rpm, wob, init=init)


# (rpm index, wob index) on the default grid: stick-slip from both inits, bistable points
# (stick-slip from rest, a small or slowly decaying oscillation from steady), stable points
IMPOSED = [(GRID_RPM[i], GRID_WOB[j]) for i, j in
           [(0, 0), (0, 9), (2, 6), (3, 7), (7, 3), (8, 9), (9, 0)]]


@pytest.mark.parametrize("init", ["rest", "steady"])
def test_imposed_sss_matches_reference(init):
    rpm = [p[0] for p in IMPOSED]
    wob = [p[1] for p in IMPOSED]
    got = simulate_batch(rpm, wob, init=init).metrics["sss"]
    want = np.array([reference(None, r, w, init).sss() for r, w in zip(rpm, wob)])
    err = np.abs(got - want)
    assert np.all(err < SSS_TOL), list(zip(rpm, wob, got, want))
    # the selection really covers both regimes
    assert (want > 1.0).sum() >= 2 and (want < 0.1).sum() >= 2


S1 = ControlLaw(kP1=1e4, kD1=100.0)
S1_MAX = ControlLaw(kP1=1e5, kD1=1e3)
S1_SOFT = ControlLaw(kP1=100.0, kD1=10.0)
S2 = ControlLaw(kP1=1e4, kD1=100.0, kW=10.0, wob_source="top")
S2_MAX = ControlLaw(kP1=1e5, kD1=1e3, kW=1e3, wob_source="top")
S3 = ControlLaw(kP1=1e4, kD1=100.0, kW=100.0, wob_source="bit")
S3_MAX = ControlLaw(kP1=1e5, kD1=1e3, kW=1e3, wob_source="bit")
S4 = ControlLaw(kP1=1e4, kP2=1e3, kD1=100.0, kD2=50.0, kW=100.0, wob_source="bit")
S4_MAX = ControlLaw(kP1=1e5, kP2=1e5, kD1=1e3, kD2=1e3, kW=1e3, wob_source="bit")

CONTROLLED = [  # (law, rpm, wob, init)
    (S1, 60.0, 245.0, "rest"), (S1_MAX, 100.0, 200.0, "steady"), (S1_SOFT, 60.0, 245.0, "rest"),
    (S2, 60.0, 245.0, "rest"), (S2_MAX, 40.0, 300.0, "rest"),
    (S3, 100.0, 200.0, "steady"), (S3_MAX, 60.0, 245.0, "rest"),
    (S4, 120.0, 150.0, "rest"), (S4_MAX, 100.0, 200.0, "steady"),
]
IDS = ["s1", "s1_max", "s1_soft", "s2", "s2_max", "s3", "s3_max", "s4", "s4_max"]


@pytest.mark.parametrize("law, rpm, wob, init", CONTROLLED, ids=IDS)
def test_two_dof_sss_matches_reference(law, rpm, wob, init):
    got = simulate(rpm, wob, control=law, init=init, record=False)
    assert got.status != "diverged"
    want = reference(law, rpm, wob, init).sss()
    assert abs(got.sss - want) < SSS_TOL, (got.sss, want)


def test_weight_on_bit_saturation_switch_is_resolved():
    """The general law with top-drive-speed weight-on-bit feedback at kW = 1e3 and bit-angle
    feedback kP2 = 1e5: the top-drive swings by ~150 rad/s and crosses the unsaturated band
    (+-0.06 rad/s) in ~1e-4 s, far less than one step, so the saturation acts like a jump.
    A single RK4 step across it is first order (SSS error 1.3e-3 before the engine resolved
    such steps with substeps; 8e-6 after)."""
    law = ControlLaw(kP2=1e5, kD1=1e3, kW=1e3, wob_source="top")
    settings = SimSettings(duration=100.0)
    got = simulate(40.0, 300.0, control=law, settings=settings, record=False)
    want = ref.solve(ref.model_from(PARAMS, law), 40.0, 300.0, duration=100.0).sss()
    assert want > 1.0
    assert abs(got.sss - want) < SSS_TOL, (got.sss, want)


def assert_series_close(run, sol, channels):
    """Max error over the whole horizon, relative to each channel's largest magnitude.

    Speeds within 1e-3 and the twist within 1e-4 (measured: <= 7e-5 and <= 1e-5). Torques and
    the weight-on-bit get 2e-2: in the stick phase the bit torque's slope is ~5e4 N·m·s/rad,
    so a 1e-3 rad/s speed difference is already ~50 N·m (measured: <= 6e-3), and a
    saturation switch a fraction of a step earlier or later moves the weight-on-bit.
    """
    want = sol.series(run.t)
    tol = {"top_speed": 1e-3, "bit_speed": 1e-3, "twist": 1e-4,
           "top_torque": 2e-2, "bit_torque": 2e-2, "wob": 2e-2}
    for ch in channels:
        scale = np.abs(want[ch]).max()
        err = np.abs(run.series[ch] - want[ch]).max()
        assert err <= tol[ch] * scale, (ch, err, scale)


@pytest.mark.parametrize("rpm, wob, init", [(GRID_RPM[0], GRID_WOB[0], "rest"),
                                            (GRID_RPM[2], GRID_WOB[6], "steady"),
                                            (GRID_RPM[8], GRID_WOB[9], "rest"),
                                            (GRID_RPM[7], GRID_WOB[3], "steady")])
def test_imposed_time_series_match_reference(rpm, wob, init):
    run = simulate(rpm, wob, init=init)
    assert run.series["top_speed"] == pytest.approx(rpm * np.pi / 30.0, rel=1e-15)
    assert_series_close(run, reference(None, rpm, wob, init),
                        ["bit_speed", "twist", "top_torque", "bit_torque"])


@pytest.mark.parametrize("law, rpm, wob, init", [CONTROLLED[i] for i in (0, 1, 4, 6, 8)],
                         ids=[IDS[i] for i in (0, 1, 4, 6, 8)])
def test_two_dof_time_series_match_reference(law, rpm, wob, init):
    run = simulate(rpm, wob, control=law, init=init)
    assert_series_close(run, reference(law, rpm, wob, init),
                        ["top_speed", "bit_speed", "twist", "top_torque", "bit_torque", "wob"])


# --- early exit against full-length runs -------------------------------------------------------
FULL = SimSettings(early_exit=False)


@pytest.mark.parametrize("init", ["rest", "steady"])
def test_early_exit_matches_full_runs_on_the_default_grid(init):
    r, w = np.meshgrid(GRID_RPM, GRID_WOB)
    fast = simulate_batch(r, w, init=init)
    full = simulate_batch(r, w, init=init, settings=FULL)
    assert np.abs(fast.metrics["sss"] - full.metrics["sss"]).max() < SSS_TOL
    status = set(fast.metrics["status"])
    assert {"settled", "periodic"} <= status        # both exits were exercised
    assert set(full.metrics["status"]) == {"ok"}
    assert fast.steps.sum() < 0.7 * full.steps.sum()
    # the stick time is counted in whole steps: entering and leaving the stick phase each
    # quantise it by one step per cycle, i.e. ~2 h / period = 2e-3 (h ~ 0.01 s, period ~ 10 s)
    stick = np.nan_to_num(fast.metrics["stick_fraction"] - full.metrics["stick_fraction"])
    assert np.abs(stick).max() < 5e-3
    period = fast.metrics["period_s"] - full.metrics["period_s"]
    assert np.nanmax(np.abs(period)) < 1e-3
    assert np.array_equal(np.isnan(fast.metrics["period_s"]), np.isnan(full.metrics["period_s"]))


@pytest.mark.parametrize("law", [S1, S1_MAX, S2, S2_MAX, S3, S4], ids=["s1", "s1_max", "s2",
                                                                    "s2_max", "s3", "s4"])
def test_early_exit_matches_full_runs_two_dof(law):
    r, w = np.meshgrid(GRID_RPM[::2], GRID_WOB[::2])
    for init in ("rest", "steady"):
        fast = simulate_batch(r, w, control=law, init=init)
        full = simulate_batch(r, w, control=law, init=init, settings=FULL)
        assert np.abs(fast.metrics["sss"] - full.metrics["sss"]).max() < SSS_TOL
        assert np.abs(fast.metrics["rms_top_error"] - full.metrics["rms_top_error"]).max() < 1e-3
        assert set(fast.metrics["status"]) - {"ok"}, "no early exit happened"
