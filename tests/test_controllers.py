"""Control strategies S1-S4 (docs/model.md §7): one general law, its reductions, the weight-on-bit
saturation, the closed-loop Jacobian, the vectorised rows used by tuning, and the
controlled ``simulate`` CLI."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import reference as ref
from closed_forms import lumped_jacobian, two_dof_equilibrium

from stickslip import validation as v
from stickslip.control.controllers import (
    STRATEGIES,
    ControlLaw,
    LawBatch,
    get_strategy,
    parameters,
)
from stickslip.core.simulation import SimSettings, prepare, simulate, simulate_batch
from stickslip.engine import kernel as K
from stickslip.engine.linearize import loop_rates
from stickslip.models.linear import jacobian_rows, max_real_eigenvalue
from stickslip.models.parameters import Parameters
from stickslip.models.systems import RPM, TwoDOF, equilibrium, initial_state
from stickslip.parts.base import Shared

SHORT = SimSettings(duration=30.0)


def law(strategy, **gains):
    return get_strategy(strategy).law(gains)


def series(r):
    return np.column_stack([r.series[c] for c in K.CHANNELS])


# --- the strategies as special cases of one law ---------------------------------------------

def test_strategy_gains_and_sources_follow_the_spec():
    study = {k: STRATEGIES[k] for k in ("s1", "s2", "s3", "s4")}  # (others: issue 12's)
    assert {k: s.gains for k, s in study.items()} == {
        "s1": ("kP", "kD"), "s2": ("kP", "kD", "kW"), "s3": ("kP", "kD", "kW"),
        "s4": ("kP1", "kP2", "kD1", "kD2", "kW")}
    assert {k: s.wob_source for k, s in study.items()} == {
        "s1": "none", "s2": "top", "s3": "bit", "s4": "bit"}
    assert {k: s.cost for k, s in study.items()} == {
        "s1": "top_rms", "s2": "top_rms", "s3": "top_rms_bit_range", "s4": "top_rms_bit_range"}
    # the field's controllers: pi's gains may be given (it runs by its rule) and are tuned
    # as pi-tuned; the others are set by their rules
    assert {k: s.gains for k, s in STRATEGIES.items() if k not in study} == {
        "s3-observed": ("kP", "kD", "kW"), "s4-observed": ("kP1", "kP2", "kD1", "kD2", "kW"),
        "pi": ("Kp", "Ki"), "pi-tuned": ("Kp", "Ki"), "softtorque": (), "ztorque": ()}
    assert [k for k, s in STRATEGIES.items() if s.tuned] == [*study, "s3-observed",
                                                             "s4-observed", "pi-tuned"]
    assert get_strategy("s4").bounds() == [(0.0, 1e5), (0.0, 1e5), (0.0, 1e3), (0.0, 1e3),
                                           (0.0, 1e3)]


def test_s4_without_bit_feedback_gains_equals_s3():
    g = dict(kP=3e4, kD=250.0, kW=40.0)
    s3 = law("s3", **g)
    s4 = law("s4", kP1=g["kP"], kP2=0.0, kD1=g["kD"], kD2=0.0, kW=g["kW"])
    assert s4 == s3
    a = simulate(100, 245, control=s3, settings=SHORT)
    b = simulate(100, 245, control=s4, settings=SHORT)
    np.testing.assert_array_equal(series(a), series(b))
    # and the bit-feedback gains do act: the same run with kP2, kD2 > 0 differs
    c = simulate(100, 245, control=law("s4", kP1=3e4, kP2=5e3, kD1=250.0, kD2=50.0, kW=40.0),
                 settings=SHORT)
    assert np.max(np.abs(c.series["bit_speed"] - a.series["bit_speed"])) > 0.1


@pytest.mark.parametrize("strategy", ["s2", "s3"])
def test_weight_on_bit_feedback_with_zero_gain_equals_s1(strategy):
    s1 = law("s1", kP=2e4, kD=150.0)
    sx = law(strategy, kP=2e4, kD=150.0, kW=0.0)
    a = simulate(80, 200, control=s1, settings=SHORT)
    b = simulate(80, 200, control=sx, settings=SHORT)
    np.testing.assert_array_equal(series(a), series(b))
    np.testing.assert_array_equal(b.series["wob"], 200.0)
    # a nonzero kW changes the run (the feedback is wired)
    c = simulate(80, 200, control=law(strategy, kP=2e4, kD=150.0, kW=20.0), settings=SHORT)
    assert np.ptp(c.series["wob"]) > 1.0


@pytest.mark.parametrize("rpm", [60.0, 100.0])
def test_stiff_s1_approaches_the_imposed_speed_model(rpm):
    """SSS and period of S1 converge to the imposed-speed values as kP, kD grow (~1/kP)."""
    imposed = simulate(rpm, 245, record=False)
    assert imposed.sss > 1.0  # a limit cycle: the comparison is not trivially 0 = 0
    err_sss, err_period = [], []
    for kp, kd in [(1e3, 10.0), (1e4, 100.0), (1e5, 1e3)]:
        r = simulate(rpm, 245, control=ControlLaw(kP1=kp, kD1=kd), record=False)
        err_sss.append(abs(r.sss - imposed.sss))
        err_period.append(abs(r.period_s - imposed.period_s))
    assert err_sss[0] > 3 * err_sss[1] > 9 * err_sss[2]
    assert err_period[0] > 3 * err_period[1] > 9 * err_period[2]
    assert err_sss[2] < 0.005 * imposed.sss
    assert err_period[2] < 0.005 * imposed.period_s
    # the linearisation too: the closed loop's slowest mode tends to the imposed-speed one
    p = Parameters()
    lam0 = max_real_eigenvalue(p, None, rpm * RPM, 245)
    lam = [max_real_eigenvalue(p, ControlLaw(kP1=kp, kD1=kd), rpm * RPM, 245)
           for kp, kd in [(1e3, 10.0), (1e4, 100.0), (1e5, 1e3)]]
    err = np.abs(np.array(lam) - lam0)
    assert err[0] > 3 * err[1] > 9 * err[2] and err[2] < 0.02 * abs(lam0)


# --- weight-on-bit saturation ----------------------------------------------------------------

@pytest.mark.parametrize("strategy,source,limit", [("s2", "top_speed", 0.2),
                                                  ("s3", "bit_speed", 0.2),
                                                  ("s3", "bit_speed", 0.1)])
def test_weight_on_bit_is_the_saturated_law(strategy, source, limit):
    wob, rpm, kw = 245.0, 100.0, 500.0
    c = get_strategy(strategy).law({"kP": 1e4, "kD": 100.0, "kW": kw}, wob_limit=limit)
    r = simulate(rpm, wob, control=c, settings=SHORT)
    w = r.series["wob"]
    lo, hi = (1 - limit) * wob, (1 + limit) * wob
    assert np.all(w >= lo * (1 - 1e-12)) and np.all(w <= hi * (1 + 1e-12))
    # a large gain drives the command onto both bounds during the start from rest
    assert np.isclose(w.min(), lo, rtol=1e-12) and np.isclose(w.max(), hi, rtol=1e-12)
    # every sample is the law of docs/model.md §7 applied to the recorded feedback speed
    expect = np.clip(wob + kw * (r.series[source] - rpm * RPM), lo, hi)
    np.testing.assert_allclose(w, expect, rtol=1e-12)


def test_saturated_loop_matches_the_independent_reference():
    """The closed loop with an active saturation, against scipy DOP853 in absolute coords."""
    p = Parameters()
    c = law("s3", kP=1e4, kD=100.0, kW=300.0)
    r = simulate(100, 245, control=c, settings=SimSettings(duration=10.0))
    m = ref.model_from(p, c)
    sol = ref.solve(m, 100, 245, duration=10.0)
    s = sol.series(r.t)
    # RK4 at the engine's step is accurate to ~1e-5 relative here; the gain kW turns a speed
    # error into kW times that in weight-on-bit [kN]
    tol = 3e-5 * 100 * RPM
    np.testing.assert_allclose(r.series["bit_speed"], s["bit_speed"], atol=tol)
    np.testing.assert_allclose(r.series["top_speed"], s["top_speed"], atol=tol)
    np.testing.assert_allclose(r.series["wob"], s["wob"], atol=c.kW * tol)
    assert np.ptp(s["wob"]) == pytest.approx(0.4 * 245)  # the saturation is active


# --- closed-loop Jacobian against the closed form and finite differences of the engine's rhs --

CASES = [("s1", dict(kP=1e4, kD=100.0), 100, 245),
         ("s2", dict(kP=5e4, kD=300.0, kW=20.0), 60, 150),
         ("s3", dict(kP=2e3, kD=800.0, kW=5.0), 140, 300),
         ("s4", dict(kP1=8e4, kP2=3e3, kD1=50.0, kD2=400.0, kW=12.0), 40, 100)]


@pytest.mark.parametrize("strategy,gains,rpm,wob", CASES)
def test_closed_loop_jacobian_matches_finite_differences(strategy, gains, rpm, wob):
    """The production Jacobian (jacobian_rows: central differences of the tangent loop's
    compiled right-hand side) against the study's hand-written closed form
    (tests/closed_forms.lumped_jacobian; measured <= 2.7e-14 of max |J|, asserted 1e-8) and
    against central differences of the loop's own right-hand side (the bit law itself) at
    the equilibrium, as before (rtol 1e-6); the equilibrium is one (the closed form's to
    rounding: measured 1.4e-16 relative) and the weight-on-bit feedback sits inside its
    band there."""
    p = Parameters()
    c = get_strategy(strategy).law(gains)
    w_ref = rpm * RPM
    zeq = equilibrium(c, p, w_ref, wob)
    np.testing.assert_allclose(zeq, two_dof_equilibrium(p, c, w_ref, wob), rtol=1e-15)

    def rhs(z):
        dz, out = loop_rates(c, p, w_ref, wob, np.atleast_2d(z), real=True)
        return dz, out

    f0, out0 = rhs(zeq)
    np.testing.assert_allclose(f0[0], 0.0, atol=1e-9 * w_ref)
    assert out0[0, 1] == pytest.approx(wob * 1e3)  # W [N]: the reference, unclipped
    J = jacobian_rows(p, c, w_ref, wob)
    want = lumped_jacobian(p, c, w_ref, wob)
    np.testing.assert_allclose(J, want, rtol=0, atol=1e-8 * np.abs(want).max())
    scale = np.array([1.0, 1.0, w_ref, w_ref])
    zz = []
    for j in range(4):
        h = 1e-6 * scale[j]
        zp, zm = zeq.copy(), zeq.copy()
        zp[j] += h
        zm[j] -= h
        zz += [zp, zm]
    f = rhs(np.array(zz))[0]
    fd = ((f[0::2] - f[1::2]) / (2e-6 * scale)[:, None]).T
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-7 * np.abs(J).max())
    # the feedback term is where the source says: bit column for s3/s4, top column for s2
    k_col = {"top": 2, "bit": 3, "none": None}[c.wob_source]
    if k_col is not None:
        no_fb = jacobian_rows(p, ControlLaw(c.kP1, c.kP2, c.kD1, c.kD2), w_ref, wob)
        diff = J - no_fb
        assert np.count_nonzero(diff) == 1 and diff[3, k_col] < 0


def test_linear_stability_agrees_with_the_steady_start():
    """A gain set the linearisation calls stable settles from the perturbed steady state;
    one it calls unstable grows into a limit cycle."""
    p = Parameters()
    stable = law("s3", kP=5e4, kD=800.0, kW=100.0)
    unstable = law("s1", kP=1e4, kD=100.0)
    assert max_real_eigenvalue(p, stable, 60 * RPM, 245) < 0 < \
        max_real_eigenvalue(p, unstable, 60 * RPM, 245)
    b = simulate_batch([60, 60], [245, 245], controls=[stable, unstable], init="steady")
    assert b.metrics["sss"][0] < 0.01 and b.metrics["sss"][1] > 0.5


# --- vectorised batches for many gain sets --------------------------------------------------

def _case_rows(prep, j):
    """Everything the kernel reads of case ``j`` of a prepared batch: its Case fields and
    every record's fields at row j (a Shared field whole), by name."""
    rows = {f"case.{k}": a[j] for k, a in prep.case.items()}
    loop = prep.loop()

    def walk(prefix, rec):
        for name, x in zip(rec._fields, rec):
            if isinstance(x, Shared):
                rows[f"{prefix}.{name}"] = x.value
            elif hasattr(x, "_fields"):
                walk(f"{prefix}.{name}", x)
            else:
                rows[f"{prefix}.{name}"] = x[j]
    for role in loop._fields:
        if role != "case":
            walk(role, getattr(loop, role))
    return rows


