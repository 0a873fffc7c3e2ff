"""The one builder of a case's record (stickslip.core.cases) and the one batch entry point
(simulation.run_batch): every path builds its rows there and runs through it; the lumped
string's rows are the n = 2 chain's; the cutoff and the chunked runs of a map change
nothing but what they are for."""
import numpy as np
import pytest

from stickslip.core import cases
from stickslip.core import engine as E
from stickslip.core import simulation
from stickslip.core.cases import Cutoff
from stickslip.control.controllers import get_strategy
from stickslip.sweeps.maps import run_map
from stickslip.models.systems import RPM, chain_equilibrium
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, prepare, run_batch, simulate_batch
from stickslip.models.strings import Chain
from stickslip.sweeps.tuning import CostFunction

SHORT = SimSettings(duration=30.0)
S3 = get_strategy("s3")
LAW = S3.law({"kP": 100.0, "kD": 500.0, "kW": 2.0})  # stick-slip at 60 RPM / 200 kN


@pytest.fixture
def calls(monkeypatch):
    """How often the builder and the entry point are called (and the engine outside it)."""
    n = {"rows": 0, "run_batch": 0, "engine": 0, "engine_outside": 0}
    rows, batch, engine = cases.rows, simulation.run_batch, E.run_arrays
    inside = [False]

    def rows_spy(*a, **kw):
        n["rows"] += 1
        return rows(*a, **kw)

    def batch_spy(*a, **kw):
        n["run_batch"] += 1
        inside[0] = True
        try:
            return batch(*a, **kw)
        finally:
            inside[0] = False

    def engine_spy(*a, **kw):
        n["engine"] += 1
        n["engine_outside"] += not inside[0]
        return engine(*a, **kw)

    monkeypatch.setattr(cases, "rows", rows_spy)
    monkeypatch.setattr(simulation, "run_batch", batch_spy)
    monkeypatch.setattr(E, "run_arrays", engine_spy)
    import stickslip.sweeps.maps as maps
    import stickslip.sweeps.tuning as tuning
    monkeypatch.setattr(maps, "run_batch", batch_spy)
    monkeypatch.setattr(tuning, "run_batch", batch_spy)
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
    assert calls["rows"] >= 1 and calls["run_batch"] >= 1 and calls["engine"] >= 1
    assert calls["engine_outside"] == 0


def test_the_lumped_string_rows_are_the_n2_chain():
    p = Parameters()
    fp, ip, z0 = prepare([60.0, 120.0], [200.0, 100.0], control=LAW, init="steady",
                         settings=SHORT)
    chain = Chain.from_lumped(p.string)
    cols = E.chain_columns(2)
    assert fp.shape == (2, E.NF + E.chain_width(2)) and z0.shape == (2, 4)
    np.testing.assert_array_equal(fp[:, cols["inv_inertia"]], np.tile(1.0 / chain.inertia, (2, 1)))
    np.testing.assert_array_equal(fp[:, cols["k"]], np.tile(chain.stiffness, (2, 1)))
    np.testing.assert_array_equal(fp[:, cols["c"]], np.tile(chain.damping, (2, 1)))
    np.testing.assert_array_equal(fp[:, cols["ca"]], np.zeros((2, 2)))
    zeq = chain_equilibrium(chain, p, LAW, np.array([60.0, 120.0]) * RPM, np.array([200.0, 100.0]))
    np.testing.assert_array_equal(fp[:, cols["zeq"]], zeq)
    np.testing.assert_array_equal(z0[:, :3], zeq[:, :3])
    np.testing.assert_array_equal(z0[:, 3], zeq[:, 3] * 1.05)
    assert (ip[:, E.I_CUT] == 0).all() and (ip[:, E.I_REC] == 0).all()


def test_set_cutoff_writes_the_cutoff_fields_only_where_finite():
    fp, ip, _ = prepare([60.0] * 3, [200.0] * 3, control=LAW, settings=SHORT)
    before = fp.copy()
    cases.set_cutoff(fp, ip, Cutoff(np.array([0.3, np.inf, 2.0]), 1.0))
    np.testing.assert_array_equal(ip[:, E.I_CUT], [1, 0, 1])
    np.testing.assert_array_equal(fp[:, E.F_JCUT], [0.3, 0.0, 2.0])
    np.testing.assert_array_equal(fp[:, E.F_JBIT], [1.0, 1.0, 1.0])
    others = np.setdiff1d(np.arange(fp.shape[1]), [E.F_JCUT, E.F_JBIT])
    np.testing.assert_array_equal(fp[:, others], before[:, others])


def test_run_batch_cutoff_stops_a_case_above_it_and_leaves_one_without_it_unchanged():
    """A stick-slip case: a cutoff below its cost stops it 'exceeded' early; an infinite
    cutoff gives the run without a cutoff exactly."""
    free = run_batch([60.0], [200.0], control=LAW, settings=SHORT)
    j = free.metrics["rms_top_error"][0] + free.metrics["bit_range"][0]
    assert free.metrics["sss"][0] > 0.5  # stick-slip
    cut = run_batch([60.0, 60.0], [200.0, 200.0], controls=[LAW, LAW], settings=SHORT,
                    cutoff=Cutoff(np.array([0.5 * j, np.inf]), 1.0))
    assert list(cut.metrics["status"]) == ["exceeded", free.metrics["status"][0]]
    assert cut.out[0, E.O_TSTOP] < SHORT.duration
    np.testing.assert_array_equal(cut.out[1], free.out[0])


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
    np.testing.assert_array_equal(part.out[done], whole.out[done])
    assert np.isnan(part.out[[2, 3, 6, 7]]).all() and part.metrics is None
