"""The field controllers (pi, softtorque, ztorque; issue 12) on the one engine: their time
series and SSS against the independent scipy closed loops of tests/reference_field.py at
stick-slip points, the engine's Jacobian (finite differences of its own right-hand side)
and equilibrium against the closed forms on the lumped string and the 5 km chain, the early
exits with controller states against full runs, a map, a linear map and a tune of pi with
real numbers, and the CLI's bad input. The Jacobian's and the equilibrium's references are
the closed forms of tests/closed_forms.py (formerly control.field.loop_jacobian and
steady_states): the package builds both from the loop's compiled right-hand side
(stickslip.engine.linearize), so these check that generic path.

Measured errors (max over the recorded 0.01 s grid, relative to the channel's range; SSS
absolute) at 60 RPM, 245 kN: pi from steady 5.5e-10 (bit), 3.9e-9 (top), SSS 2.7e-8; pi from
rest with the torque limit binding (14 kN·m) 1.2e-6, 3.0e-8, 1.2e-8; softtorque 9.6e-7,
1.6e-5, 2.8e-6; with compensation 0.3 9.6e-7, 6.8e-5, 1.2e-6; ztorque 8.2e-9, 4.7e-5, 2.5e-9;
NORCE's ztorque 1.4e-9, 7.3e-6, 4.4e-8. Tolerances are ~4x those. Those are RK4's (the
``rk4`` integrator, its step from the whole loop's spectral radius: 0.44 ms under the stiff
PI); the IMEX step (``imex``, docs/model.md §14.11, at 10.9 ms here) has its own, measured
in the same way: pi 1.9e-4, 1.9e-2, 1.1e-5; limited 2.0e-3, 6.6e-2, 7.8e-6; softtorque
7.9e-5, 1.7e-4, 8.9e-6; compensated 9.1e-5, 3.7e-4, 7.9e-6; ztorque 2.7e-4, 7.3e-3, 2.0e-6;
NORCE's 4.5e-5, 9.1e-4, 7.6e-6 (the top-drive speed's range is small under a stiff loop,
and its fast transients are what an L-stable step damps); tolerances ~3x those.
"""
import numpy as np
import pytest

import closed_forms as cf
import reference as ref
import reference_field as rf
from stickslip import cli
from stickslip.control.controllers import get_strategy
from stickslip.models.linear import jacobian_rows
from stickslip.models.systems import equilibrium
from stickslip.sweeps.maps import run_map
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, prepare, simulate, simulate_batch
from stickslip.sweeps.tuning import tune

P = Parameters()
RPM, WOB = 60.0, 245.0

# (name, rule options, init, duration, tolerances (bit, top, sss))
CASES = [
    ("pi", {}, "steady", 40.0, (2e-9, 2e-8, 1e-7)),
    ("pi", {"torque_limit": 14e3}, "rest", 40.0, (5e-6, 1.2e-7, 5e-8)),
    ("softtorque", {}, "steady", 60.0, (4e-6, 6e-5, 1.2e-5)),
    ("softtorque", {"compensation": 0.3}, "steady", 60.0, (4e-6, 3e-4, 5e-6)),
    ("ztorque", {}, "steady", 60.0, (3e-8, 2e-4, 1e-8)),
    ("ztorque", {"impedance_factor": 0.25, "low_pass": 5e-3, "high_pass": 20.0}, "steady",
     60.0, (6e-9, 3e-5, 2e-7)),
]


# the same cases on the IMEX step: tolerances (bit, top, sss), ~3x the measured errors
IMEX_TOL = [(6e-4, 6e-2, 4e-5), (6e-3, 0.2, 3e-5), (2.5e-4, 6e-4, 3e-5), (3e-4, 1.2e-3, 2.5e-5),
            (9e-4, 2.2e-2, 6e-6), (1.5e-4, 3e-3, 2.5e-5)]
INTEGRATED = ([(*c, "rk4") for c in CASES]
              + [(*c[:4], t, "imex") for c, t in zip(CASES, IMEX_TOL)])


