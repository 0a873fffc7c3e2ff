"""The deferred settle test of long strings (cases.LAZY_SETTLE_STATES, docs/choices.md
"The settle test of a long string"): run_batch builds a long chain's rows without the
eigendecomposition, arms the test with kappa = 1, and runs again, with the true kappa, the
cases that came that close to their equilibrium. The results must be those of rows built
with the decomposition, bit for bit; a stick-slip case must never pay for it."""
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from stickslip.core import cases, engine as E
from stickslip.core.simulation import SimSettings, prepare, run_batch, run_rows

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_chain  # noqa: E402

# 60 RPM / 245 kN: stick-slip (unstable equilibrium); 200 RPM / 60 kN: stable, and from the
# steady state it comes within settle_tol (kappa 1) of its equilibrium in about 310 s
RPM, WOB = np.array([60.0, 200.0]), np.array([245.0, 60.0])


@pytest.fixture(scope="module")
def params():
    return bench_chain.params_100()


def _eager(params, settings, init):
    fp, ip, z0 = prepare(RPM, WOB, params=params, settings=settings, init=init)
    out, status, _ = E.run_arrays(fp, ip, z0, settle_tol=settings.settle_tol,
                                  settle_hold=settings.settle_hold,
                                  cycle_tol=settings.cycle_tol, workers=1)
    return out, status


@pytest.mark.parametrize("settle_tol", [1e-6, 1e-4])
def test_deferred_settle_tests_give_the_eager_results(params, settle_tol):
    s = SimSettings(duration=400.0, integrator="implicit", settle_tol=settle_tol)
    fl, il, z0 = prepare(RPM, WOB, params=params, settings=s, init="steady", lazy_settle=True)
    assert list(il[:, E.I_SETTLE]) == [E.SETTLE_PENDING] * 2
    _, st_lazy, _ = E.run_arrays(fl, il, z0, settle_tol=settle_tol, workers=1)
    assert st_lazy[1] == E.ST_PENDING  # the stable case exercises the rerun
    out, status = _eager(params, s, "steady")
    b = run_batch(RPM, WOB, params=params, settings=s, init="steady", workers=1)
    np.testing.assert_array_equal(b.status, status)
    np.testing.assert_array_equal(b.out, out)
    assert E.ST_PENDING not in b.status
    expected = "ok" if settle_tol == 1e-6 else "settled"
    assert b.metrics["status"][1] == expected


def test_on_an_executor_in_chunks_too(params):
    s = SimSettings(duration=400.0, integrator="implicit", settle_tol=1e-4)
    out, status = _eager(params, s, "steady")
    with ThreadPoolExecutor(2) as ex:
        b = run_batch(RPM, WOB, params=params, settings=s, init="steady", executor=ex,
                      chunk_size=1)
    np.testing.assert_array_equal(b.status, status)
    np.testing.assert_array_equal(b.out, out)


def test_a_stick_slip_run_skips_the_eigendecomposition(params, monkeypatch):
    calls = []
    real = cases.settle_spectrum
    monkeypatch.setattr(cases, "settle_spectrum",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    s = SimSettings(duration=60.0, integrator="implicit")
    b = run_batch(RPM[:1], WOB[:1], params=params, settings=s, workers=1)
    assert calls == []
    assert b.metrics["sss"][0] > 1.0  # stick-slip indeed
    out, status = _eager(params, s, "rest")
    assert calls  # the eager rows do decompose
    np.testing.assert_array_equal(b.out, out[:1])


def test_the_lumped_string_is_never_deferred():
    from stickslip.models.parameters import Parameters
    fp, ip, _ = prepare([160.0], [100.0], params=Parameters(), lazy_settle=True)
    assert ip[0, E.I_SETTLE] in (0, 1)


def test_pending_rows_need_a_resolver(params):
    s = SimSettings(duration=400.0, integrator="implicit")
    fp, ip, z0 = prepare(RPM[1:], WOB[1:], params=params, settings=s, init="steady",
                         lazy_settle=True)
    with pytest.raises(RuntimeError, match="resolve"):
        run_rows(fp, ip, z0, s, workers=1)


def test_lazy_settle_must_be_a_bool():
    from stickslip.validation import InputError
    with pytest.raises(InputError, match="lazy_settle must be True or False"):
        prepare([60.0], [245.0], lazy_settle="yes")


@pytest.mark.parametrize("rel", [False, True])
def test_the_vectorised_pretest_skips_only_settle_tests_that_fail(rel):
    """engine._chain_settle_far (the same sum of squares reassociated, so that it vectorises)
    says "far" only where the ordered engine._chain_settle_dev is above the tolerance, and
    says it wherever that is above it by more than the 1e-9 margin: deviations from 1e-3 to
    1e3 times the tolerance, and at the tolerance within ±1e-12 and ±1e-7 relative, on a
    101-node chain with 4 controller states."""
    rng = np.random.default_rng(3)
    n, ns = 101, 4
    m = 2 * n + ns
    wn, wr, kappa, tol = 2.3, 6.28, 7.0, 1e-6
    zq = rng.standard_normal(m)
    zq[n:2 * n] = wr
    sc = rng.uniform(0.5, 2.0, ns)
    near = [1 - 1e-7, 1 - 1e-12, 1 + 1e-12, 1 + 1e-7]
    factors = np.concatenate([10.0 ** rng.uniform(-3, 3, 200), np.repeat(near, 25)])
    far_seen = near_seen = 0
    for f in factors:
        d = rng.standard_normal(m) * 10.0 ** rng.uniform(-2, 2, m)  # mixed magnitudes
        unit = E._chain_settle_dev(zq + d, zq, n, wn, wr, kappa, sc, rel)
        z = zq + d * (f * tol / unit)
        dev = E._chain_settle_dev(z, zq, n, wn, wr, kappa, sc, rel)
        far = E._chain_settle_far(z, zq, n, wn, wr, kappa, sc, rel, tol)
        if far:
            assert dev > tol
            far_seen += 1
        if dev > tol * (1 + 1e-8):
            assert far, (f, dev / tol)
        near_seen += dev <= tol
    assert far_seen > 100 and near_seen > 100
