"""Bit-rock laws: the study's formula (§3) and the exponential-decay law written out by
hand, slopes against finite differences, the bounds used for the step size, the compiled
code against the same record run by Python, and the registry that finds every law."""
import math

import numpy as np
import pytest

from stickslip.models.bitrock import (
    LAWS, ExponentialLaw, NoTorqueLaw, TanhRationalLaw, ViscousLaw)
from stickslip.parts.bitlaws import slope as slope_of, torque as torque_of

W = np.concatenate([np.linspace(-20.0, 20.0, 4001), [-1e-3, 0.0, 1e-3, 1 / math.sqrt(4.5595)]])
LAW_OBJECTS = [TanhRationalLaw(), TanhRationalLaw(b0=3000.0, b1=1.2, b2=2.0, b3=0.7,
                                                  wob_calibration=150.0),
               ViscousLaw(), NoTorqueLaw(), ExponentialLaw(),
               ExponentialLaw(radius=0.1, mu_s=0.6, mu_c=0.7, stribeck_speed=2.0,
                              smoothing_speed=0.5)]


def spec_torque(w, wob):
    """Spec §3 written out by hand."""
    return -5671.0 * (wob / 245.0) * (math.tanh(0.4775 * w) + 8.7854 * w / (1 + 4.5595 * w * w))


def exponential_torque(w, wob_kn, r=0.155575, mu_s=0.8, mu_c=0.5, ws=1 / 0.9, we=0.1):
    """docs/model.md §3.2 written out by hand (W in N inside)."""
    mu = mu_c + (mu_s - mu_c) * math.exp(-abs(w) / ws)
    return -wob_kn * 1e3 * r * mu * math.tanh(w / we)


@pytest.mark.parametrize("w", [-3.0, -0.2, 0.0, 0.05, 0.5, 1.0, 4.0, 10.47, 16.8])
@pytest.mark.parametrize("wob", [100.0, 245.0, 300.0])
def test_default_law_is_the_spec_formula(w, wob):
    assert TanhRationalLaw().torque(w, wob) == pytest.approx(spec_torque(w, wob), rel=1e-14, abs=1e-12)


@pytest.mark.parametrize("w", [-3.0, -0.2, -1e-3, 0.0, 0.01, 0.05, 0.5, 1.0, 4.0, 16.8])
@pytest.mark.parametrize("wob", [50.0, 245.0])
def test_exponential_law_is_its_formula(w, wob):
    assert ExponentialLaw().torque(w, wob) == pytest.approx(exponential_torque(w, wob),
                                                            rel=1e-14, abs=1e-10)


def test_exponential_law_decays_from_static_to_kinetic_and_is_smooth_at_rest():
    law, wob = ExponentialLaw(), 200.0
    scale = wob * 1e3 * law.radius
    # far from rest the friction is the kinetic coefficient's; just past the smoothing
    # speed it is near the static one; through w = 0 it passes zero with the slope
    # -W R mu_s / w_e (the smoothed sign)
    assert law.torque(40.0, wob) == pytest.approx(-scale * law.mu_c, rel=1e-12)
    assert -law.torque(5 * law.smoothing_speed, wob) / scale == pytest.approx(
        law.mu_c + (law.mu_s - law.mu_c) * math.exp(-0.5 / law.stribeck_speed), rel=1e-4)
    assert law.torque(0.0, wob) == 0.0
    assert law.slope(0.0, wob) == pytest.approx(-scale * law.mu_s / law.smoothing_speed,
                                                rel=1e-9)


def test_torque_opposes_rotation_and_is_linear_in_wob():
    for law in (TanhRationalLaw(), ExponentialLaw()):
        t = law.torque(W, 200.0)
        assert np.all(t[W > 0] < 0) and np.all(t[W < 0] > 0)
        np.testing.assert_allclose(law.torque(W, 2 * 137.0), 2 * law.torque(W, 137.0), rtol=1e-14)
        np.testing.assert_allclose(law.torque(W, 245.0), -law.torque(-W, 245.0), rtol=1e-14,
                                   atol=1e-12)


