"""Contact friction along a deviated well in the dynamics (docs/model.md §17.3): the nodes'
contact strengths from the soft-string normal force, the engine's steppers against an
independent Radau solve (tests/reference_chain.py with its own friction law), and the
off-bottom checks of Aarsnes & Shor (2018): the steady torque while rotating is the
integral of the dynamic contact torque, the torque stored before the bottom breaks free
that of the static one, and a stick-slip oscillation's surface torque stays between the
static integral T_s and T_s (2 f − 1), f = μ_d / μ_s."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import reference_chain as rc
from stickslip.core.simulation import SimSettings, simulate, simulate_batch
from stickslip.models.parameters import Parameters
from stickslip.models.torque_drag import node_contact, torque_drag
from stickslip.models.well import GRAVITY, Survey, Well

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "deviated_well.toml"
WELL = Parameters.from_toml(EXAMPLE)
OFF = WELL.off_bottom()


def reference_model(params, wob):
    """The chain of ``params`` for tests/reference_chain with its contacts at ``wob``."""
    c = params.well.contact
    strengths = node_contact(params.string, params.well, [0.0 if params.well.off_bottom
                                                          else wob])[0]
    m = rc.model_from(params)
    return dataclasses.replace(m, contact=(strengths, c.friction_static, c.friction_dynamic,
                                           c.stick_speed * rc.RPM))


def static_integral(params):
    """T_s = ∫ μ_s N r_o ds of the string off bottom [kN·m]."""
    return node_contact(params.string, params.well, [0.0])[0].sum() \
        * params.well.contact.friction_static / 1e3


def test_a_straight_inclined_well_presses_each_node_with_its_weights_normal_part():
    """A well inclined at 40° from the surface: N = w sin θ on every element, so node i's
    strength is w sin θ r_o times the length it stands for (half of each element beside
    it), at any weight-on-bit (a straight string's tension presses nothing)."""
    theta = math.radians(40.0)
    string = WELL.string
    well = Well(Survey(np.array([0.0, 3000.0]), np.full(2, theta), np.zeros(2)),
                mud_density=1200.0)
    got = node_contact(string, well, [0.0, 150.0])
    chain = string.chain()
    share = np.zeros(chain.inertia.size)
    share[:-1] += chain.element_length / 2
    share[1:] += chain.element_length / 2
    want = np.zeros_like(share)
    for s, lo, hi in zip(string.sections, np.r_[0.0, np.cumsum([x.length for x in string.sections])],
                         np.cumsum([x.length for x in string.sections])):
        w = GRAVITY * math.pi / 4 * (s.od ** 2 - s.id ** 2) * s.effective_density \
            * (1.0 - 1200.0 / s.density)
        depth = chain.depth
        lo_i = np.clip(np.r_[0.0, depth[:-1] + chain.element_length / 2], lo, hi)
        hi_i = np.clip(np.r_[depth[:-1] + chain.element_length / 2, depth[-1]], lo, hi)
        want += w * math.sin(theta) * s.od / 2 * (hi_i - lo_i)
    assert np.isclose(share.sum(), 2500.0)
    np.testing.assert_allclose(got[0], want, rtol=1e-12)
    np.testing.assert_allclose(got[1], want, rtol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("rpm, duration", [(20.0, 30.0), (60.0, 60.0)],
                         ids=["stick_slip", "oscillation"])
def test_the_engine_matches_radau_off_bottom(rpm, duration):
    """Off bottom from rest under imposed speed: at 20 RPM the string sticks and slips on
    the wall (SSS 1.1), at 60 RPM the start-up's oscillation decays. RODAS3 (its step
    stops just past every contact's switch) and RK4 against Radau at rtol = atol = 1e-9;
    measured errors 7.7e-6 and 1.0e-7 (implicit), 3e-8 and 4e-9 (RK4) over 60 s."""
    want = rc.solve(reference_model(OFF, 0.0), rpm, 0.0, duration=duration, method="Radau",
                    rtol=1e-9, atol=1e-9).sss()
    assert want > (0.5 if rpm < 30 else 0.05)
    for integrator, tol in (("implicit", 3e-5), ("rk4", 1e-6)):
        st = SimSettings(duration=duration, early_exit=False, integrator=integrator)
        got = simulate_batch([rpm], [0.0], params=OFF, settings=st, workers=1).metrics["sss"][0]
        assert abs(got - want) < tol, (integrator, got, want)


@pytest.mark.slow
def test_the_engine_matches_radau_on_bottom():
    """On bottom at 60 RPM, 100 kN: the bit law and the contacts at that weight-on-bit's
    tension (the build section presses the pipe less than off bottom); measured error
    6.8e-6 (error-controlled steps)."""
    on = node_contact(WELL.string, WELL.well, [100.0])[0]
    off = node_contact(WELL.string, WELL.well, [0.0])[0]
    assert on.sum() < off.sum()
    want = rc.solve(reference_model(WELL, 100.0), 60.0, 100.0, duration=40.0, method="Radau",
                    rtol=1e-9, atol=1e-9).sss()
    assert want > 0.5   # stick-slip at the bit
    got = simulate_batch([60.0], [100.0], params=WELL,
                         settings=SimSettings(duration=40.0, early_exit=False),
                         workers=1).metrics["sss"][0]
    assert abs(got - want) < 2e-5


def test_the_steady_torque_while_rotating_is_the_dynamic_contacts_integral():
    """At 120 RPM off bottom the contacts slide at their dynamic friction (the decay from
    the static one is e^-119 there): the steady rotation's surface torque is torque and
    drag's rotating off bottom (the integral of μ_d N r_o), the modal damping taking none
    at a uniform speed; a run from rest ends there."""
    want = torque_drag(OFF.string, OFF.well).profiles["rotating_off_bottom"].surface_torque_knm
    assert OFF.chain().absolute_damping.max() == 0.0
    steady = simulate(120.0, 0.0, params=OFF, init="steady",
                      settings=SimSettings(duration=1.0, perturbation=0.0))
    assert steady.series["top_torque"][0] / 1e3 == pytest.approx(want, rel=1e-9)
    run = simulate(120.0, 0.0, params=OFF, settings=SimSettings(duration=120.0,
                                                                early_exit=False))
    tail = np.asarray(run.series["top_torque"])[run.t > 110.0] / 1e3
    assert np.abs(tail - want).max() < 5e-3 * want


def test_a_slow_start_stores_the_static_integral_before_the_bottom_breaks_free():
    """With μ_d = μ_s (no weakening) and a slow start (5 RPM; the string winds up for 36 s),
    the surface torque when the bit's node first slides (its speed past the stick speed)
    is the static integral T_s: every node holds its static friction then (measured
    5.1e-4 above it, the string's inertia; the largest torque before, 3.3e-4 above)."""
    c = OFF.well.contact
    same = dataclasses.replace(OFF, well=dataclasses.replace(
        OFF.well, contact=dataclasses.replace(c, friction_dynamic=c.friction_static)))
    r = simulate(5.0, 0.0, params=same, settings=SimSettings(duration=60.0, early_exit=False))
    bit = np.abs(np.asarray(r.series["bit_speed"]))
    first = np.argmax(bit > c.stick_speed * rc.RPM)
    assert 30.0 < r.t[first] < 40.0
    ts = static_integral(same)
    torque = np.asarray(r.series["top_torque"]) / 1e3
    assert torque[first] == pytest.approx(ts, rel=1.5e-3)
    assert torque[:first].max() < ts * 1.001


@pytest.mark.parametrize("rpm", [5.0, 10.0])
def test_an_off_bottom_oscillation_swings_between_the_static_bounds(rpm):
    """Aarsnes & Shor (2018, JPSE 163), off-bottom stick-slip on the wall's friction: the
    surface torque of the oscillation stays below the static integral T_s and above
    T_s (2 f − 1), f = μ_d / μ_s (0.833 here: 12.78 and 8.52 kN·m); measured 9.54–11.87
    (5 RPM) and 9.82–11.58 kN·m (10 RPM) over the second minute."""
    r = simulate(rpm, 0.0, params=OFF, settings=SimSettings(duration=120.0, early_exit=False))
    assert r.metrics["sss"] > 1.0   # the whole string sticks and slips
    c = OFF.well.contact
    ts = static_integral(OFF)
    f = c.friction_dynamic / c.friction_static
    torque = np.asarray(r.series["top_torque"])[r.t > 60.0] / 1e3
    assert torque.max() < ts
    assert torque.min() > ts * (2 * f - 1)
    assert torque.max() - torque.min() > 0.1 * ts   # a real swing


def test_a_well_needs_a_string_from_geometry_and_off_bottom_needs_a_well(tmp_path):
    from stickslip.validation import InputError
    with pytest.raises(InputError, match="needs a string from geometry"):
        Parameters(well=WELL.well)
    with pytest.raises(InputError, match="give a \\[well\\]"):
        Parameters().off_bottom()
    assert OFF.bit_rock.name == "none" and OFF.well.off_bottom
    again = Parameters.from_dict(OFF.to_dict())
    assert again.well.off_bottom and again.bit_rock.name == "none"
    np.testing.assert_allclose(again.well.survey.inc, OFF.well.survey.inc, rtol=1e-15)


def test_a_map_in_the_well_is_its_runs_each_with_its_weights_contacts():
    """A map over RPM x WOB in the well: each point is simulate_batch's run at it (its
    contacts at that point's weight-on-bit: the build section's tension presses the pipe
    less under more weight, 2.3 % less contact at 150 kN than at 50 kN)."""
    from stickslip.sweeps.maps import run_map
    st = SimSettings(duration=10.0)
    m = run_map("imposed", [30.0, 60.0], [50.0, 150.0], params=WELL, settings=st,
                progress=False)
    R, W = np.meshgrid([30.0, 60.0], [50.0, 150.0])
    b = simulate_batch(R.ravel(), W.ravel(), params=WELL, settings=st)
    for name in ("sss", "peak_top_torque_knm"):
        np.testing.assert_array_equal(m.dataset[name].values.ravel(), b.metrics[name])
    c50, c150 = node_contact(WELL.string, WELL.well, [50.0, 150.0]).sum(axis=1)
    assert 0.9 < c150 / c50 < 0.99
    one = simulate_batch([30.0], [150.0], params=WELL, settings=st)
    assert one.metrics["peak_top_torque_knm"][0] == b.metrics["peak_top_torque_knm"][2]