@pytest.mark.parametrize("name, opts, init, duration, tol, integrator", INTEGRATED)
@pytest.mark.slow
def test_engine_against_the_scipy_closed_loop(name, opts, init, duration, tol, integrator):
    """The engine's recorded run against Radau at rtol 1e-9 from the same initial state (the
    engine's rest or equilibrium-plus-kick state; the reference's absolute coordinates are
    the deviations at t = 0): bit and top-drive speed, and SSS over the second half."""
    law = get_strategy(name).law(opts)
    st = SimSettings(duration=duration, integrator=integrator)
    r = simulate(RPM, WOB, control=law, init=init, settings=st)
    (_, prep), = prepare(RPM, WOB, control=law, init=init, settings=st).groups
    assert prep.stepper.name == {"rk4": "rk4", "imex": "ars343"}[integrator]
    z0 = prep.z0
    if init == "rest":
        assert not z0.any()
    sol = rf.solve(rf.loop_from_rule(ref.model_from(P), law.rules(P)[0]), RPM, WOB,
                   duration=duration, y0=z0[0])
    s = sol.series(r.t)
    assert np.ptp(s["bit_speed"]) > 5.0  # stick-slip, not a settled point
    eb = np.max(np.abs(r.series["bit_speed"] - s["bit_speed"])) / np.ptp(s["bit_speed"])
    et = np.max(np.abs(r.series["top_speed"] - s["top_speed"])) / np.ptp(s["top_speed"])
    assert eb < tol[0] and et < tol[1]
    assert r.metrics["sss"] == pytest.approx(sol.sss(), abs=tol[2])
    if "torque_limit" in opts:  # the limit binds
        assert np.max(np.abs(r.series["top_torque"])) == pytest.approx(opts["torque_limit"])


LAND = Parameters.from_toml("examples/land_well_5km.toml")


@pytest.mark.parametrize("name, opts", [("pi", {}), ("softtorque", {"compensation": 0.3}),
                                         ("ztorque", {})])
@pytest.mark.parametrize("params", [P, LAND], ids=["lumped", "geometry"])
@pytest.mark.slow
def test_engine_jacobian_is_the_loop_jacobian(name, opts, params):
    """At the prepared equilibrium (the closed form's, tests/closed_forms.field_equilibrium)
    the engine's right-hand side with its own bit law vanishes; the eigenvalues of its
    finite-difference Jacobian (2n + ns states) are the closed-form loop Jacobian's (twists,
    speeds, states; tests/closed_forms.field_loop_jacobian at the node-0 inertia the engine
    integrates) plus the rigid turn's 0; and the generic reduced Jacobian
    (models.linear.jacobian_rows) is the closed form's in its coordinates."""
    law = get_strategy(name).law(opts)
    w = RPM * ref.RPM
    (_, prep), = prepare(RPM, WOB, control=law, params=params,
                         settings=SimSettings(duration=10.0)).groups
    chain = params.chain()
    n = chain.inertia.size
    rule = law.rules(params)[0]
    zeq = prep.zeq
    want = cf.field_equilibrium(chain, rule, params.bit_rock.torque(w, WOB), w)
    # measured (entry by entry, relative) at most 1.3e-16 (lumped), 1.5e-15 (geometry)
    np.testing.assert_allclose(zeq[0], want, rtol=1e-12, atol=0)
    np.testing.assert_allclose(equilibrium(law, params, w, WOB), zeq[0], rtol=1e-12, atol=0)
    f0 = prep.lin.rates(zeq, [0], real=True)[0]
    # measured at most 6.2e-16 (lumped), 1.4e-12 (geometry) of max(1, |zeq|)
    assert np.max(np.abs(f0)) < 1e-10 * max(1.0, np.max(np.abs(zeq)))
    J = prep.lin.jacobian(zeq)[0]
    lj = cf.field_loop_jacobian(chain, rule, params.bit_rock.slope(w, WOB),
                                node0_inertia=chain.inertia[0])
    ev = np.sort_complex(np.linalg.eigvals(J))
    want = np.sort_complex(np.concatenate([np.linalg.eigvals(lj), [0.0]]))
    scale = np.max(np.abs(want))
    # measured at most 7.0e-12 (lumped softtorque), 2.1e-12 (geometry) of the largest |eig|
    assert np.max(np.abs(ev - want)) < 1e-10 * scale
    gen = jacobian_rows(params, law, w, WOB)
    t = cf.twist_coordinates(n, law.n_states)
    closed = np.linalg.solve(t, lj @ t)
    # measured 9.4e-12 (lumped), 7.4e-14 (geometry), entry by entry relative to the largest
    # entry of its row (with SoftTorque solving node 0 at the rule's I_TD instead of the
    # chain's node-0 inertia, 2902.3 kg·m² against 2900, the geometry's would be 3.4e-4)
    err = np.abs(gen - closed) / np.abs(closed).max(axis=1, keepdims=True)
    assert err.max() < 1e-9


