"""The one kernel (stickslip.engine.kernel) on chains: the lumped string's part (two nodes as
constants) and the chain part of its one-element chain give the same numbers bit for bit,
and the lumped string's record written from the closed forms gives the builder's numbers;
the generic Jacobian (central differences of the compiled right-hand side) equals the
closed forms for N = 1 and the hand-written chain Jacobian (tests/closed_forms.py) for
N > 1; its equilibria are equilibria; recorded runs balance energy; and RK4 converges at
fourth order on a multi-node string. (The independent scipy model of the chain is
tests/reference_chain.py.)
"""
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from stickslip.control.controllers import ControlLaw, get_strategy
from stickslip.core.metrics import energy_residual, energy_terms
from stickslip.core.simulation import SimSettings, prepare, simulate, simulate_batch
from stickslip.engine import kernel as K
from stickslip.engine import run as R
from stickslip.engine.linearize import loop_rates
from stickslip.engine.steppers.rk4 import RK4
from stickslip.engine.system import System, system_for
from stickslip.models.linear import jacobian_rows, settle_frequency
from stickslip.models.parameters import Parameters
from stickslip.models.strings import Chain, Damping, GeometryString, Section
from stickslip.models.systems import RPM, ImposedSpeed, TwoDOF, equilibrium
from stickslip.parts.strings.chain import Chain as ChainPart
from stickslip.parts.strings.lumped import Lumped

sys.path.insert(0, str(Path(__file__).resolve().parent / "data"))
import make_n1_regression as M  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from closed_forms import (  # noqa: E402
    chain_jacobian,
    imposed_equilibrium,
    lumped_jacobian,
    lumped_prepared,
    lumped_record_values,
    two_dof_equilibrium,
)

FROZEN = json.loads((Path(__file__).resolve().parent / "data" / "n1_regression.json").read_text())
CASES = dict(M.cases())


def _string(damping=Damping("modal_ratio", (0.05,)), elements=6):
    """A 1.2 km pipe in ``elements`` elements over a 100 m collar in one."""
    return GeometryString((Section(1200.0, 0.127, 0.10861, elements=elements),
                           Section(100.0, 0.1651, 0.0714375, elements=1)),
                          top_drive_inertia=500.0, bit_inertia=20.0, damping=damping)


SHORT_GEO = Parameters(string=_string())
DAMPINGS = [Damping("modal_ratio", (0.05,)), Damping("rayleigh", (0.02, 0.01)),
            Damping("viscous_per_metre", (0.5,))]


def _tol(settings):
    return (settings.settle_tol, settings.settle_hold, settings.cycle_tol)


def _builders(kw):
    """The builder's prepared batch of simulate_batch's arguments ``kw`` (the lumped
    string's part, stickslip.parts.strings.lumped)."""
    cases = prepare(kw["rpm"], kw["wob"], control=kw.get("control"), init=kw["init"],
                    settings=kw.get("settings"))
    assert len(cases.groups) == 1
    prep = cases.groups[0][1]
    assert isinstance(prep.system.string, Lumped) and prep.z0.shape[1] == 4
    return prep


def _general(kw):
    """The same cases on the general chain part (stickslip.parts.strings.chain, its size
    read from its arrays) with the lumped string's one-element chain."""
    p = Parameters()
    system = system_for(kw.get("control"), p, RK4())
    system.string = ChainPart([p.chain()])
    return R.prepare(system, np.asarray(kw["rpm"], float) * RPM, np.asarray(kw["wob"], float),
                     kw.get("settings") or SimSettings(), wn=settle_frequency(p),
                     init=kw["init"])


def _run(prep, settings=None, n_record=0):
    out, status, rec = R.run(prep, _tol(settings or SimSettings()), n_record=n_record)
    return np.column_stack([out[k] for k in K.OUT]), status, rec


@pytest.mark.parametrize("label", ["imposed/rest", "imposed/steady", "s1/0/rest", "s2/1/steady",
                                   "s3/0/rest", "s4/0/steady", "s4/1/rest"])
