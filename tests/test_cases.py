"""The one builder of a batch's cases (core.simulation.prepare, over the engine's
stickslip.engine.run.prepare) and the one batch entry point (simulation.run_batch): every
path builds its cases there and runs through it; the lumped string's records are the n = 2
chain's; the cutoff and the chunked runs of a map change nothing but what they are for."""
import numpy as np
import pytest

from closed_forms import lumped_jacobian, two_dof_equilibrium
from stickslip.core import simulation
from stickslip.core.simulation import Cutoff
from stickslip.control.controllers import get_strategy
from stickslip.engine import choice
from stickslip.engine import run as R
from stickslip.sweeps.maps import run_map
from stickslip.models.systems import RPM
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, prepare, run_batch, simulate_batch
from stickslip.models.strings import Chain
from stickslip.sweeps.tuning import CostFunction

SHORT = SimSettings(duration=30.0)
S3 = get_strategy("s3")
LAW = S3.law({"kP": 100.0, "kD": 500.0, "kW": 2.0})  # stick-slip at 60 RPM / 200 kN


@pytest.fixture
def calls(monkeypatch):
    """How often the builder (simulation.prepare) and the entry point (run_batch) are
    called, and the engine's builder (engine.run.prepare) outside the one builder and the
    engine's run (engine.run.run) outside the entry point."""
    n = {"prepare": 0, "run_batch": 0, "engine_prepare": 0, "engine_prepare_outside": 0,
         "engine": 0, "engine_outside": 0}
    build, batch, engine_prepare, engine = (simulation.prepare, simulation.run_batch,
                                            choice.prepare, R.run)
    inside = {"prepare": False, "batch": False}

    def prepare_spy(*a, **kw):
        n["prepare"] += 1
        outer, inside["prepare"] = inside["prepare"], True
        try:
            return build(*a, **kw)
        finally:
            inside["prepare"] = outer

    def batch_spy(*a, **kw):
        n["run_batch"] += 1
        inside["batch"] = True
        try:
            return batch(*a, **kw)
        finally:
            inside["batch"] = False

    def engine_prepare_spy(*a, **kw):
        n["engine_prepare"] += 1
        n["engine_prepare_outside"] += not inside["prepare"]
        return engine_prepare(*a, **kw)

    def engine_spy(*a, **kw):
        n["engine"] += 1
        n["engine_outside"] += not inside["batch"]
        return engine(*a, **kw)

    import stickslip.sweeps.maps as maps
    import stickslip.sweeps.tuning as tuning
    monkeypatch.setattr(simulation, "prepare", prepare_spy)
    monkeypatch.setattr(maps, "prepare", prepare_spy)
    monkeypatch.setattr(simulation, "run_batch", batch_spy)
    monkeypatch.setattr(maps, "run_batch", batch_spy)
    monkeypatch.setattr(tuning, "run_batch", batch_spy)
    monkeypatch.setattr(choice, "prepare", engine_prepare_spy)  # prepare_group's builder
    monkeypatch.setattr(R, "run", engine_spy)
    return n


@pytest.mark.parametrize("path", ["simulate_batch", "map", "tuning"])
def test_every_path_builds_its_rows_in_cases_and_runs_through_run_batch(path, calls):
    if path == "simulate_batch":
        simulate_batch([60.0, 90.0], [200.0, 150.0], control=LAW, settings=SHORT, record=True)
    elif path == "map":
        run_map("s3", rpm=[60.0, 90.0], wob=[150.0, 200.0], gains=dict(kP=100.0, kD=500.0, kW=2.0),
                settings=SHORT)
    else:
        cost = CostFunction(S3, [60.0], [200.0], params=Parameters(), settings=SHORT, init="rest")
        cost(np.array([0, 0]), np.array([[0.1, 0.2, 0.3], [0.5, 0.5, 0.5]]),
             cutoff=np.array([0.5, np.inf]))
    assert calls["prepare"] >= 1 and calls["run_batch"] >= 1 and calls["engine"] >= 1
    assert calls["engine_prepare"] >= 1 and calls["engine_prepare_outside"] == 0
    assert calls["engine_outside"] == 0