def _by_case(cases):
    """case index -> (group, position in it) of a Cases."""
    return {int(i): (prep, k) for _, (idx, prep) in enumerate(cases.groups)
            for k, i in enumerate(idx)}


@pytest.mark.parametrize("init", ["rest", "steady"])
@pytest.mark.slow
def test_law_batch_rows_equal_per_law_rows(init):
    """A batch of many gain sets (a LawBatch, or a field controller's free gains side by
    side) prepares every case as that case alone would be: its step, settle numbers,
    equilibrium, initial state and every part's record, and the same stepper; and a list
    of laws prepares the batch of its LawBatch."""
    rng = np.random.default_rng(3)
    p = Parameters()
    for name, s in STRATEGIES.items():
        if not s.params:  # set by a tuning rule: no gain sets to batch
            continue
        b = np.array(s.bounds())
        G = b[:, 0] + rng.random((12, len(s.gains))) * (b[:, 1] - b[:, 0])
        G[0, 0] = 1.0 if init == "steady" else 0.0  # a bound / tiny proportional gain
        rpm, wob = rng.uniform(40, 160, 12), rng.uniform(100, 300, 12)
        laws = [s.law(dict(zip(s.gains, g))) for g in G]
        batch = prepare(rpm, wob, controls=s.law_batch(G), init=init)
        listed = prepare(rpm, wob, controls=laws, init=init)
        where = _by_case(batch)
        for i, c in enumerate(laws):
            (_, one), = prepare(rpm[i], wob[i], control=c, init=init).groups
            prep, k = where[i]
            assert type(prep.stepper) is type(one.stepper), (name, i)
            got, want = _case_rows(prep, k), _case_rows(one, 0)
            assert got.keys() == want.keys()
            for key in want:
                if key == "case.kappa":
                    # LAPACK's eigenvectors may differ in the last bit between a stack and a
                    # single matrix: the settle bound kappa is compared to round-off
                    np.testing.assert_allclose(got[key], want[key], rtol=1e-12)
                else:
                    np.testing.assert_array_equal(got[key], want[key], err_msg=f"{name} {key}")
            np.testing.assert_array_equal(prep.z0[k], one.z0[0])
            # the node states (a field controller's own states come with them; an observed
            # strategy's observer states follow them)
            zi = initial_state(TwoDOF(c), p, rpm[i] * RPM, wob[i], init)
            np.testing.assert_allclose(prep.z0[k, :zi.shape[-1]], zi, rtol=1e-14, atol=0)
        assert [idx.tolist() for idx, _ in batch.groups] == \
            [idx.tolist() for idx, _ in listed.groups]
        for (_, a), (_, b2) in zip(batch.groups, listed.groups):
            for key in a.case:
                np.testing.assert_array_equal(a.case[key], b2.case[key])
            np.testing.assert_array_equal(a.z0, b2.z0)


