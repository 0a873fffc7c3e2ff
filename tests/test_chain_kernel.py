"""The one kernel (engine._run_case) on chains: the lumped string's rows and the rows of its
chain with N = 1 give the same numbers bit for bit, and the study's size compiled as a
constant (the size token) gives the general specialisation's; its Jacobian equals the
closed forms for N = 1 and finite differences of its right-hand side for N > 1; its
equilibria are equilibria; recorded runs balance energy; and RK4 converges at fourth order
on a multi-node string. (The independent scipy model of the chain is tests/reference_chain.py.)
"""
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from stickslip.core import engine as E
from stickslip.control.controllers import ControlLaw, get_strategy
from stickslip.models.linear import chain_jacobian, jacobian_rows
from stickslip.core.metrics import energy_residual, energy_terms
from stickslip.core.cases import recording
from stickslip.models.systems import RPM, ImposedSpeed, TwoDOF, chain_equilibrium
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, prepare, simulate, simulate_batch
from stickslip.models.strings import Chain, Damping, GeometryString, Section

sys.path.insert(0, str(Path(__file__).resolve().parent / "data"))
import make_n1_regression as M  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from closed_forms import (imposed_equilibrium, lumped_jacobian, lumped_rows,  # noqa: E402
                          two_dof_equilibrium)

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


def _both(kw, n_record=0, sample_interval=None):
    """Outputs of simulate_batch's arguments ``kw`` on the builder's rows and on the rows
    written from the two-inertia closed forms (tests/closed_forms.lumped_rows)."""
    p = Parameters()
    fp, ip, z0 = prepare(kw["rpm"], kw["wob"], control=kw.get("control"), init=kw["init"],
                         settings=kw.get("settings"))
    if sample_interval is not None:
        fp, ip, _ = recording(fp, ip, kw["settings"].duration, sample_interval)
    w_ref = np.asarray(kw["rpm"], float) * RPM
    lumped = lumped_rows(fp, p, kw.get("control"), w_ref, np.asarray(kw["wob"], float))
    assert fp.shape[1] == E.NF + E.chain_width(2) and z0.shape[1] == 4
    return (E.run_arrays(fp, ip, z0, n_record=n_record, workers=1),
            E.run_arrays(lumped, ip, z0, n_record=n_record, workers=1))


@pytest.mark.parametrize("label", ["imposed/rest", "imposed/steady", "s1/0/rest", "s2/1/steady",
                                   "s3/0/rest", "s4/0/steady", "s4/1/rest"])
def test_the_lumped_string_on_the_chain_kernel_is_the_lumped_kernel_bit_for_bit(label):
    """The builder's chain rows of the lumped string (n = 2) run on the chain kernel give
    every output of the lumped kernel on the closed forms' rows, bit for bit, from rest and
    from the steady state (the chain's equilibrium is the closed form's, bit for bit)."""
    kw = CASES[label]
    (out_c, st_c, _), (out_l, st_l, _) = _both(kw)
    np.testing.assert_array_equal(out_c, out_l)
    np.testing.assert_array_equal(st_c, st_l)
    assert [E.STATUS_NAMES[k] for k in st_c] == FROZEN["cases"][label]["status"]


def _both_specialisations(fp, ip, z0, n_record=0):
    """Run rows of the n = 2 chain with the size token and without it."""
    res = []
    for tok in ((0.0,) * 4, ()):
        out = np.full((fp.shape[0], E.NO), np.nan)
        status = np.zeros(fp.shape[0], dtype=np.int64)
        rec = np.full((fp.shape[0], max(n_record, 1), E.NCH + 4), np.nan)
        E._run_batch(fp, ip, z0, tok, 1e-6, 0.0, 1e-5, out, status, rec)
        res.append((out, status, rec))
    return res


@pytest.mark.parametrize("label", ["imposed/rest", "s2/1/steady", "s3/0/rest", "s4/1/rest"])
def test_the_sized_specialisation_is_the_general_one_bit_for_bit(label):
    """The study's cases run on the kernel compiled with the state size 4 as a constant (stack
    buffers, unrolled loops); any other size on the general one: the same numbers, every
    output, every status (ok, settled, periodic among them)."""
    fp, ip, z0 = prepare(**CASES[label])
    (oa, sa, _), (ob, sb, _) = _both_specialisations(fp, ip, z0)
    np.testing.assert_array_equal(sa, sb)
    np.testing.assert_array_equal(oa, ob)
    assert [E.STATUS_NAMES[i] for i in sa] == FROZEN["cases"][label]["status"]


