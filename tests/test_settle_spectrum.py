"""linear.settle_spectrum: the settle test's largest real part and kappa from one
eigendecomposition per distinct Jacobian (docs/choices.md, "Chain set-up cost"), against
the definitions computed here independently: numpy's eigvals of J, and the condition
number of the complex eigenvector matrix of D J D^-1."""
from pathlib import Path

import numpy as np
import pytest

from stickslip.models import linear as L
from stickslip.control.controllers import LawBatch
from stickslip.models.parameters import Parameters

RPM = np.pi / 30.0
#: 40, 60 (twice) RPM at 245 kN: unstable (stick-slip); 150 RPM at 100 kN: stable
W = np.array([40.0, 60.0, 60.0, 150.0]) * RPM
WOB = np.array([245.0, 245.0, 245.0, 100.0])


def well():
    return Parameters.from_toml(Path(__file__).parents[1] / "examples" / "land_well_5km.toml")


def definitions(params, control, w, wob):
    J = L.jacobian_rows(params, control, w, wob)
    n = J.shape[-1]
    d = np.concatenate([np.full(n // 2, L.settle_frequency(params)), np.ones(n // 2)])
    _, V = np.linalg.eig(J * d[:, None] / d[None, :])
    return np.linalg.eigvals(J).real.max(axis=-1), np.linalg.cond(V)


@pytest.mark.parametrize("case", ["well", "lumped_batch"])
def test_settle_spectrum_equals_the_definitions(case):
    if case == "well":
        params, control, w, wob = well(), None, W, WOB
        lam_tol = 2e-12  # measured 5.4e-13 (the eigenvalues of D J D^-1 against J)
    else:
        params, w, wob = Parameters(), W[:3], WOB[:3]
        control = LawBatch(kP1=np.array([0.0, 1e3, 2e3]), kP2=np.zeros(3),
                           kD1=np.full(3, 300.0), kD2=np.zeros(3), kW=np.array([0.0, 1.0, 1.0]),
                           wob_source="bit")
        lam_tol = 3e-14  # measured 8.9e-15 (kP1 = 0: angles relative to node 0's)
    lam0, kappa0 = definitions(params, control, w, wob)
    lam, kappa = L.settle_spectrum(params, control, w, wob)
    np.testing.assert_allclose(lam, lam0, rtol=0, atol=lam_tol)
    np.testing.assert_allclose(kappa, kappa0, rtol=1.5e-14)  # measured 3.3e-15 (real SVD)
    np.testing.assert_array_equal(L.transient_bound(params, control, w, wob), kappa)
    if case == "well":
        assert (lam[:3] > 0).all() and lam[3] < 0  # the cases are what the names say


def test_stable_only_skips_kappa_where_the_settle_test_cannot_arm():
    lam, kappa = L.settle_spectrum(well(), None, W, WOB)
    lam_s, kappa_s = L.settle_spectrum(well(), None, W, WOB, stable_only=True)
    np.testing.assert_array_equal(lam_s, lam)
    assert np.isinf(kappa_s[lam >= 0]).all()
    np.testing.assert_array_equal(kappa_s[lam < 0], kappa[lam < 0])
