"""The reduced string under imposed speed (stickslip.models.reduction, docs/model.md
§13.8): its statics and spectrum against the full chain's and the Craig–Bampton model's
(closed forms of the linear algebra), its runs against the full chain's at stick-slip, its
size independent of the string's, and its refusals."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from stickslip.core.simulation import SimSettings, simulate
from stickslip.models import reduction
from stickslip.models.modes import natural_frequencies
from stickslip.models.parameters import Parameters
from stickslip.models.strings import Chain
from stickslip.validation import InputError

ROOT = Path(__file__).resolve().parents[1]
from long_string import LENGTH, string  # the benchmark's 3,337 m string


def receptance(chain, w):
    """The bit's receptance of a chain held at the top, (K − w² M)⁻¹ at the bit (undamped)."""
    m, k, _ = chain.matrices()
    a = (k - w * w * m)[1:, 1:]
    e = np.zeros(a.shape[0])
    e[-1] = 1.0
    return np.linalg.solve(a, e)[-1]


@pytest.fixture(scope="module")
def chains(tmp_path_factory):
    full = string(334, tmp_path_factory.mktemp("red")).chain()
    return full, reduction.reduce_chain(full)


def test_statics_are_exact_and_the_low_spectrum_is_the_full_chains(chains):
    full, red = chains
    w1 = natural_frequencies(full, "fixed", 1)[0]
    # the interior modes below 100 ω_1, counted on the dense interior eigenproblem
    m, k, _ = full.matrices()
    lam = scipy.linalg.eigvalsh(k[1:-1, 1:-1], m[1:-1, 1:-1])
    kept = int(np.sum(lam <= (100 * w1) ** 2))
    assert red.elements == kept + 1 == 40
    # the bit's static compliance (the series springs) and the steady twist top to bit
    assert np.sum(1 / red.stiffness) == pytest.approx(np.sum(1 / full.stiffness), rel=1e-12)
    assert red.steady_twist(6.0, -9e3).sum() == pytest.approx(full.steady_twist(6.0, -9e3).sum(),
                                                              rel=1e-12)
    # the lowest natural frequencies (measured: 1e-6 relative for the first, 7.5e-6 the 4th)
    got, want = natural_frequencies(red, "fixed", 6), natural_frequencies(full, "fixed", 6)
    assert np.max(np.abs(got / want - 1)) < 3e-5
    assert abs(got[0] / want[0] - 1) < 3e-6
    # proportional damping carried over: β k on every element
    beta = full.damping[0] / full.stiffness[0]
    assert np.allclose(red.damping, beta * red.stiffness, rtol=1e-14, atol=0)
    assert np.all(red.absolute_damping == 0) and red.inertia[0] == full.inertia[0]


def test_the_chain_is_the_craig_bampton_models_bit(chains):
    """The short chain's bit receptance is the Craig–Bampton model's (the Lanczos
    realisation is exact: measured 5e-12), and the full chain's to within the truncation
    (measured: 1.5e-7 at 0.5 ω_1, 2.6e-4 at 3.3 ω_1 next to the second mode, 3.7e-4 at
    20 ω_1)."""
    full, red = chains
    mr, kr = reduction.craig_bampton(full, reduction.BAND)
    w1 = natural_frequencies(full, "fixed", 1)[0]
    for f in (0.5, 3.3, 20.0, 80.0):
        w = f * w1
        cb = np.linalg.solve(kr - w * w * mr, np.eye(mr.shape[0])[0])[0]
        assert receptance(red, w) == pytest.approx(cb, rel=1e-8)
    for f, tol in ((0.5, 5e-7), (3.3, 1e-3), (20.0, 1e-3)):
        w = f * w1
        assert receptance(red, w) == pytest.approx(receptance(full, w), rel=tol)


def test_the_size_does_not_grow_with_the_string(tmp_path):
    sizes = [reduction.reduce_chain(string(n, tmp_path).chain()).elements
             for n in (334, 1000, 3000)]
    assert sizes == [40, 39, 39]


@pytest.mark.parametrize("elements", [334, 1000])
def test_a_reduced_run_matches_the_full_chain_at_stick_slip(tmp_path, elements):
    """Imposed 60 RPM, 245 kN, 200 s from rest. Measured, reduced − full: SSS +5.8e-5
    (334) and +6.2e-5 (1000); stick fraction +2e-5; period +2.5e-4 s; peak top torque
    −0.16 %. The full chain's SSS is itself within 1.5e-5 of Radau (test_adaptive_steps)."""
    p = string(elements, tmp_path)
    full = simulate(60.0, 245.0, params=p, settings=SimSettings(early_exit=False), record=False)
    red = simulate(60.0, 245.0, params=p, settings=SimSettings(early_exit=False, reduce=True),
                   record=True, sample_interval=0.05)
    assert full.sss > 2.0
    assert abs(red.sss - full.sss) < 1e-4
    a, b = full.metrics, red.metrics
    assert abs(a["stick_fraction"] - b["stick_fraction"]) < 1e-4
    assert abs(a["period_s"] - b["period_s"]) < 1e-3
    assert b["peak_top_torque_knm"] == pytest.approx(a["peak_top_torque_knm"], rel=5e-3)
    # a reduced run reports the top and the bit alone
    assert red.node_speed.shape == (2, red.t.size)
    assert list(red.node_depth) == [0.0, pytest.approx(LENGTH)]
    assert np.array_equal(red.node_speed[1], red.series["bit_speed"])


def test_the_reduction_is_refused_where_it_does_not_apply(tmp_path):
    p = string(100, tmp_path)
    st = SimSettings(reduce=True, duration=1.0)
    from stickslip.control.controllers import ControlLaw
    with pytest.raises(InputError, match="^reduce: the reduction applies under imposed"):
        simulate(60.0, 245.0, params=p, settings=st, record=False,
                 control=ControlLaw(kP1=10.0, kD1=50.0))
    with pytest.raises(InputError, match="^reduce: the reduction applies to a string from geometry"):
        simulate(60.0, 245.0, settings=st, record=False)
    well = Parameters.from_toml(ROOT / "examples" / "deviated_well.toml")
    with pytest.raises(InputError, match=r"^reduce: a string in a deviated \[well\]"):
        simulate(60.0, 245.0, params=well, settings=st, record=False)
    c = p.chain()
    viscous = Chain(c.inertia, c.stiffness, np.zeros(c.elements), 0.3 * np.ones(c.elements + 1),
                    c.element_length)
    with pytest.raises(reduction.ReductionError, match="^reduce: the reduction needs damping"):
        reduction.reduce_chain(viscous)
    with pytest.raises(InputError, match="^reduce: a reduced string has no elements"):
        SimSettings(reduce=True, resolve_waves=True)
    with pytest.raises(InputError, match=r"^reduce_band must be in \[1, 1e\+06\]"):
        SimSettings(reduce=True, reduce_band=0.5)
    with pytest.raises(InputError, match="^reduce must be true or false"):
        SimSettings(reduce=1)


def test_the_cli_refuses_in_one_line(tmp_path):
    out = subprocess.run([sys.executable, "-m", "stickslip.cli", "simulate", "--rpm", "60",
                          "--wob", "245", "--reduce", "--duration", "1"],
                         capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "stickslip simulate: error: reduce: the reduction applies to a string from geometry; "
        "the lumped [string] has nothing to reduce"]