def test_a_cases_equilibrium_does_not_depend_on_its_batch():
    """Every case of a batch is prepared as that case alone would be, bit for bit: its
    equilibrium too (the settle test's, and the steady start). Twelve S3 gain sets on the
    observer (8 states more); case 9 (kP 9.1e4 at 133 RPM, 180 kN) is the one whose bits
    differ."""
    rng = np.random.default_rng(3)
    s = STRATEGIES["s3-observed"]
    for k in (2, 3, 3, 5):  # test_law_batch_rows_equal_per_law_rows's draws before it
        rng.random((12, k))
        rng.uniform(40, 160, 12), rng.uniform(100, 300, 12)
    b = np.array(s.bounds())
    G = b[:, 0] + rng.random((12, len(s.gains))) * (b[:, 1] - b[:, 0])
    G[0, 0] = 1.0
    rpm, wob = rng.uniform(40, 160, 12), rng.uniform(100, 300, 12)
    (_, batch), = prepare(rpm, wob, controls=s.law_batch(G), init="steady").groups
    for i in range(12):
        (_, one), = prepare(rpm[i], wob[i], control=s.law(dict(zip(s.gains, G[i]))),
                            init="steady").groups
        np.testing.assert_array_equal(batch.zeq[i], one.zeq[0], err_msg=f"case {i}")
        np.testing.assert_array_equal(batch.z0[i], one.z0[0], err_msg=f"case {i}")


