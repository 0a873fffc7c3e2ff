"""The deferred settle test of long strings (engine.layout.LAZY_SETTLE_STATES, docs/choices.md
"The settle test of a long string"): run_batch prepares a long chain's cases without the
eigendecomposition, arms the test with kappa = 1, and runs again, with the true kappa, the
cases that came that close to their equilibrium (engine.run.run, Prepared.resolve). The
results must be those of cases prepared with the decomposition, bit for bit; a stick-slip
case must never pay for it."""
import math
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from stickslip.core.simulation import SimSettings, prepare, run_batch, run_cases
from stickslip.engine import kernel as K
from stickslip.engine import layout as L
from stickslip.engine import run as R

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_chain  # noqa: E402

# 60 RPM / 245 kN: stick-slip (unstable equilibrium); 200 RPM / 60 kN: stable, and from the
# steady state it comes within settle_tol (kappa 1) of its equilibrium in about 310 s
RPM, WOB = np.array([60.0, 200.0]), np.array([245.0, 60.0])


@pytest.fixture(scope="module")
def params():
    return bench_chain.params_100()


def _eager(params, settings, init):
    """The outputs and status of cases prepared with the eigendecomposition (no deferral)."""
    cases = prepare(RPM, WOB, params=params, settings=settings, init=init)
    out, status, _ = run_cases(cases, settings, workers=1)
    return out, status


def _same_out(a, b):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])  # bit for bit (NaN where both are NaN)


@pytest.fixture
def resolved(monkeypatch):
    """The cases each Prepared.resolve is asked to arm (the run's reruns)."""
    seen = []
    real = R.Prepared.resolve

    def spy(self, which):
        seen.append(list(np.asarray(which)))
        return real(self, which)

    monkeypatch.setattr(R.Prepared, "resolve", spy)
    return seen


@pytest.mark.parametrize("settle_tol", [1e-6, 1e-4])
def test_deferred_settle_tests_give_the_eager_results(params, settle_tol, resolved):
    s = SimSettings(duration=400.0, integrator="implicit", settle_tol=settle_tol)
    lazy = prepare(RPM, WOB, params=params, settings=s, init="steady", lazy_settle=True)
    (idx, prep), = lazy.groups
    assert prep.z0.shape[1] >= L.LAZY_SETTLE_STATES
    np.testing.assert_array_equal(prep.case["settle"], [K.SETTLE_PENDING] * 2)
    np.testing.assert_array_equal(prep.case["kappa"], [1.0, 1.0])
    out, status = _eager(params, s, "steady")
    assert resolved == []
    b = run_batch(RPM, WOB, params=params, settings=s, init="steady", workers=1)
    assert resolved == [[1]]  # the stable case exercises the rerun, the stick-slip one not
    np.testing.assert_array_equal(b.status, status)
    _same_out(b.out, out)
    assert "pending" not in b.status
    expected = "ok" if settle_tol == 1e-6 else "settled"
    assert b.metrics["status"][1] == expected


def test_on_an_executor_in_chunks_too(params):
    s = SimSettings(duration=400.0, integrator="implicit", settle_tol=1e-4)
    out, status = _eager(params, s, "steady")
    with ThreadPoolExecutor(2) as ex:
        b = run_batch(RPM, WOB, params=params, settings=s, init="steady", executor=ex,
                      chunk_size=1)
    np.testing.assert_array_equal(b.status, status)
    _same_out(b.out, out)


