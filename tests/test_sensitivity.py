"""Sobol' sensitivity of SSS (stickslip.sweeps.sensitivity, `stickslip sensitivity`): the unit cube ->
ppf -> SALib chain against the Ishigami function's closed-form indices, the indices of SSS
at a stick-slip point of the study, seeding, the JSON round trip and bad input."""
import json
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from stickslip.sweeps import sensitivity as S
from stickslip.models import uncertainty as U
from stickslip.cli import main
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import run_batch
from stickslip.models.uncertainty import Distribution, Uncertainty
from stickslip.validation import InputError

P = Parameters()
IB = P.string.inertia_bit
TABLE = {"bit_rock.b0": {"dist": "normal", "mean": 5671.0, "std": 500.0, "low": 1000.0},
         "string.damping_ratio": {"dist": "uniform", "low": 0.15, "high": 0.35}}
UNC = U.from_dict(TABLE, P)


def _ishigami_indices(a=7.0, b=0.1):
    """Closed-form S1, ST of sin x1 + a sin^2 x2 + b x3^4 sin x1, x_i ~ U(-pi, pi)."""
    pi4, pi8 = math.pi ** 4, math.pi ** 8
    var = a * a / 8 + b * pi4 / 5 + b * b * pi8 / 18 + 0.5
    v1, v2, v13 = 0.5 * (1 + b * pi4 / 5) ** 2, a * a / 8, 8 * b * b * pi8 / 225
    return (np.array([v1, v2, 0.0]) / var, np.array([v1 + v13, v2, v13]) / var)


def test_ishigami_through_ppf_and_salib_matches_closed_form():
    s1_true, st_true = _ishigami_indices()
    np.testing.assert_allclose(s1_true, [0.3139, 0.4424, 0.0], atol=1e-4)   # the literature's
    np.testing.assert_allclose(st_true, [0.5576, 0.4424, 0.2437], atol=1e-4)
    d = Distribution("uniform", -math.pi, math.pi, -math.pi, math.pi)
    unc = Uncertainty(tuple((f"x{i}", d) for i in (1, 2, 3)))
    x = S.design(unc, 4096, seed=0)
    assert x.shape == (4096 * 5, 3) and x.min() >= -math.pi and x.max() <= math.pi
    y = np.sin(x[:, 0]) + 7.0 * np.sin(x[:, 1]) ** 2 + 0.1 * x[:, 2] ** 4 * np.sin(x[:, 0])
    si = S.analyze(unc.names, y, seed=0)
    # measured at N = 4096, seed 0: |S1 error| <= 0.0022, |ST error| <= 0.0005
    np.testing.assert_allclose(si["S1"], s1_true, atol=0.008)
    np.testing.assert_allclose(si["ST"], st_true, atol=0.002)
    # and the bootstrap intervals (half-widths 0.012-0.038 here) hold the true values
    assert np.all(np.abs(si["S1"] - s1_true) <= si["S1_conf"])
    assert np.all(np.abs(si["ST"] - st_true) <= si["ST_conf"])


def test_design_maps_salib_unit_cube_through_each_ppf():
    u = S.saltelli_unit(2, 8, seed=5)
    x = S.design(UNC, 8, seed=5)
    for j, (_, dist) in enumerate(UNC.parameters):
        np.testing.assert_array_equal(x[:, j], dist.ppf(u[:, j]))
    assert S.model_runs(8, 2) == 8 * 4 == x.shape[0]


def _three(spread):
    table = dict(TABLE)
    table["string.inertia_bit"] = {"dist": "uniform", "low": IB * (1 - spread),
                                   "high": IB * (1 + spread)}
    return U.from_dict(table, P)