def test_the_sized_specialisation_records_the_general_ones_series_bit_for_bit():
    law = get_strategy("s3").law({"kP": 100.0, "kD": 500.0, "kW": 2.0})
    fp, ip, z0 = prepare(60.0, 200.0, control=law, settings=SimSettings(duration=20.0))
    ip[:, E.I_REC] = 1
    steps = int(np.ceil(20.0 / fp[0, E.F_DT] - 1e-9))
    (_, _, ra), (_, _, rb) = _both_specialisations(fp, ip, z0, n_record=steps + 1)
    assert np.isfinite(ra[0, -1]).all()  # the whole run was recorded
    np.testing.assert_array_equal(ra, rb)


def test_run_arrays_refuses_rows_it_cannot_run():
    fp, ip, z0 = prepare([60.0, 80.0], [200.0, 200.0], control=ControlLaw(kP1=300.0, kD1=500.0))
    with pytest.raises(ValueError, match="I_CTRL"):
        bad = ip.copy()
        bad[1, E.I_CTRL] = 7
        E.run_arrays(fp, bad, z0)
    with pytest.raises(ValueError, match="I_NCS"):
        bad = ip.copy()
        bad[1, E.I_NCS] = 2
        E.run_arrays(fp, bad, z0)
    with pytest.raises(ValueError, match="not a chain's"):
        E.run_arrays(fp, ip, z0[:, :3])


def test_the_builders_lumped_rows_are_the_closed_forms():
    """The builder's chain block of the lumped string (Chain.from_lumped) equals the one
    written from the two-inertia closed forms, bit for bit (the equilibrium too)."""
    law = ControlLaw(kP1=300.0, kD1=500.0)
    fc, _, _ = prepare(60.0, 200.0, control=law)
    got = lumped_rows(fc, Parameters(), law, np.array([60.0 * RPM]), np.array([200.0]))
    assert fc.shape == (1, E.NF + E.chain_width(2))
    np.testing.assert_array_equal(got, fc)


def test_the_chain_kernel_records_the_lumped_series_bit_for_bit():
    law = get_strategy("s3").law({"kP": 100.0, "kD": 500.0, "kW": 2.0})
    settings = SimSettings(duration=20.0)
    kw = dict(rpm=[60.0], wob=[200.0], control=law, init="rest", settings=settings)
    fp, ip, _ = prepare(60.0, 200.0, control=law, settings=settings)
    t = recording(fp, ip, 20.0, 0.01)[2]
    (_, _, rec_c), (_, _, rec_l) = _both(kw, n_record=t.size, sample_interval=0.01)
    np.testing.assert_array_equal(rec_c, rec_l)
    r = simulate_batch([60.0], [200.0], control=law, record=True, workers=1, settings=settings)
    assert r.rec.shape[2] == E.NCH  # a lumped run exposes its NCH channels, as before
    np.testing.assert_array_equal(r.rec, rec_l[:, :, :E.NCH])
    np.testing.assert_array_equal(r[0].node_speed, rec_c[0, :, E.NCH:E.NCH + 2].T)


LAWS = [None, ControlLaw(kP1=300.0, kP2=40.0, kD1=500.0, kD2=60.0, kW=3.0, wob_source="bit"),
        ControlLaw(kP1=300.0, kD1=500.0, kW=3.0, wob_source="top"),
        ControlLaw(kP2=700.0, kD2=90.0, kW=5.0, wob_source="bit", wob_limit_mode="constrain")]


