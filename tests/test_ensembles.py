"""The sampled-study batch: rows of many models on one grid, sample-major, identical to
running each model alone; the [uncertainty] table in a config file."""
import numpy as np
import pytest

from stickslip.sweeps import ensembles as En
from stickslip.models import uncertainty as U
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import run_batch
from stickslip.validation import ConfigError, InputError

RPM = np.array([40.0, 60.0, 120.0])
WOB = np.array([100.0, 120.0, 80.0])  # kN
TABLE = {"bit_rock.b0": {"dist": "normal", "mean": 5671.0, "std": 500.0, "low": 1000.0},
         "string.damping_ratio": {"dist": "uniform", "low": 0.15, "high": 0.35}}


def _models(n=4, seed=3):
    p = Parameters()
    return U.sample_parameters(U.from_dict(TABLE, p), p, n, seed=seed)


def test_sample_major_and_identical_to_each_model_alone():
    models = _models()
    batch = En.prepare_samples(RPM, WOB, models)
    out, status, m = En.run_samples(batch, chunk_size=5)  # chunks cut across samples
    sss = batch.grid(m["sss"])
    for s, model in enumerate(models):
        alone = run_batch(RPM, WOB, params=model).metrics["sss"]
        np.testing.assert_array_equal(sss[s], alone)
    # the samples really differ (stick-slip at 40 RPM changes with b0 and the damping)
    assert np.ptp(sss[:, 0]) > 1e-3


def test_same_seed_same_models_and_distinct_seeds_differ():
    a, b, c = _models(seed=3), _models(seed=3), _models(seed=4)
    assert [m.bit_rock.b0 for m in a] == [m.bit_rock.b0 for m in b]
    assert [m.bit_rock.b0 for m in a] != [m.bit_rock.b0 for m in c]


def test_refuses_no_models_and_non_parameters():
    with pytest.raises(InputError, match="at least one"):
        En.prepare_samples(RPM, WOB, [])
    with pytest.raises(InputError, match="Parameters"):
        En.prepare_samples(RPM, WOB, [object()])


def test_config_uncertainty_table_loads_and_bad_one_refused(tmp_path):
    good = tmp_path / "u.toml"
    good.write_text('[uncertainty]\n"bit_rock.b0" = { dist = "normal", mean = 5671.0, '
                    'std = 500.0, low = 1000.0 }\n')
    Parameters.from_toml(good)  # the section is allowed
    unc = U.from_toml(good)
    assert unc.names == ["bit_rock.b0"]
    assert U.from_toml(_plain(tmp_path)) is None
    bad = tmp_path / "bad.toml"
    bad.write_text('[uncertainty]\n"bit_rock.nope" = { dist = "uniform", low = 1, high = 2 }\n')
    with pytest.raises(ConfigError, match="unknown parameter 'bit_rock.nope'"):
        Parameters.from_toml(bad)


def _plain(tmp_path):
    p = tmp_path / "plain.toml"
    p.write_text("[bit_rock]\nb0 = 5671.0\n")
    return p