@pytest.mark.slow
def test_indices_of_sss_at_a_stick_slip_point():
    """60 RPM, 100 kN, imposed speed: half the models stick-slip (SSS mean 0.61, std 0.54)."""
    r = S.run_sensitivity(None, 60.0, 100.0, uncertainty=_three(1e-9), samples=64, seed=0,
                          progress=False)
    assert r.status[0, 0] == "ok" and r.reason[0, 0] is None
    assert r.runs_per_point == 64 * 5
    s1, st, c1, ct = r.S1[0, 0], r.ST[0, 0], r.S1_conf[0, 0], r.ST_conf[0, 0]
    assert r.sss_std[0, 0] > 0.3  # stick-slip and settled runs both: a point worth analysing
    # every index's interval reaches into [0, 1]; the first-order ones add up to <= 1
    assert np.all(s1 - c1 <= 1) and np.all(s1 + c1 >= 0)
    assert np.all(st - ct <= 1) and np.all(st + ct >= 0)
    assert s1.sum() <= 1 + np.sqrt(np.sum(c1 ** 2))
    # the damping ratio decides, ahead of b0 beyond both intervals (S1 0.83 vs 0.18)
    assert st[1] - ct[1] > st[0] + ct[0]
    # a parameter spread over 1e-9 of itself explains nothing (measured: S1 5.1e-12,
    # ST 1.3e-19) ...
    assert abs(s1[2]) < 2.5e-11 and 0 <= st[2] < 6e-19
    # ... while the same parameter spread over +-20 % does (ST 0.31 +- 0.17)
    wide = S.run_sensitivity(None, 60.0, 100.0, uncertainty=_three(0.2), samples=64, seed=0,
                             progress=False)
    assert wide.ST[0, 0, 2] - wide.ST_conf[0, 0, 2] > 0.1


def test_grid_indexing_and_a_settled_point_reported_not_crashed():
    r = S.run_sensitivity(None, [60.0, 160.0], [100.0, 300.0], uncertainty=UNC, samples=16,
                          seed=2, progress=False)
    assert r.S1.shape == (2, 2, 2)
    # 160 RPM, 100 kN: every model settles; no indices, a reason
    assert r.status[0, 1] == "no_variance" and "settled" in r.reason[0, 1]
    assert np.all(np.isnan(r.S1[0, 1])) and np.all(np.isnan(r.ST_conf[0, 1]))
    assert r.sss_mean[0, 1] < 1e-4
    # [i][j] is wob[i], rpm[j]: the point (300 kN, 60 RPM) alone gives the same numbers
    alone = S.run_sensitivity(None, 60.0, 300.0, uncertainty=UNC, samples=16, seed=2,
                              progress=False)
    assert alone.status[0, 0] == r.status[1, 0] == "ok"
    np.testing.assert_array_equal(alone.S1[0, 0], r.S1[1, 0])
    np.testing.assert_array_equal(alone.ST_conf[0, 0], r.ST_conf[1, 0])


def test_sss_mean_is_that_of_the_design_models_run_directly():
    r = S.run_sensitivity(None, 60.0, 100.0, uncertainty=UNC, samples=4, seed=1,
                          progress=False)
    models = [U.apply(P, UNC.names, row) for row in S.design(UNC, 4, 1)]
    sss = [run_batch([60.0], [100.0], params=m).metrics["sss"][0] for m in models]
    assert r.sss_mean[0, 0] == pytest.approx(np.mean(sss), rel=1e-12)
    assert r.sss_std[0, 0] == pytest.approx(np.std(sss), rel=1e-12)


def test_failed_runs_refuse_the_point_and_constant_sss_is_no_variance():
    names = ["a", "b"]
    sss = np.linspace(0.1, 1.0, 16)
    sss[3] = np.nan
    got = S._point(names, sss, np.array(["ok"] * 16), 0)
    assert got[4] == "failed" and "1 of 16 runs failed" in got[5]
    assert np.all(np.isnan(got[0]))
    got = S._point(names, np.full(16, 0.7), np.array(["periodic"] * 16), 0)
    assert got[4] == "no_variance" and "the same" in got[5]


def test_same_seed_same_indices_for_any_workers_or_executor():
    kw = dict(uncertainty=UNC, samples=16, seed=0, progress=False)  # 0: SALib's bootstrap ignores a zero seed
    one = S.run_sensitivity(None, 60.0, 100.0, workers=1, chunk_size=13, **kw)
    two = S.run_sensitivity(None, 60.0, 100.0, workers=2, **kw)
    with ThreadPoolExecutor(2) as ex:
        ext = S.run_sensitivity(None, 60.0, 100.0, executor=ex, **kw)
    assert one.to_dict() == two.to_dict() == ext.to_dict()
    other = S.run_sensitivity(None, 60.0, 100.0, workers=1, **{**kw, "seed": 1})
    assert not np.array_equal(other.S1, one.S1)