def test_mixed_controls_keep_their_order():
    c = law("s3", kP=1e4, kD=100.0, kW=10.0)
    cases = prepare([60, 100, 140], [245, 200, 150], controls=[c, None, law("s1", kP=1, kD=1)])
    where = _by_case(cases)
    kinds = [(where[i][0].system.top.name, where[i][0].system.wob.source) for i in range(3)]
    assert kinds == [("pd", "bit"), ("imposed", "none"), ("pd", "none")]
    np.testing.assert_allclose(cases.w_ref, np.array([60, 100, 140]) * RPM)
    np.testing.assert_allclose(cases.wob, [245, 200, 150])


def test_law_batch_validation():
    with pytest.raises(v.InputError, match="kP1 must be in"):
        LawBatch(kP1=[1.0, 2e7], kP2=0, kD1=0, kD2=0, kW=0)  # above the physical ceiling
    with pytest.raises(v.InputError, match="kD2 must be in"):
        LawBatch(kP1=1.0, kP2=0, kD1=0, kD2=[np.nan], kW=0)
    with pytest.raises(v.InputError, match="needs wob_source"):
        LawBatch(kP1=1.0, kP2=0, kD1=0, kD2=0, kW=[0.0, 1.0])
    with pytest.raises(v.InputError, match="one wob_source"):
        LawBatch.from_laws([law("s2", kP=1, kD=1, kW=1), law("s3", kP=1, kD=1, kW=1)])
    with pytest.raises(v.NoEquilibriumError):
        prepare([100], [245], controls=get_strategy("s1").law_batch([[0.0, 10.0]]), init="steady")
    b = get_strategy("s4").law_batch([[1, 2, 3, 4, 5]])
    assert b[0] == ControlLaw(1, 2, 3, 4, 5, wob_source="bit")


