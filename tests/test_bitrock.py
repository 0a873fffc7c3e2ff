"""Bit-rock laws: the study's formula (§3), slopes against finite differences, the bounds used
for the step size, and the compiled torque against the NumPy one."""
import math

import numpy as np
import pytest

from stickslip.models.bitrock import (
    LAWS, N_COEF, NoTorqueLaw, TanhRationalLaw, ViscousLaw, compiled_torque)

W = np.concatenate([np.linspace(-20.0, 20.0, 4001), [-1e-3, 0.0, 1e-3, 1 / math.sqrt(4.5595)]])
LAW_OBJECTS = [TanhRationalLaw(), TanhRationalLaw(b0=3000.0, b1=1.2, b2=2.0, b3=0.7,
                                                  wob_calibration=150.0),
               ViscousLaw(), NoTorqueLaw()]


def spec_torque(w, wob):
    """Spec §3 written out by hand."""
    return -5671.0 * (wob / 245.0) * (math.tanh(0.4775 * w) + 8.7854 * w / (1 + 4.5595 * w * w))


@pytest.mark.parametrize("w", [-3.0, -0.2, 0.0, 0.05, 0.5, 1.0, 4.0, 10.47, 16.8])
@pytest.mark.parametrize("wob", [100.0, 245.0, 300.0])
def test_default_law_is_the_spec_formula(w, wob):
    assert TanhRationalLaw().torque(w, wob) == pytest.approx(spec_torque(w, wob), rel=1e-14, abs=1e-12)


def test_torque_opposes_rotation_and_is_linear_in_wob():
    law = TanhRationalLaw()
    t = law.torque(W, 200.0)
    assert np.all(t[W > 0] < 0) and np.all(t[W < 0] > 0)
    np.testing.assert_allclose(law.torque(W, 2 * 137.0), 2 * law.torque(W, 137.0), rtol=1e-14)
    np.testing.assert_allclose(law.torque(W, 245.0), -law.torque(-W, 245.0), rtol=1e-14, atol=1e-12)


@pytest.mark.parametrize("law", LAW_OBJECTS, ids=lambda x: x.name)
@pytest.mark.parametrize("wob", [0.0, 120.0, 300.0])
def test_slope_matches_central_differences(law, wob):
    h = 1e-5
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


@pytest.mark.parametrize("law", [LAW_OBJECTS[0], LAW_OBJECTS[1], NoTorqueLaw()], ids=lambda x: x.name)
def test_max_abs_torque_bounds_the_torque(law):
    fine = np.linspace(-200.0, 200.0, 400001)
    for wob in (1.0, 245.0):
        assert np.abs(law.torque(fine, wob)).max() <= law.max_abs_torque(wob) * (1 + 1e-12) + 1e-12
    assert ViscousLaw().max_abs_torque(1.0) == np.inf


@pytest.mark.parametrize("law", LAW_OBJECTS, ids=lambda x: x.name)
def test_compiled_torque_equals_numpy_torque(law):
    coef = law.coefficients()
    assert coef.shape == (N_COEF,)
    for wob_kn in (0.0, 87.5, 245.0, 312.0):
        got = np.array([compiled_torque(law.law_id, coef, w, wob_kn * 1e3) for w in W])
        np.testing.assert_allclose(got, law.torque(W, wob_kn), rtol=1e-13, atol=1e-10)


def test_engine_tanh_is_within_a_few_1e_16_of_numpy_everywhere():
    from numba import njit

    from stickslip.models.bitrock import tanh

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


def test_unknown_law_id_is_nan_and_ids_are_unique():
    assert math.isnan(compiled_torque(99, np.zeros(N_COEF), 1.0, 1.0))
    ids = [cls.law_id for cls in LAWS.values()]
    assert len(set(ids)) == len(ids)
    assert set(LAWS) == {"tanh_rational", "none", "viscous"}


def test_law_coefficients_are_validated():
    from stickslip.validation import InputError
    with pytest.raises(InputError, match="b3"):
        TanhRationalLaw(b3=-1.0)
    with pytest.raises(InputError, match="cb"):
        ViscousLaw(cb=float("inf"))