def test_a_stick_slip_run_skips_the_eigendecomposition(params, monkeypatch):
    calls = []
    real = L.tangent_spectrum
    monkeypatch.setattr(L, "tangent_spectrum",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    s = SimSettings(duration=60.0, integrator="implicit")
    b = run_batch(RPM[:1], WOB[:1], params=params, settings=s, workers=1)
    assert calls == []
    assert b.metrics["sss"][0] > 1.0  # stick-slip indeed
    out, status = _eager(params, s, "rest")
    assert calls  # the eager cases do decompose
    _same_out(b.out, {k: a[:1] for k, a in out.items()})
    np.testing.assert_array_equal(b.status, status[:1])


def test_the_lumped_string_is_never_deferred():
    from stickslip.models.parameters import Parameters
    p = Parameters()
    lazy = prepare([160.0], [100.0], params=p, lazy_settle=True).groups[0][1]
    eager = prepare([160.0], [100.0], params=p).groups[0][1]
    assert lazy.case["settle"][0] in (0, 1)
    for k in ("settle", "kappa"):
        np.testing.assert_array_equal(lazy.case[k], eager.case[k])


def test_a_pending_case_is_resolved_by_the_run_to_the_eager_numbers(params):
    """(Was: pending rows need a resolver. The engine's run now resolves a pending case
    itself: it leaves the run only armed, with the kappa of the eager preparation.)"""
    s = SimSettings(duration=400.0, integrator="implicit")
    lazy = prepare(RPM[1:], WOB[1:], params=params, settings=s, init="steady",
                   lazy_settle=True).groups[0][1]
    eager = prepare(RPM[1:], WOB[1:], params=params, settings=s, init="steady").groups[0][1]
    assert lazy.case["settle"][0] == K.SETTLE_PENDING and eager.case["settle"][0] == 1
    o, st, _ = R.run(lazy, (s.settle_tol, s.settle_hold, s.cycle_tol), workers=1)
    assert K.STATUS[st[0]] == "ok" and st[0] != K.ST_PENDING
    for k in ("settle", "kappa"):
        np.testing.assert_array_equal(lazy.case[k], eager.case[k])
    assert eager.case["kappa"][0] > 1.0
    oe, ste, _ = R.run(eager, (s.settle_tol, s.settle_hold, s.cycle_tol), workers=1)
    _same_out(o, oe)
    np.testing.assert_array_equal(st, ste)


def test_lazy_settle_must_be_a_bool():
    from stickslip.validation import InputError
    with pytest.raises(InputError, match="lazy_settle must be True or False"):
        prepare([60.0], [245.0], lazy_settle="yes")


@njit
def _settle_dev(z, zq, n, wn, wr, kappa, sc, rel):
    return K.settle_dev(z, zq, n, wn, wr, kappa, sc, rel)


@pytest.mark.parametrize("rel", [False, True])
def test_the_settle_deviation_is_the_scaled_norm_in_the_frozen_order(rel):
    """(Replaces the vectorised pretest's test: the kernel has no pretest any more, it
    computes kernel.settle_dev alone.) settle_dev is kappa |d| / w_ref, d the controller's
    states times their scales, the node speeds less w_ref, the angles' deviations times
    wn (relative to node 0's when ``rel``), summed bottom node first: the same float as
    that sum written out here, on a 101-node chain with 4 controller states; with ``rel``
    a rigid turn of the string is no deviation, without it node 0's angle counts."""
    rng = np.random.default_rng(3)
    n, ns = 101, 4
    m = 2 * n + ns
    wn, wr, kappa = 2.3, 6.28, 7.0
    zq = rng.standard_normal(m)
    zq[n:2 * n] = wr
    sc = rng.uniform(0.5, 2.0, ns)
    for _ in range(50):
        z = zq + rng.standard_normal(m) * 10.0 ** rng.uniform(-2, 2, m)  # mixed magnitudes
        s = 0.0
        for i in range(m - 1, 2 * n - 1, -1):
            s += ((z[i] - zq[i]) * sc[i - 2 * n]) ** 2
        for i in range(2 * n - 1, n - 1, -1):
            s += (z[i] - wr) ** 2
        for i in range(n - 1, 0 if rel else -1, -1):
            d = (z[i] - z[0] - (zq[i] - zq[0])) if rel else (z[i] - zq[i])
            s += (d * wn) ** 2
        dev = _settle_dev(z, zq, n, wn, wr, kappa, sc, rel)
        assert dev == kappa * math.sqrt(s) / wr
        turned = z.copy()
        turned[:n] += 0.37  # a rigid turn of the whole string
        moved = z.copy()
        moved[0] += 0.37    # node 0's angle alone
        if rel:
            assert _settle_dev(turned, zq, n, wn, wr, kappa, sc, rel) == \
                pytest.approx(dev, rel=1e-12)
        else:
            assert _settle_dev(moved, zq, n, wn, wr, kappa, sc, rel) != dev