def test_the_lumped_string_on_the_chain_kernel_is_the_lumped_kernel_bit_for_bit(label):
    """The lumped string's part run with its record and its equilibrium (the settle test's
    and the steady start's) written from the two-inertia closed forms
    (tests/closed_forms.lumped_prepared) gives every output and status of the builder's
    batch, from rest and from the steady state. The record is the closed forms' bit for
    bit; the equilibrium, Newton's on the loop's rates, is within 3e-14 rad of them
    (measured 2.8e-14; the former kernel took them bit for bit), so the outputs agree to
    rounding: measured at most 2.1e-14 relative (the settled and steady cases), asserted
    1e-13; the statuses are the frozen ones."""
    kw = CASES[label]
    prep = _builders(kw)
    closed = lumped_prepared(prep, Parameters(), kw.get("control"), kw["init"])
    for f in Lumped.Record._fields:
        np.testing.assert_array_equal(getattr(closed.loop().string, f),
                                      getattr(prep.loop().string, f))
    np.testing.assert_allclose(prep.zeq, closed.zeq, rtol=0, atol=1e-13)
    np.testing.assert_allclose(prep.z0, closed.z0, rtol=0, atol=1e-13)
    out_b, st_b, _ = _run(prep)
    out_c, st_c, _ = _run(closed)
    np.testing.assert_array_equal(st_b, st_c)
    np.testing.assert_allclose(out_b, out_c, rtol=1e-13, atol=0)
    assert [K.STATUS[k] for k in st_b] == FROZEN["cases"][label]["status"]


@pytest.mark.parametrize("label", ["imposed/rest", "s2/1/steady", "s3/0/rest", "s4/1/rest"])
def test_the_sized_specialisation_is_the_general_one_bit_for_bit(label):
    """The study's cases on the lumped string's part (its two nodes a constant of the
    record's type: the kernel keeps the four states in registers) and on the general chain
    part (the size read from its arrays) of the same one-element chain: the same numbers,
    every output, every status (ok, settled, periodic among them), and the same step,
    equilibrium, settle bound and initial state."""
    kw = CASES[label]
    a, b = _builders(kw), _general(kw)
    assert isinstance(b.system.string, ChainPart)
    for name in ("dt", "zeq", "kappa", "settle"):
        np.testing.assert_array_equal(a.case[name], b.case[name])
    np.testing.assert_array_equal(a.z0, b.z0)
    (oa, sa, _), (ob, sb, _) = _run(a), _run(b)
    np.testing.assert_array_equal(sa, sb)
    np.testing.assert_array_equal(oa, ob)
    assert [K.STATUS[i] for i in sa] == FROZEN["cases"][label]["status"]


def test_the_sized_specialisation_records_the_general_ones_series_bit_for_bit():
    law = get_strategy("s3").law({"kP": 100.0, "kD": 500.0, "kW": 2.0})
    settings = SimSettings(duration=20.0)
    kw = dict(rpm=[60.0], wob=[200.0], control=law, init="rest", settings=settings)
    (a, t), (b, _) = (p.recording(20.0, 0.01) for p in (_builders(kw), _general(kw)))
    (_, _, ra), (_, _, rb) = _run(a, settings, t.size), _run(b, settings, t.size)
    assert ra.shape == (1, t.size, K.NCH + 4)
    assert np.isfinite(ra[0, -1]).all()  # the whole run was recorded
    np.testing.assert_array_equal(ra, rb)


