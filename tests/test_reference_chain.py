"""The chain reference (tests/reference_chain.py) checked before the N-node engine exists.

* N = 1 (``Chain.from_lumped`` of the study's string) against today's 2-DOF engine: SSS,
  period, stick fraction and time series, under imposed speed, S1 and S3 (weight-on-bit
  feedback from the bit, saturating). This pins the reference's conventions (signs, absolute
  coordinates, the channels, the weight-on-bit law) on the one case both can run.
* Its own physics: the energy balance of a 10-element string with relative and absolute
  damping (imposed and controlled), and the torsional wave front of a long uniform string
  reaching the bit after L/c.

Measured (development machine, 100 s horizons): N = 1 SSS differences to the engine
1.9e-5 (imposed), 6.4e-6 (S1); bit-speed series <= 7.2e-5 of its range; energy residual
5e-12 of the motor's work; the front's 2/3 point −0.02 element travel times from L/c.
"""
import functools
import math

import numpy as np
import pytest

import reference_chain as rc
from stickslip.bitrock import NoTorqueLaw, TanhRationalLaw
from stickslip.controllers import ControlLaw
from stickslip.parameters import Parameters
from stickslip.simulation import SimSettings, simulate
from stickslip.strings import INCH, Damping, GeometryString, Section

PARAMS = Parameters()
DURATION = 100.0
S1 = ControlLaw(kP1=1e4, kD1=100.0)
S3 = ControlLaw(kP1=100.0, kD1=10.0, kW=10.0, wob_source="bit")  # stick-slip, W saturating
CASES = {"imposed": None, "s1": S1, "s3": S3}


@functools.cache
def n1(name):
    law = CASES[name]
    sol = rc.solve(rc.model_from(PARAMS, law), 60.0, 245.0, duration=DURATION)
    run = simulate(60.0, 245.0, control=law, params=PARAMS,
                   settings=SimSettings(duration=DURATION, early_exit=False))
    return sol, run


# tolerances ~3-5x the measured differences (docstring); the engine's SSS error bar is 1e-3
SERIES_TOL = {"top_speed": 3e-4, "bit_speed": 3e-4, "twist": 5e-5, "top_torque": 1e-4,
              "wob": 1e-4, "bit_torque": 2e-2}


@pytest.mark.parametrize("name", list(CASES))
def test_n1_reference_matches_the_two_dof_engine(name):
    sol, run = n1(name)
    want = sol.sss()
    assert want > 1.0                                    # stick-slip in every case
    assert abs(run.sss - want) < 1e-4, (run.sss, want)
    assert abs(run.period_s - sol.period()) < 1e-3
    assert abs(run.stick_fraction - sol.stick_fraction()) < 2e-3
    ref = sol.series(run.t)
    for ch, tol in SERIES_TOL.items():
        scale = np.abs(ref[ch]).max()
        err = np.abs(run.series[ch] - ref[ch]).max()
        assert err <= tol * scale, (ch, err, scale)
    if name == "s3":  # the saturation was reached (the wob law's clipping is exercised)
        assert np.isclose(ref["wob"].max(), 1.2 * 245.0) and np.isclose(ref["wob"].min(), 0.8 * 245.0)


def ten_element_string():
    pipe = Section(3000.0, 5 * INCH, 4.276 * INCH, elements=10)
    collars = Section(200.0, 6.5 * INCH, 2.8125 * INCH, rigid=True)
    # Rayleigh damping: β K on the twist rates and α M on every node's absolute speed
    return GeometryString((pipe, collars), top_drive_inertia=2900.0,
                          damping=Damping("rayleigh", (0.02, 0.05))).chain()


@pytest.mark.parametrize("control", [None, S1], ids=["imposed", "s1"])
def test_energy_balance_of_a_ten_element_string(control):
    chain = ten_element_string()
    assert chain.elements == 10 and chain.absolute_damping.min() > 0
    sol = rc.solve(rc.model_from_chain(chain, TanhRationalLaw(), control), 60.0, 245.0,
                   duration=50.0)
    assert sol.sss() > 1.0
    e = rc.energy_terms(sol)
    assert min(e["d_rel"], e["d_abs"], e["w_bit"]) > 0.01 * e["w_in"]   # every term acts
    residual = e["w_in"] - e["d_rel"] - e["d_abs"] - e["w_bit"] - e["d_e"]
    assert abs(residual) < 2e-11 * e["w_in"], e       # measured 5e-12


def uniform_string(elements=100, length=5000.0):
    """5" x 4.276" steel pipe, no collars, no bit inertia, no damping."""
    pipe = Section(length, 5 * INCH, 4.276 * INCH, elements=elements)
    g = GeometryString((pipe,), top_drive_inertia=2900.0, damping=Damping("modal_ratio", (0.0,)))
    return g, pipe.wave_speed


def front_arrival(t, bit_speed, w_ref):
    """(first time the bit reaches 2/3 w_ref, first time it reaches 1e-3 w_ref).

    The top starts at w_ref from rest, a step in speed. In a lumped chain the step's front is
    an Airy function (dispersion of the lattice) centred at t = x/c, where it has reached 1/3 of
    the step; the free bit end doubles it. So the bit speed passes 2/3 w_ref at L/c (measured
    −0.02 element travel times at N = 100, −0.04 at N = 25), while a small threshold is met
    early by the Airy precursor, by ~ N^(1/3) element times (1e-3 w_ref: −9 at N = 100): no
    small threshold is "within one element's travel time" of L/c for a lumped chain."""
    return (rc.first_exceedance(t, bit_speed, 2.0 / 3.0 * w_ref),
            rc.first_exceedance(t, bit_speed, 1e-3 * w_ref))


def test_wave_front_reaches_the_bit_after_L_over_c():
    g, c = uniform_string()
    chain = g.chain()
    t_wave = 5000.0 / c
    t_elem = t_wave / chain.elements
    sol = rc.solve(rc.model_from_chain(chain, NoTorqueLaw()), 60.0, 0.0,
                   duration=1.5 * t_wave, rtol=1e-9, atol=1e-12)
    t = np.linspace(0.0, 1.5 * t_wave, 30001)
    w_ref = 60.0 * math.pi / 30.0
    arrival, first_signal = front_arrival(t, sol.bit_speed(t), w_ref)
    assert abs(arrival - t_wave) < t_elem, (arrival, t_wave, t_elem)
    # causality: nothing reaches the bit long before the front (measured 0.91 L/c)
    assert first_signal > 0.8 * t_wave