@pytest.mark.parametrize("law", LAW_OBJECTS, ids=lambda x: x.name)
@pytest.mark.parametrize("wob", [0.0, 120.0, 300.0])
def test_slope_matches_central_differences(law, wob):
    h = 1e-7  # (the exponential law's |w| has a kink at 0: an O(h) error of the differences)
    fd = (law.torque(W + h, wob) - law.torque(W - h, wob)) / (2 * h)
    scale = max(1.0, np.abs(fd).max())
    np.testing.assert_allclose(law.slope(W, wob), fd, rtol=0, atol=1e-7 * scale)


@pytest.mark.parametrize("law", LAW_OBJECTS, ids=lambda x: x.name)
def test_dtorque_dwob_matches_differences(law):
    w, wob, h = W[::50], 211.0, 1e-3
    fd = (law.torque(w, wob + h) - law.torque(w, wob - h)) / (2 * h)
    np.testing.assert_allclose(law.dtorque_dwob(w, wob), fd, rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("law", LAW_OBJECTS, ids=lambda x: x.name)
@pytest.mark.parametrize("wob", [0.0, 100.0, 245.0, 360.0])
def test_max_abs_slope_is_a_true_and_tight_bound(law, wob):
    fine = np.linspace(-30.0, 30.0, 600001)
    actual = np.abs(law.slope(fine, wob)).max()
    bound = law.max_abs_slope(wob)
    assert actual <= bound * (1 + 1e-12)
    # tight: the bound is reached (at w = 0 for these laws), not a loose over-estimate
    assert bound <= actual * (1 + 1e-9) + 1e-12


@pytest.mark.parametrize("law", [LAW_OBJECTS[0], LAW_OBJECTS[1], NoTorqueLaw(),
                                 LAW_OBJECTS[4], LAW_OBJECTS[5]], ids=lambda x: x.name)
def test_max_abs_torque_bounds_the_torque(law):
    fine = np.linspace(-200.0, 200.0, 400001)
    for wob in (1.0, 245.0):
        assert np.abs(law.torque(fine, wob)).max() <= law.max_abs_torque(wob) * (1 + 1e-12) + 1e-12
    assert ViscousLaw().max_abs_torque(1.0) == np.inf


@pytest.mark.parametrize("law", LAW_OBJECTS, ids=lambda x: x.name)
def test_compiled_law_equals_its_record_run_by_python(law):
    """One implementation: the engine's compiled torque and slope are the record's methods
    (or the interface's central difference) run by Python, to rounding."""
    rec = law.record()
    for wob_kn in (0.0, 87.5, 245.0, 312.0):
        py = np.array([torque_of(rec, float(w), wob_kn * 1e3) for w in W[::20]])
        np.testing.assert_allclose(law.torque(W[::20], wob_kn), py, rtol=1e-15, atol=1e-12)
        py = np.array([slope_of(rec, float(w), wob_kn * 1e3) for w in W[::20]])
        np.testing.assert_allclose(law.slope(W[::20], wob_kn), py, rtol=1e-9, atol=1e-9)


def test_engine_tanh_is_within_a_few_1e_16_of_numpy_everywhere():
    from numba import njit

    from stickslip.parts.bitlaws.tanh_rational import tanh

    @njit
    def many(x):
        out = np.empty_like(x)
        for i in range(x.size):
            out[i] = tanh(x[i])
        return out

    g = np.geomspace(1e-300, 1e3, 20001)
    x = np.concatenate([np.linspace(-40.0, 40.0, 400001), g, -g])
    assert np.abs(many(x) - np.tanh(x)).max() <= 3e-16
    special = many(np.array([np.inf, -np.inf, 0.0, -0.0, 800.0, -800.0, np.nan]))
    np.testing.assert_array_equal(special[:6], [1.0, -1.0, 0.0, -0.0, 1.0, -1.0])
    assert np.signbit(special[3]) and np.isnan(special[6])


def test_the_registry_finds_every_law_by_its_module():
    assert set(LAWS) == {"tanh_rational", "none", "viscous", "exponential"}
    assert all(LAWS[name].name == name for name in LAWS)


def test_law_coefficients_are_validated():
    from stickslip.validation import InputError
    with pytest.raises(InputError, match="b3"):
        TanhRationalLaw(b3=-1.0)
    with pytest.raises(InputError, match="cb"):
        ViscousLaw(cb=float("inf"))
    with pytest.raises(InputError, match="smoothing_speed"):
        ExponentialLaw(smoothing_speed=0.0)