def test_json_round_trip_with_a_point_not_analysed(tmp_path):
    r = S.run_sensitivity(None, [60.0, 160.0], 100.0, uncertainty=UNC, samples=8, seed=0,
                          progress=False)
    path = tmp_path / "s.json"
    r.save(path)
    doc = json.loads(path.read_text())  # strict JSON: NaN written as null
    assert doc["S1"][0][1] == [None, None] and doc["status"][0][1] == "no_variance"
    assert all(x is not None for x in doc["S1"][0][0])  # indices at 60 RPM (N = 8: imprecise)
    back = S.SensitivityResult.load(path)
    assert back.to_dict() == r.to_dict()
    np.testing.assert_array_equal(back.S1, r.S1)
    bad = tmp_path / "bad.json"
    bad.write_text('{"rpm": [1]}')
    with pytest.raises(InputError, match="not a sensitivity result"):
        S.SensitivityResult.load(bad)
    with pytest.raises(InputError, match="does not exist"):
        S.SensitivityResult.load(tmp_path / "none.json")


def test_api_bad_input():
    kw = dict(uncertainty=UNC, progress=False)
    for samples, msg in ((0, ">= 2"), (1, ">= 2"), (100, "power of two"), (2.0, "integer")):
        with pytest.raises(InputError, match=msg):
            S.run_sensitivity(None, 60.0, 100.0, samples=samples, **kw)
    with pytest.raises(InputError, match="at least 2 uncertain parameters"):
        S.run_sensitivity(None, 60.0, 100.0, uncertainty=U.from_dict(
            {"bit_rock.b0": TABLE["bit_rock.b0"]}, P), samples=8)
    with pytest.raises(InputError, match="Uncertainty"):
        S.run_sensitivity(None, 60.0, 100.0, uncertainty=TABLE, samples=8)
    with pytest.raises(InputError, match="seed"):
        S.run_sensitivity(None, 60.0, 100.0, samples=8, seed=-1, **kw)
    with pytest.raises(InputError, match="rpm"):
        S.run_sensitivity(None, -60.0, 100.0, samples=8, **kw)
    with pytest.raises(InputError, match="needs gains"):
        S.run_sensitivity("s1", 60.0, 100.0, samples=8, **kw)