def test_the_engine_refuses_loops_it_cannot_run():
    """(Was: run_arrays refuses rows it cannot run; the rows are gone.) A loop in which a
    part reads a signal no part produces, or an unknown signal, is refused when it is
    composed; a batch of chains of different sizes, and a record with a row count other
    than the batch's cases, are refused when they are built."""
    p = Parameters()
    system = system_for(ControlLaw(kP1=300.0, kD1=500.0), p)

    class NoString:  # a string part that measures nothing
        role, name, inputs, outputs = "string", "mute", (), ()

    with pytest.raises(ValueError, match="which no part of the loop produces"):
        System(NoString(), system.bit, system.wob, system.top, system.estimator).check()

    class Odd:
        role, name, inputs, outputs = "top", "odd", ("top_speed_squared",), ("top_torque",)

    with pytest.raises(ValueError, match="unknown signal 'top_speed_squared'"):
        System(system.string, system.bit, system.wob, Odd(), system.estimator).check()
    with pytest.raises(ValueError, match="one size"):
        ChainPart([SHORT_GEO.chain(), p.chain()])
    from stickslip.parts.base import batch_record
    vals = dict(lumped_record_values(p), k=np.array([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match="3 rows for 2 cases"):
        batch_record(Lumped.Record, 2, vals)


def test_the_builders_lumped_rows_are_the_closed_forms():
    """The builder's record of the lumped string (Lumped from Chain.from_lumped) equals the
    one written from the two-inertia closed forms, bit for bit; its equilibrium is the
    closed form's to rounding (measured 1.6e-16 relative)."""
    law = ControlLaw(kP1=300.0, kD1=500.0)
    prep = prepare(60.0, 200.0, control=law).groups[0][1]
    assert isinstance(prep.system.string, Lumped)
    want = lumped_record_values(Parameters())
    assert prep.system.string.values(1) == want
    got = prep.loop().string
    for f, x in want.items():
        np.testing.assert_array_equal(getattr(got, f), [x])
    zq = two_dof_equilibrium(Parameters(), law, np.array([60.0 * RPM]), np.array([200.0]))
    np.testing.assert_allclose(prep.zeq, zq, rtol=1e-14)


def test_the_chain_kernel_records_the_lumped_series_bit_for_bit():
    """The builder's recording equals the closed forms' record's (from rest: no
    equilibrium enters), bit for bit; simulate_batch records it, the lumped string's NCH
    channels as ever, and its node speeds are the general chain part's recorded ones."""
    law = get_strategy("s3").law({"kP": 100.0, "kD": 500.0, "kW": 2.0})
    settings = SimSettings(duration=20.0)
    kw = dict(rpm=[60.0], wob=[200.0], control=law, init="rest", settings=settings)
    prep = _builders(kw)
    (a, t), (b, _), (c, _) = (p.recording(20.0, 0.01) for p in (
        prep, lumped_prepared(prep, Parameters(), law, "rest"), _general(kw)))
    (_, _, rec_l), (_, _, rec_cf), (_, _, rec_c) = (_run(x, settings, t.size) for x in (a, b, c))
    np.testing.assert_array_equal(rec_l, rec_cf)
    r = simulate_batch([60.0], [200.0], control=law, record=True, workers=1, settings=settings)
    assert r.rec.shape[2] == K.NCH  # a lumped run exposes its NCH channels, as before
    np.testing.assert_array_equal(r.rec, rec_l[:, :, :K.NCH])
    np.testing.assert_array_equal(r[0].node_speed, rec_c[0, :, K.NCH:K.NCH + 2].T)


LAWS = [None, ControlLaw(kP1=300.0, kP2=40.0, kD1=500.0, kD2=60.0, kW=3.0, wob_source="bit"),
        ControlLaw(kP1=300.0, kD1=500.0, kW=3.0, wob_source="top"),
        ControlLaw(kP2=700.0, kD2=90.0, kW=5.0, wob_source="bit", wob_limit_mode="constrain")]


@pytest.mark.parametrize("control", LAWS)
def test_chain_jacobian_of_one_element_is_the_closed_form(control):
    """The production Jacobian (generic: central differences of the compiled right-hand side
    of the tangent loop) of the lumped string is the study's hand-written closed form
    (measured 1.2e-11 of max |J| imposed, 6.6e-13 controlled; asserted 1e-8, the
    differences' own error), and the hand-written chain Jacobian of its one-element chain
    is the closed form bit for bit (each row's torques summed before the division).
    At W_ref = 0 (no bit torque) the weight-on-bit loop does not act in the engine: a
    saturating actuator's band f W_ref is empty (the closed form, which keeps kW, is wrong
    there), and under the constraint reading W = 0 is the floor's kink (the differences see
    half the loop; not compared)."""
    p = Parameters()
    w, wob = np.array([5.0, 8.0, 12.0]), np.array([150.0, 260.0, 0.0])
    want = lumped_jacobian(p, control, w, wob)
    got = jacobian_rows(p, control, w, wob)
    assert got.shape == want.shape == (3,) + ((2, 2) if control is None else (4, 4))
    scale = np.abs(want).max(axis=(1, 2))[:, None, None]
    fed = control is not None and control.kW > 0
    loaded = wob > 0 if fed else np.ones(3, dtype=bool)
    np.testing.assert_allclose(got[loaded], want[loaded], rtol=0,
                               atol=1e-8 * scale[loaded].max())
    if fed and control.wob_limit_mode == "saturate":
        cut = ControlLaw(control.kP1, control.kP2, control.kD1, control.kD2)
        np.testing.assert_allclose(got[~loaded], lumped_jacobian(p, cut, w, wob)[~loaded],
                                   rtol=0, atol=1e-8 * scale[~loaded].max())
        # (and the closed form's kW term is far above that tolerance: 3e-3 of max |J|)
        assert np.abs(want[~loaded] - got[~loaded]).max() > 1e-4 * scale[~loaded].max()
    law = p.bit_rock
    kw = 0.0 if control is None else control.kW
    closed = chain_jacobian(Chain.from_lumped(p.string), control, law.slope(w, wob),
                            law.dtorque_dwob(w, wob) * kw)
    np.testing.assert_array_equal(closed, want)


def test_chain_equilibrium_of_the_lumped_string_is_the_closed_form():
    """models.systems.equilibrium of the lumped string (Newton's method on the loop's
    rates) is the closed forms to rounding (measured 2.2e-16 of max |z|, asserted 2e-15;
    the former kernel's was them bit for bit), for single laws, a LawBatch (NaN where
    kP1 + kP2 = 0 and the bit loads the string: the engine's whole row, the closed forms'
    angles) and imposed speed, over points with and without bit torque. Without bit torque
    and without gains every rotation at w_ref with the string untwisted is steady (the
    closed form says none, NaN): the engine gives the one with node 0 at angle 0."""
    p = Parameters()
    rng = np.random.default_rng(11)
    w = rng.uniform(2.0, 17.0, 40)
    wob = np.concatenate([[0.0], rng.uniform(50.0, 300.0, 39)])

    def close(a, b):
        # where there is none, the closed forms' angles are NaN, the engine's whole row
        none = np.isnan(b).any(axis=-1)
        np.testing.assert_array_equal(np.isnan(a), np.broadcast_to(none[..., None], a.shape))
        ok = ~none
        np.testing.assert_allclose(a[ok], b[ok], rtol=0, atol=2e-15 * np.abs(b[ok]).max())

    close(equilibrium(None, p, w, wob), imposed_equilibrium(p, w, wob))
    close(ImposedSpeed().equilibrium(p, w[3], wob[3]), imposed_equilibrium(p, w[3], wob[3]))
    for name in ("s1", "s2", "s3", "s4"):
        s = get_strategy(name)
        b = np.array(s.bounds())
        G = b[:, 0] + rng.random((40, len(s.gains))) * (b[:, 1] - b[:, 0])
        G[:3, :] = 0.0  # no proportional gain: no equilibrium
        laws = s.law_batch(G)
        got = equilibrium(laws, p, w, wob)
        want = two_dof_equilibrium(p, laws, w, wob)
        close(got[1:], want[1:])
        np.testing.assert_array_equal(got[0], [0.0, 0.0, w[0], w[0]])  # wob 0: no load
        one = s.law(dict(zip(s.gains, G[5])))
        close(TwoDOF(one).equilibrium(p, w[5], wob[5]),
              two_dof_equilibrium(p, one, w[5], wob[5]))


@pytest.mark.parametrize("damping", DAMPINGS, ids=lambda d: d.kind)
@pytest.mark.parametrize("strategy", ["imposed", "s3"])
def test_chain_jacobian_matches_finite_differences_and_equilibria_are_equilibria(damping, strategy):
    """On a 7-element string: the equilibrium's rates (the loop's own law) vanish to
    round-off of the bit torque's scale (measured <= 7.7e-15 of it, asserted as before
    1e-10); the generic Jacobian equals the hand-written chain Jacobian
    (tests/closed_forms.chain_jacobian; measured <= 1.2e-13 of max |J|, asserted 1e-8, the
    central differences' own error); and central differences of the loop's own right-hand
    side (the bit law itself, not its tangent) at the equilibrium equal it too (measured
    <= 7.4e-11, asserted as before 1e-7)."""
    p = Parameters(string=_string(damping))
    control = None if strategy == "imposed" else ControlLaw(kP1=300.0, kP2=40.0, kD1=500.0,
                                                            kD2=60.0, kW=3.0, wob_source="bit")
    chain = p.chain()
    n = chain.inertia.size
    w_ref = 60.0 * RPM
    zeq = equilibrium(control, p, w_ref, 200.0)
    assert zeq.shape == (2 * n,)

    def rhs(z):
        return loop_rates(control, p, w_ref, 200.0, np.atleast_2d(z), real=True)[0]

    f0 = rhs(zeq)[0]
    # the bit torque's scale: residuals of an equilibrium are round-off of it
    acc = abs(p.bit_rock.torque(w_ref, 200.0)) / chain.inertia.min()
    assert np.abs(f0).max() <= 1e-10 * acc
    keep = np.arange(2 * n) if control is not None else np.array(
        [i for i in range(2 * n) if i not in (0, n)])
    zz = []
    hs = []
    for col in keep:
        h = 1e-6 * max(1.0, abs(zeq[col]))
        zp, zm = zeq.copy(), zeq.copy()
        zp[col] += h
        zm[col] -= h
        zz += [zp, zm]
        hs.append(h)
    f = rhs(np.array(zz))[:, keep]
    J = ((f[0::2] - f[1::2]) / (2 * np.array(hs))[:, None]).T
    law = p.bit_rock
    want = chain_jacobian(chain, control, law.slope(w_ref, 200.0),
                          law.dtorque_dwob(w_ref, 200.0) * (control.kW if control else 0.0))
    scale = np.abs(want).max()
    np.testing.assert_allclose(J, want, rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(jacobian_rows(p, control, w_ref, 200.0), want, rtol=0,
                               atol=1e-8 * scale)


@pytest.mark.parametrize("damping", DAMPINGS, ids=lambda d: d.kind)
@pytest.mark.parametrize("control", [None, ControlLaw(kP1=1e4, kD1=100.0, kW=10.0,
                                                      wob_source="top")])
def test_recorded_chain_runs_balance_energy(damping, control):
    """Work in at the top = dissipated (element and absolute damping) + work on the rock +
    change of kinetic and spring energy, over a stick-slip run of a 7-element string."""
    p = Parameters(string=_string(damping))
    r = simulate(60.0, 200.0, control=control, params=p, settings=SimSettings(duration=30.0),
                 sample_interval=0.002)
    assert r.node_speed.shape == (8, r.t.size) and r.element_twist.shape == (7, r.t.size)
    assert r.stick_fraction > 0  # the case exercises stick-slip
    terms = energy_terms(r, p)
    # measured: at most 3e-7 of the work in (modal damping, controlled) at this recording
    assert abs(energy_residual(terms)) <= 1e-6 * terms["w_in"]


def test_rk4_converges_at_fourth_order_on_a_chain():
    """Halving the step divides the error of the bit speed at a fixed time by ~16: the
    differences of successive refinements fall by 2⁴ (from a run from rest, before it
    first sticks, where the solution is smooth)."""
    p = Parameters(string=_string(Damping("rayleigh", (0.02, 0.002))))
    prep = prepare(60.0, 200.0, params=p, settings=SimSettings(integrator="rk4")).groups[0][1]
    assert prep.stepper.method == "rk4"
    dt0 = prep.dt[0]
    sols = []
    for m in (1, 2, 4):
        dt = 0.01 / max(1, int(np.ceil(0.01 / dt0))) / m
        r = simulate(60.0, 200.0, params=p, sample_interval=0.01,
                     settings=SimSettings(duration=1.0, dt_max=dt, integrator="rk4"))
        sols.append(r.node_speed)
    d1 = np.abs(sols[0] - sols[1]).max()
    d2 = np.abs(sols[1] - sols[2]).max()
    assert 12.0 < d1 / d2 < 20.0


def test_imposed_speed_holds_node_0_and_records_it():
    r = simulate(60.0, 200.0, params=SHORT_GEO, settings=SimSettings(duration=5.0))
    np.testing.assert_array_equal(r.node_speed[0], 60.0 * RPM)
    np.testing.assert_array_equal(r.node_speed[-1], r.series["bit_speed"])
    np.testing.assert_allclose(r.element_twist.sum(axis=0), r.series["twist"], rtol=1e-12)
    assert r.node_depth[-1] == pytest.approx(1300.0)


def test_the_plot_of_a_multi_node_run_adds_the_space_time_panel():
    from stickslip.plotting import figures as plotting
    r = simulate(60.0, 200.0, params=SHORT_GEO, settings=SimSettings(duration=5.0))
    lumped = simulate(60.0, 200.0, settings=SimSettings(duration=5.0))
    fig = plotting.plot_runs([r])
    from matplotlib.collections import QuadMesh
    meshes = [c for a in fig.axes for c in a.collections if isinstance(c, QuadMesh)]
    assert len(fig.axes) == 3  # bit speed, the space-time panel and its colour bar
    assert meshes[0].get_array().size == r.node_speed.size  # (the colour bar draws one too)
    assert len(plotting.plot_runs([lumped]).axes) == 1


def test_maps_and_tuning_take_a_string_from_geometry(tmp_path, capsys):
    """A map cell is the same case as simulate_batch's (bit for bit), a tuning on a chain
    returns gains within bounds at a finite cost, and the CLI runs a geometry config."""
    from stickslip import cli
    from stickslip.sweeps.maps import run_map
    from stickslip.sweeps.tuning import tune
    s = SimSettings(duration=20.0)
    m = run_map("imposed", rpm=[40.0, 80.0], wob=[150.0, 250.0], params=SHORT_GEO, settings=s,
                progress=False, checkpoint=False)
    b = simulate_batch([40.0, 80.0, 40.0, 80.0], [150.0, 150.0, 250.0, 250.0], params=SHORT_GEO,
                       settings=s)
    np.testing.assert_array_equal(m.sss.ravel(), b.metrics["sss"])
    assert m.sss.max() > 1.0  # stick-slip cells
    t = tune("s1", 60.0, 200.0, params=SHORT_GEO, settings=s, starts=2, seed=1)
    assert np.isfinite(t.cost) and 0 <= t.gains["kP"] <= 1e5 and 0 <= t.gains["kD"] <= 1e3
    cfg = tmp_path / "geo.toml"
    cfg.write_text('[string]\ntop_drive_inertia = 500.0\nbit_inertia = 20.0\n'
                   '[[string.section]]\nlength = 1200.0\nod = 0.127\nid = 0.10861\nelements = 4\n')
    assert cli.main(["simulate", "--config", str(cfg), "--rpm", "60", "--wob", "200",
                     "--duration", "20", "--json"]) == 0
    assert '"status"' in capsys.readouterr().out


def test_early_exits_on_a_chain_agree_with_full_runs():
    """A chain's settle test (kappa of its (2N+2)-square eigenvector matrix) and periodic
    skip: settled runs report SSS within the settle bound (1e-6) of the full run's; skipping
    periods moves SSS by at most 2e-5 (measured 4.6e-6: the step grid's phase, as for the
    lumped string); both take far fewer steps."""
    law = ControlLaw(kP1=1000.0, kD1=900.0, kW=10.0, wob_source="bit")
    # on the RK4 step's grid (the implicit step's coarser grid moves a skip's SSS more:
    # 2.2e-5 measured)
    full = SimSettings(early_exit=False, integrator="rk4")
    for control, status, tol in ((law, "settled", 1e-6), (None, "periodic", 2e-5)):
        a = simulate_batch([120.0, 160.0], [100.0, 100.0], control=control, params=SHORT_GEO,
                           settings=SimSettings(integrator="rk4"))
        b = simulate_batch([120.0, 160.0], [100.0, 100.0], control=control, params=SHORT_GEO,
                           settings=full)
        assert list(a.metrics["status"]) == [status, status]
        np.testing.assert_allclose(a.metrics["sss"], b.metrics["sss"], rtol=0, atol=tol)
        assert np.all(a.steps < b.steps / 4)


@pytest.mark.parametrize("control", [None, "s2", "s3-observed"], ids=["imposed", "s2", "observed"])
def test_the_step_bound_over_every_tangent_at_once_is_the_one_tangent_at_a_time(control):
    """radius_bound evaluates every bit tangent's Jacobian in one batch of the cases
    repeated: exactly the largest |eigenvalue| of each tangent's own Jacobian, case by case
    (on the lumped string and on the 5 km chain)."""
    from stickslip.engine.linearize import Linear, bit_tangents, radius_bound
    law = None if control is None else ControlLaw(
        kP1=1e4, kD1=300.0, kW=1.0, wob_source="bit",
        bit_speed="observed" if control == "s3-observed" else "measured")
    land = Parameters.from_toml(Path(__file__).parents[1] / "examples" / "land_well_5km.toml")
    rng = np.random.default_rng(3)
    w, W = rng.uniform(4.0, 16.0, 5), rng.uniform(100.0, 300.0, 5)
    for params in (Parameters(), land):
        lin = Linear(system_for(law, params, RK4()), w, W)
        z = lin.guess()
        want = np.zeros(w.size)
        for slope, dwob in bit_tangents(lin):
            J = lin.reduced(lin.jacobian(z, slope, dwob))
            want = np.maximum(want, np.abs(np.linalg.eigvals(J)).max(axis=-1))
        assert np.all(want > 0)
        np.testing.assert_array_equal(radius_bound(lin), want)
