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
from stickslip.models.bitrock import NoTorqueLaw, TanhRationalLaw
from stickslip.control.controllers import ControlLaw
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, simulate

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
@pytest.mark.slow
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


@pytest.mark.parametrize("control", [None, S1], ids=["imposed", "s1"])
@pytest.mark.slow
def test_energy_balance_of_a_ten_element_string(control):
    chain = rc.ten_element_string()
    assert chain.elements == 10 and chain.absolute_damping.min() > 0
    sol = rc.solve(rc.model_from_chain(chain, TanhRationalLaw(), control), 60.0, 245.0,
                   duration=50.0)
    assert sol.sss() > 1.0
    e = rc.energy_terms(sol)
    assert min(e["d_rel"], e["d_abs"], e["w_bit"]) > 0.01 * e["w_in"]   # every term acts
    residual = e["w_in"] - e["d_rel"] - e["d_abs"] - e["w_bit"] - e["d_e"]
    assert abs(residual) < 2e-11 * e["w_in"], e       # measured 5e-12


def test_wave_front_reaches_the_bit_after_L_over_c():
    g, c = rc.uniform_string()
    chain = g.chain()
    t_wave = 5000.0 / c
    t_elem = t_wave / chain.elements
    sol = rc.solve(rc.model_from_chain(chain, NoTorqueLaw()), 60.0, 0.0,
                   duration=1.5 * t_wave, rtol=1e-9, atol=1e-12)
    t = np.linspace(0.0, 1.5 * t_wave, 30001)
    w_ref = 60.0 * math.pi / 30.0
    arrival, first_signal = rc.front_arrival(t, sol.bit_speed(t), w_ref)
    assert abs(arrival - t_wave) < t_elem, (arrival, t_wave, t_elem)
    # causality: nothing reaches the bit long before the front (measured 0.91 L/c)
    assert first_signal > 0.8 * t_wave