@pytest.mark.parametrize("control", LAWS)
def test_chain_jacobian_of_one_element_is_the_closed_form(control):
    """The production Jacobian (from the chain's parts) of the lumped string is the study's
    hand-written closed form, bit for bit (each row's torques summed before the division)."""
    p = Parameters()
    w, wob = np.array([5.0, 8.0, 12.0]), np.array([150.0, 260.0, 0.0])
    want = lumped_jacobian(p, control, w, wob)
    np.testing.assert_array_equal(jacobian_rows(p, control, w, wob), want)
    law = p.bit_rock
    kw = 0.0 if control is None else control.kW
    got = chain_jacobian(Chain.from_lumped(p.string), control, law.slope(w, wob),
                         law.dtorque_dwob(w, wob) * kw)
    np.testing.assert_array_equal(got, want)


def test_chain_equilibrium_of_the_lumped_string_is_the_closed_form():
    """models.chain_equilibrium of the n = 2 chain is the closed forms bit for bit, for
    single laws, a LawBatch (NaN where kP1 + kP2 = 0) and imposed speed, over points with
    and without bit torque."""
    p = Parameters()
    rng = np.random.default_rng(11)
    w = rng.uniform(2.0, 17.0, 40)
    wob = np.concatenate([[0.0], rng.uniform(50.0, 300.0, 39)])
    chain = p.chain()
    np.testing.assert_array_equal(chain_equilibrium(chain, p, None, w, wob),
                                  imposed_equilibrium(p, w, wob))
    np.testing.assert_array_equal(ImposedSpeed().equilibrium(p, w[3], wob[3]),
                                  imposed_equilibrium(p, w[3], wob[3]))
    for name in ("s1", "s2", "s3", "s4"):
        s = get_strategy(name)
        b = np.array(s.bounds())
        G = b[:, 0] + rng.random((40, len(s.gains))) * (b[:, 1] - b[:, 0])
        G[:3, :] = 0.0  # no proportional gain: no equilibrium
        laws = s.law_batch(G)
        np.testing.assert_array_equal(chain_equilibrium(chain, p, laws, w, wob),
                                      two_dof_equilibrium(p, laws, w, wob))
        one = s.law(dict(zip(s.gains, G[5])))
        np.testing.assert_array_equal(TwoDOF(one).equilibrium(p, w[5], wob[5]),
                                      two_dof_equilibrium(p, one, w[5], wob[5]))


def _rhs(fp, ip, z):
    return E.chain_rhs_point(fp, ip, z)[:z.size]


@pytest.mark.parametrize("damping", DAMPINGS, ids=lambda d: d.kind)
@pytest.mark.parametrize("strategy", ["imposed", "s3"])
def test_chain_jacobian_matches_finite_differences_and_equilibria_are_equilibria(damping, strategy):
    p = Parameters(string=_string(damping))
    control = None if strategy == "imposed" else ControlLaw(kP1=300.0, kP2=40.0, kD1=500.0,
                                                            kD2=60.0, kW=3.0, wob_source="bit")
    fp, ip, _ = prepare(60.0, 200.0, control=control, params=p)
    chain = p.chain()
    n = chain.inertia.size
    zeq = chain_equilibrium(chain, p, control, 60.0 * RPM, 200.0)
    f0 = _rhs(fp[0], ip[0], zeq)
    # the bit torque's scale: residuals of an equilibrium are round-off of it
    acc = abs(p.bit_rock.torque(60.0 * RPM, 200.0)) / chain.inertia.min()
    assert np.abs(f0).max() <= 1e-10 * acc
    keep = np.arange(2 * n) if control is not None else np.array(
        [i for i in range(2 * n) if i not in (0, n)])
    J = np.zeros((keep.size, keep.size))
    for j, col in enumerate(keep):
        h = 1e-6 * max(1.0, abs(zeq[col]))
        zp, zm = zeq.copy(), zeq.copy()
        zp[col] += h
        zm[col] -= h
        J[:, j] = (_rhs(fp[0], ip[0], zp) - _rhs(fp[0], ip[0], zm))[keep] / (2 * h)
    law = p.bit_rock
    want = chain_jacobian(chain, control, law.slope(60.0 * RPM, 200.0),
                          law.dtorque_dwob(60.0 * RPM, 200.0) * (control.kW if control else 0.0))
    scale = np.abs(want).max()
    np.testing.assert_allclose(J, want, rtol=0, atol=1e-7 * scale)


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
    fp, _, _ = prepare(60.0, 200.0, params=p, settings=SimSettings(integrator="rk4"))
    dt0 = fp[0, E.F_DT]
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