def test_gain_checks():
    s = get_strategy("s3")
    with pytest.raises(v.InputError, match="unknown gain 'kP1'"):
        s.check_gains({"kP1": 1, "kD": 1, "kW": 1})
    with pytest.raises(v.InputError, match=r"kW must be in \[0, 1000\]"):
        s.check_gains({"kP": 1, "kD": 1, "kW": 1001})
    study = [get_strategy(k) for k in ("s1", "s2", "s3", "s4")]
    for name, p in parameters(study).items():  # the study's bounds, declared by each strategy
        assert p.bounds == (0.0, {"kP": 1e5, "kD": 1e3, "kW": 1e3}[name[:2]])


# --- plot and CLI -------------------------------------------------------------------------------

def test_controlled_plot_has_top_drive_and_wob_panels(tmp_path):
    from stickslip.plotting import figures as plotting
    r = simulate(100, 245, control=law("s2", kP=1e4, kD=100.0, kW=50.0), settings=SHORT)
    fig = plotting.plot_runs([r], path=tmp_path / "run.png")
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels[:4] == ["bit speed [RPM]", "top-drive speed [RPM]", "top-drive torque [kN·m]",
                          "weight-on-bit [kN]"]
    assert (tmp_path / "run.png").stat().st_size > 1000


EXE = shutil.which("stickslip", path=str(Path(sys.executable).parent))
CMD = [EXE] if EXE else [sys.executable, "-m", "stickslip.cli"]


def run_cli(*args):
    return subprocess.run(CMD + list(args), capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)


def test_cli_simulate_controlled(tmp_path):
    png = tmp_path / "s4.png"
    p = run_cli("simulate", "--strategy", "s4", "--gains", "kP1=1e4,kP2=0,kD1=100,kD2=0,kW=10",
                "--rpm", "100", "--wob", "245", "--duration", "20", "--json", "--plot", str(png))
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["control"] == {"kP1": 1e4, "kP2": 0.0, "kD1": 100.0, "kD2": 0.0, "kW": 10.0,
                            "wob_source": "bit", "wob_limit": 0.2, "wob_limit_mode": "saturate"}
    api = simulate(100, 245, control=law("s3", kP=1e4, kD=100.0, kW=10.0),
                   settings=SimSettings(duration=20.0), record=True)  # --plot records too
    assert d["sss"] == pytest.approx(api.sss, rel=1e-12)
    assert png.stat().st_size > 1000


@pytest.mark.parametrize("args,needle", [
    (["--strategy", "s7", "--gains", "kP=1,kD=1"], "--strategy"),
    (["--strategy", "s2", "--gains", "kP=1,kD=1,kQ=1"], "unknown gain 'kQ'"),
    (["--strategy", "s4", "--gains", "kP1=1,kP2=1,kD1=1,kD2=1,kW=1001"], "kW must be in"),
    (["--gains", "kP=1,kD=1"], "not allowed with --strategy imposed"),
])
def test_cli_simulate_bad_control_input(args, needle):
    p = run_cli("simulate", "--duration", "5", *args)
    assert p.returncode == 2 and p.stdout == ""
    assert len(p.stderr.splitlines()) == 1 and needle in p.stderr and "Traceback" not in p.stderr


@pytest.mark.parametrize("bad", [["x"], [10 ** 400], [float("nan")], [2e7]])
def test_law_batch_names_a_bad_gain(bad):
    from stickslip.control.controllers import LawBatch
    from stickslip.validation import InputError
    with pytest.raises(InputError, match="kP1"):
        LawBatch(kP1=bad, kP2=[0.0], kD1=[0.0], kD2=[0.0], kW=[0.0])