def _config(tmp_path, table=TABLE):
    lines = ["[uncertainty]"]
    for k, spec in table.items():
        inner = ", ".join(f'{a} = {json.dumps(x)}' for a, x in spec.items())
        lines.append(f'"{k}" = {{ {inner} }}')
    p = tmp_path / "u.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_cli_json_and_outputs(tmp_path, capsys):
    cfg = _config(tmp_path)
    out, png = tmp_path / "s.json", tmp_path / "s.png"
    assert main(["sensitivity", "--rpm", "60", "--wob", "100,300", "--samples", "8",
                 "--config", str(cfg), "--json", "--out", str(out), "--plot", str(png)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["wob"] == [100.0, 300.0] and doc["rpm"] == [60.0]
    assert np.shape(doc["S1"]) == (2, 1, 2) and doc["runs_per_point"] == 32
    api = S.run_sensitivity(None, 60.0, [100.0, 300.0], uncertainty=UNC, samples=8, seed=0,
                            progress=False)
    assert doc["S1"] == api.to_dict()["S1"]
    assert json.loads(out.read_text()) == doc
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["sensitivity", "--rpm", "60", "--wob", "100", "--samples", "4",
                 "--config", str(cfg)]) == 0
    text = capsys.readouterr().out
    assert "string.damping_ratio" in text and "S1" in text


@pytest.mark.parametrize("args, msg", [
    (["--samples", "0"], "--samples must be an integer >= 2"),
    (["--samples", "48"], "--samples must be a power of two"),
    (["--rpm", "0"], "--rpm must be > 0"),
    (["--wob", "a,b"], "--wob must be numbers"),
    (["--strategy", "s1"], "needs --gains"),
    (["--strategy", "nope"], "--strategy must be one of"),
    (["--seed", "-1"], "--seed must be"),
    (["--plot", "x.txt"], "--plot"),
    (["--rpm", "40:160:7", "--wob", "100:300:6", "--plot", "big.png"],
     "--plot draws a panel per point, at most 36; the grid has 42"),
])
def test_cli_bad_input_one_line_exit_2(tmp_path, capsys, args, msg):
    cfg = _config(tmp_path)
    base = {"--rpm": "60", "--wob": "100", "--config": str(cfg)}
    for k, x in zip(args[::2], args[1::2]):
        base[k] = x
    argv = ["sensitivity"] + [t for kv in base.items() for t in kv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1


def test_cli_config_errors_exit_2(tmp_path, capsys):
    plain = tmp_path / "plain.toml"
    plain.write_text("[bit_rock]\nb0 = 5671.0\n")
    one = _config(tmp_path, {"bit_rock.b0": TABLE["bit_rock.b0"]})
    unknown = tmp_path / "unknown.toml"
    unknown.write_text('[uncertainty]\n"bit_rock.nope" = { dist = "uniform", low = 1, high = 2 }\n')
    spread = tmp_path / "spread.toml"
    spread.write_text('[uncertainty]\n"bit_rock.b0" = { dist = "normal", mean = 5671.0, '
                      'std = 0.0, low = 1000.0 }\n"string.damping_ratio" = { dist = "uniform", '
                      'low = 0.15, high = 0.35 }\n')
    cases = [([], "--config FILE is required"),
             (["--config", str(plain)], "has no [uncertainty] table"),
             (["--config", str(one)], "at least 2 uncertain parameters"),
             (["--config", str(unknown)], "unknown parameter 'bit_rock.nope'"),
             (["--config", str(spread)], "std must be > 0"),
             (["--config", str(tmp_path / "missing.toml")], "file not found")]
    for extra, msg in cases:
        assert main(["sensitivity", "--rpm", "60", "--wob", "100", *extra]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1, err


def test_cli_help_states_the_default_sample_count():
    from stickslip.cli import build_parser
    sub = build_parser()._subparsers._group_actions[0].choices["sensitivity"]
    assert f"default {S.DEFAULT_SAMPLES}" in sub.format_help().replace("\n", " ")


def test_a_rare_stick_slip_run_makes_the_point_imprecise_not_ok():
    """All runs settled but one of Saltelli's cross rows (AB): the estimator divides by the
    variance of A and B, which the outlier is not in, and the index leaves [0, 1] by far."""
    n, d = 64, 2
    rng = np.random.default_rng(0)
    sss = 1e-6 * rng.random(n * (d + 2))
    status = np.array(["settled"] * sss.size, dtype=object)
    sss[1], status[1] = 1.5, "periodic"  # sample 0, row AB_1
    got = S._point(["a", "b"], sss, status, 0)
    assert got[4] == "imprecise" and "1 of 256 runs stick-slip" in got[5]
    assert np.all(np.isfinite(got[2])) and np.max(got[3]) > S.MAX_HALF_WIDTH
    sss[1], status[1] = 1e-6, "settled"  # the same without it: no variance to apportion
    assert S._point(["a", "b"], sss, status, 0)[4] == "no_variance"


@pytest.mark.slow
def test_readme_example_ranking():
    """README's example (examples/study_uncertain.toml, 60 RPM, 100 kN, N = 512): the
    damping ratio decides; b0 and the natural frequency act through interactions."""
    from pathlib import Path
    cfg = Path(__file__).resolve().parents[1] / "examples" / "study_uncertain.toml"
    params = Parameters.from_toml(cfg)
    r = S.run_sensitivity(None, 60.0, 100.0, params=params, uncertainty=U.from_toml(cfg),
                          samples=512, seed=0, progress=False)
    assert r.names == ["bit_rock.b0", "string.damping_ratio", "string.natural_frequency"]
    s1, st, c1, ct = r.S1[0, 0], r.ST[0, 0], r.S1_conf[0, 0], r.ST_conf[0, 0]
    assert r.status[0, 0] == "ok" and np.max([c1, ct]) < 0.1   # measured 0.097
    np.testing.assert_allclose(s1, [0.026, 0.629, 0.040], atol=5e-4)  # README's table
    np.testing.assert_allclose(st, [0.238, 0.850, 0.237], atol=5e-4)
    assert st[1] - ct[1] > max(st[0] + ct[0], st[2] + ct[2])
    for p in (0, 2):
        assert st[p] - ct[p] > s1[p] + c1[p]


@pytest.mark.slow
def test_computation_does_not_import_plotting():
    import subprocess
    import sys
    code = ("import sys; from stickslip import sensitivity as S, uncertainty as U;"
            "from stickslip.models.parameters import Parameters; p = Parameters();"
            "u = U.from_dict({'bit_rock.b0': {'dist': 'uniform', 'low': 5000.0, 'high': 6000.0},"
            " 'string.damping_ratio': {'dist': 'uniform', 'low': 0.2, 'high': 0.3}}, p);"
            "S.run_sensitivity(None, 60.0, 100.0, uncertainty=u, samples=2, progress=False);"
            "sys.exit('matplotlib' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