@pytest.mark.parametrize("integrator", ["rk4", "imex"])
@pytest.mark.parametrize("gains", [{"Kp": 3e4, "Ki": 1e4}, {"Kp": 500.0, "Ki": 2e3}])
def test_early_exits_with_controller_states_agree_with_full_runs(gains, integrator):
    """Periodic (60 RPM, 245 kN; 90, 300) and settled (150, 100) exits of a PI against the
    same runs to the horizon: SSS within the exits' own bounds (cycle_tol 1e-5 of the range;
    a settled run is widened by settle_tol = 1e-6). On the IMEX step the stiff PI's cycles
    (Kp = 3e4) do not repeat to 1e-5 at 10.9 ms, so that run goes to the horizon."""
    law = get_strategy("pi").law(gains)
    pts = ([60, 90, 150], [245, 300, 100])
    a = simulate_batch(*pts, control=law, init="steady",
                       settings=SimSettings(duration=300, integrator=integrator))
    b = simulate_batch(*pts, control=law, init="steady",
                       settings=SimSettings(duration=300, early_exit=False,
                                            integrator=integrator))
    assert a.metrics["status"][2] == "settled"
    if integrator == "rk4" or gains["Kp"] < 1e4:
        assert a.metrics["status"][0] == "periodic"
    assert np.all(b.metrics["status"] == "ok")
    assert np.all(np.abs(a.metrics["sss"] - b.metrics["sss"]) <= 2e-5 * a.metrics["sss"] + 1e-6)
    assert b.metrics["sss"][2] <= a.metrics["sss"][2] <= 1.0001e-6


def test_map_of_softtorque_is_its_runs_and_the_linear_map_its_eigenvalues():
    """A nonlinear map of the rule-set softtorque (no tuning) gives the SSS of the same
    simulate_batch; a linear map of ztorque the largest real part of the finite-difference
    Jacobian's eigenvalues without the rigid turn's 0."""
    rpm, wob = [60.0, 150.0], [150.0, 245.0]
    st = SimSettings(duration=40.0)
    m = run_map("softtorque", rpm, wob, settings=st, init="steady", progress=False)
    R, W = np.meshgrid(rpm, wob)
    b = simulate_batch(R.ravel(), W.ravel(), control=get_strategy("softtorque").law({}),
                       init="steady", settings=st)
    np.testing.assert_array_equal(m.dataset["sss"].values.ravel(), b.metrics["sss"])
    assert np.nanmax(b.metrics["sss"]) > 0.2  # 0.237 at 60 RPM, 245 kN: growing stick-slip
    lin = run_map("ztorque", rpm, wob, method="linear", progress=False)
    law = get_strategy("ztorque").law({})
    (idx, prep), = prepare(R.ravel(), W.ravel(), control=law, settings=st).groups
    np.testing.assert_array_equal(idx, np.arange(4))
    jac = prep.lin.jacobian(prep.zeq)        # the engine's, at each prepared equilibrium
    for k, (i, j) in enumerate(np.ndindex(R.shape)):
        ev = np.linalg.eigvals(jac[k])
        ev = np.delete(ev, np.argmin(np.abs(ev)))
        got = float(lin.max_real_eig[i, j])
        # measured at most 5.4e-16 of the largest |eigenvalue|
        assert got == pytest.approx(ev.real.max(), abs=1e-12 * np.abs(ev).max())


def test_tune_pi_beats_the_stiff_pi_rule():
    """tune pi-tuned at a stick-slip point: its cost (RMS top-drive speed error) is below
    the stiff-PI rule's at the same settings, and the result reruns to that cost as the
    gains given to pi."""
    st = SimSettings(duration=30.0)
    rule = simulate(RPM, WOB, control=get_strategy("pi").law({}), settings=st, record=False)
    r = tune("pi-tuned", RPM, WOB, settings=st, starts=2)
    assert set(r.gains) == {"Kp", "Ki"}
    assert r.cost < 0.9 * rule.metrics["rms_top_error"]
    again = simulate(RPM, WOB, control=get_strategy("pi").law(r.gains), settings=st,
                     record=False)
    assert again.metrics["rms_top_error"] == pytest.approx(r.cost, rel=1e-12)


@pytest.mark.parametrize("argv, word", [
    (["tune", "--strategy", "softtorque", "--rpm", "60", "--wob", "245"], "tuning rule"),
    (["simulate", "--strategy", "ztorque", "--gains", "low_pass=0"], "low_pass"),
    (["simulate", "--strategy", "ztorque", "--gains", "high_pass=-1"], "high_pass"),
    (["simulate", "--strategy", "pi", "--gains", "torque_limit=0"], "torque_limit"),
    (["simulate", "--strategy", "softtorque", "--gains", "f_c=-1"], "tuning_frequency"),
    (["simulate", "--strategy", "softtorque", "--gains", "f_c=0"], "tuning_frequency"),
    (["simulate", "--strategy", "softtorque", "--gains", "speed_filter=1e-3"], "speed_filter"),
    (["simulate", "--strategy", "pi", "--gains", "Kp=1e3"], "Ki"),
    (["simulate", "--strategy", "softpid"], "--strategy"),
])
def test_cli_bad_input_exits_2_with_one_line(argv, word, capsys, tmp_path):
    if argv[0] == "simulate":
        argv = argv + ["--rpm", "60", "--wob", "245", "--duration", "5"]
    code = cli.main(argv)
    err = capsys.readouterr()
    assert code == 2
    lines = err.err.strip().splitlines()
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in err.err
    assert err.out == ""
