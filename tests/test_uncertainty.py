"""[uncertainty] tables: parsing, validation, seeded sampling, samples as Parameters."""
import math

import numpy as np
import pytest
from scipy import stats

from stickslip.models import uncertainty as U
from stickslip.models.parameters import Parameters
from stickslip.models.uncertainty import UncertaintyError

ISSUE_TABLE = {
    "bit_rock.b0": {"dist": "normal", "mean": 5671.0, "std": 500.0, "low": 1000.0},
    "string.damping_ratio": {"dist": "uniform", "low": 0.15, "high": 0.35},
    "string.natural_frequency": {"dist": "lognormal", "median": 0.85, "sigma": 0.1},
}


def study():
    return Parameters()


def test_issue_table_parses_in_order():
    u = U.from_dict(ISSUE_TABLE, study())
    assert u.names == list(ISSUE_TABLE)


def test_same_seed_same_samples_and_split_invariance():
    u = U.from_dict(ISSUE_TABLE, study())
    for method in U.SAMPLERS:
        a = u.sample(64, seed=7, method=method)
        assert np.array_equal(a, u.sample(64, seed=7, method=method))
        assert not np.array_equal(a, u.sample(64, seed=8, method=method))


@pytest.mark.parametrize("method", U.SAMPLERS)
def test_marginals_match_the_distributions(method):
    """Kolmogorov-Smirnov against each marginal's exact CDF (4096 samples: the KS
    statistic's 99.9 % critical value is 1.95 / sqrt(n) = 0.030)."""
    u = U.from_dict(ISSUE_TABLE, study())
    x = u.sample(4096, seed=3, method=method)
    cdfs = [stats.truncnorm((1000.0 - 5671.0) / 500.0, np.inf, loc=5671.0, scale=500.0).cdf,
            stats.uniform(0.15, 0.2).cdf, stats.lognorm(s=0.1, scale=0.85).cdf]
    for j, cdf in enumerate(cdfs):
        assert stats.kstest(x[:, j], cdf).statistic < 1.95 / math.sqrt(4096)


def test_truncation_is_respected():
    t = {"bit_rock.b0": {"dist": "normal", "mean": 5671.0, "std": 3000.0, "low": 4000.0,
                         "high": 7000.0}}
    x = U.from_dict(t, study()).sample(2000, seed=1)[:, 0]
    assert x.min() >= 4000.0 and x.max() <= 7000.0
    # the truncated normal's mean, in closed form
    a, b = (4000 - 5671) / 3000, (7000 - 5671) / 3000
    mean = stats.truncnorm(a, b, loc=5671, scale=3000).mean()
    assert abs(x.mean() - mean) < 4 * x.std() / math.sqrt(x.size)


def test_apply_lumped_modal_form():
    p = study()
    q = U.apply(p, ["string.natural_frequency", "string.damping_ratio", "bit_rock.b0"],
                [1.1, 0.3, 6000.0])
    assert q.string.natural_frequency == pytest.approx(1.1, rel=1e-14)
    assert q.string.damping_ratio == pytest.approx(0.3, rel=1e-14)
    assert q.string.inertia_bit == p.string.inertia_bit
    assert q.bit_rock.b0 == 6000.0 and q.bit_rock.b1 == p.bit_rock.b1
    # one modal parameter changed keeps the other
    r = U.apply(p, ["string.natural_frequency"], [1.1])
    assert r.string.damping_ratio == pytest.approx(p.string.damping_ratio, rel=1e-14)


def test_apply_geometry(tmp_path):
    p = Parameters.from_toml("examples/land_well_5km.toml")
    keys = U.parameter_keys(p)
    assert "string.section[1].od" in keys and "string.damping.modal_ratio" in keys
    od = p.string.sections[0].od
    q = U.apply(p, ["string.section[1].od", "string.damping.modal_ratio"], [od * 1.01, 0.07])
    assert q.string.sections[0].od == od * 1.01
    assert q.string.damping.value == (0.07,)
    assert q.string.sections[1:] == p.string.sections[1:]


@pytest.mark.parametrize("table, words", [
    ({"bit_rock.bx": {"dist": "uniform", "low": 1, "high": 2}}, "unknown parameter 'bit_rock.bx'"),
    ({"bit_rock.b0": {"dist": "normal", "mean": 5671.0, "std": 0.0, "low": 1.0}}, "std must be > 0"),
    ({"bit_rock.b0": {"dist": "lognormal", "median": 5671.0, "sigma": -1.0}}, "sigma must be > 0"),
    ({"bit_rock.b0": {"dist": "uniform", "low": 6000.0, "high": 7000.0}}, "exclude the nominal"),
    ({"bit_rock.b0": {"dist": "normal", "mean": 5671.0, "std": 500.0}}, "must be > 0"),
    ({"bit_rock.b0": {"dist": "gamma", "mean": 1.0}}, "dist must be one of"),
    ({"bit_rock.b0": {"dist": "normal", "mean": 5671.0}}, "needs std"),
    ({"bit_rock.b0": {"dist": "normal", "mean": 5671.0, "std": 1.0, "low": 1.0, "scale": 2}},
     "unknown key 'scale'"),
    ({"string.natural_frequency": {"dist": "uniform", "low": 0.5, "high": 1.0},
      "string.stiffness": {"dist": "uniform", "low": 200.0, "high": 300.0}}, "not both"),
    ({"bit_rock.b0": {"dist": "uniform", "low": "a", "high": 7000.0}}, "finite number"),
])
def test_bad_tables_one_line(table, words):
    with pytest.raises(UncertaintyError) as e:
        U.from_dict(table, study())
    assert words in str(e.value) and "\n" not in str(e.value)


def test_bad_sample_requests():
    u = U.from_dict(ISSUE_TABLE, study())
    with pytest.raises(ValueError, match="samples"):
        u.sample(0)
    with pytest.raises(ValueError, match="sampling method"):
        u.sample(4, method="halton")


def test_probability_and_clopper_pearson_against_binomtest():
    rng = np.random.default_rng(0)
    sss = rng.random((50, 3, 4))
    sss[:, 0, 0] = 0.0          # never: k = 0
    sss[:, 0, 1] = 1.0          # always: k = n
    sss[::7, 1, 1] = np.nan     # failed runs are not counted
    p, lo, hi = U.stick_slip_probability(sss, 0.3)
    for i in range(3):
        for j in range(4):
            col = sss[:, i, j]
            col = col[np.isfinite(col)]
            k = int((col >= 0.3).sum())
            ci = stats.binomtest(k, col.size).proportion_ci(0.95, method="exact")
            assert p[i, j] == k / col.size
            assert lo[i, j] == pytest.approx(ci.low, abs=1e-12)
            assert hi[i, j] == pytest.approx(ci.high, abs=1e-12)


def test_quantiles_skip_failed_runs():
    x = np.array([[0.1, np.nan], [0.2, np.nan], [0.3, 0.5]])
    mean, q = U.sss_quantiles(x)
    assert mean[0] == pytest.approx(0.2) and mean[1] == 0.5
    assert q[1, 0] == pytest.approx(0.2) and q[1, 1] == 0.5