def test_the_lumped_string_rows_are_the_n2_chain():
    """The lumped string's record holds the n = 2 chain's numbers (Chain.from_lumped: node
    0 the top drive, node 1 the bit, one element, no absolute damping), its state is the
    chain's (th0, thb, w0, wb), and its equilibrium and Jacobian are the two-inertia
    model's closed forms (tests/closed_forms.py)."""
    p = Parameters()
    w, W = np.array([60.0, 120.0]) * RPM, np.array([200.0, 100.0])
    cases = prepare([60.0, 120.0], [200.0, 100.0], control=LAW, init="steady", settings=SHORT)
    assert len(cases.groups) == 1
    idx, prep = cases.groups[0]
    np.testing.assert_array_equal(idx, [0, 1])
    assert prep.system.string.name == "lumped" and prep.system.nodes == 2
    assert prep.system.layout() == {"angles": (0, 2), "speeds": (2, 4), "top": (4, 4),
                                    "estimator": (4, 4), "m": 4}
    chain = Chain.from_lumped(p.string)
    np.testing.assert_array_equal(chain.absolute_damping, [0.0, 0.0])
    s = prep.lin.records["string"]
    np.testing.assert_array_equal(s.inv_top, np.full(2, 1.0 / chain.inertia[0]))
    np.testing.assert_array_equal(s.inv_bit, np.full(2, 1.0 / chain.inertia[1]))
    np.testing.assert_array_equal(s.k, np.full(2, chain.stiffness[0]))
    np.testing.assert_array_equal(s.c, np.full(2, chain.damping[0]))
    assert prep.z0.shape == (2, 4)
    zeq = two_dof_equilibrium(p, LAW, w, W)
    # Newton's method on the compiled rates: measured max relative error 2.0e-16
    np.testing.assert_allclose(prep.zeq, zeq, rtol=1e-14, atol=0)
    np.testing.assert_array_equal(prep.z0[:, :3], prep.zeq[:, :3])
    np.testing.assert_array_equal(prep.z0[:, 3], prep.zeq[:, 3] * 1.05)
    J = prep.lin.reduced(prep.lin.jacobian(prep.lin.guess()))
    Jc = lumped_jacobian(p, LAW, w, W)
    # central differences of the tangent loop (affine, FD_STEP 1e-5): measured max relative
    # error per entry 5.9e-11, the zero entries exact
    np.testing.assert_allclose(J, Jc, rtol=2e-10, atol=0)
    for k in ("cut", "rec_every"):
        np.testing.assert_array_equal(prep.case[k], [0, 0])


def test_set_cutoff_writes_the_cutoff_fields_only_where_finite():
    cases = prepare([60.0] * 3, [200.0] * 3, control=LAW, settings=SHORT)
    before = {k: a.copy() for k, a in cases.groups[0][1].case.items()}
    cut = cases.with_cutoff(Cutoff(np.array([0.3, np.inf, 2.0]), 1.0))
    case = cut.groups[0][1].case
    np.testing.assert_array_equal(case["cut"], [1, 0, 1])
    np.testing.assert_array_equal(case["jcut"], [0.3, 0.0, 2.0])
    np.testing.assert_array_equal(case["jbit"], [1.0, 1.0, 1.0])
    assert case.keys() == before.keys()
    for k in set(before) - {"cut", "jcut", "jbit"}:
        np.testing.assert_array_equal(case[k], before[k])
    for k, a in cases.groups[0][1].case.items():  # the original cases are left as they were
        np.testing.assert_array_equal(a, before[k])
    assert cases.with_cutoff(None) is cases


def test_run_batch_cutoff_stops_a_case_above_it_and_leaves_one_without_it_unchanged():
    """A stick-slip case: a cutoff below its cost stops it 'exceeded' early; an infinite
    cutoff gives the run without a cutoff exactly."""
    free = run_batch([60.0], [200.0], control=LAW, settings=SHORT)
    j = free.metrics["rms_top_error"][0] + free.metrics["bit_range"][0]
    assert free.metrics["sss"][0] > 0.5  # stick-slip
    cut = run_batch([60.0, 60.0], [200.0, 200.0], controls=[LAW, LAW], settings=SHORT,
                    cutoff=Cutoff(np.array([0.5 * j, np.inf]), 1.0))
    assert list(cut.metrics["status"]) == ["exceeded", free.metrics["status"][0]]
    assert cut.out["t_stop"][0] < SHORT.duration
    assert cut.out.keys() == free.out.keys()
    for k in free.out:
        np.testing.assert_array_equal(cut.out[k][1], free.out[k][0])


def test_run_batch_in_chunks_of_a_subset_equals_the_whole_batch():
    """A map's resumed run: the unfinished points in chunks give each point's outputs of
    the whole batch, and every chunk's metrics reach ``on_chunk``."""
    rpm, wob = np.repeat([50.0, 90.0, 130.0], 3), np.tile([120.0, 200.0, 280.0], 3)
    whole = run_batch(rpm, wob, settings=SHORT, init="steady")
    seen = []
    part = run_batch(rpm, wob, settings=SHORT, init="steady", todo=[8, 1, 4, 5, 0],
                     chunk_size=2, on_chunk=lambda idx, m: seen.append((list(idx), m["sss"])))
    assert [s[0] for s in seen] == [[8, 1], [4, 5], [0]]
    for idx, sss in seen:
        np.testing.assert_array_equal(sss, whole.metrics["sss"][idx])
    done = [8, 1, 4, 5, 0]
    for k in whole.out:
        np.testing.assert_array_equal(part.out[k][done], whole.out[k][done])
        assert np.isnan(part.out[k][[2, 3, 6, 7]]).all()
    np.testing.assert_array_equal(part.status[done], whole.status[done])
    assert list(part.status[[2, 3, 6, 7]]) == [""] * 4 and part.metrics is None
