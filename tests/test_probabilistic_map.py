"""Probabilistic stability maps (issue 13, item 2): the probability of stick-slip, its
Clopper-Pearson interval and the SSS quantiles at every point against an independent
computation (each sampled model run alone, reduced with numpy and scipy.stats.binomtest);
the vanishing-spread limit against the nominal map; independence of workers; checkpoint and
resume; the NetCDF round trip with and without the kept samples; the JSON layout; bad input
through the API and the CLI."""
import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from scipy.stats import binomtest

from stickslip import cli
from stickslip.sweeps import maps
from stickslip.models import uncertainty as U
from stickslip.control.controllers import get_strategy
from stickslip.models.parameters import Parameters
from stickslip.sweeps.probabilistic import JSON_KEYS, ProbMapResult, reduce, variable_name
from stickslip.core.simulation import SimSettings, run_batch
from stickslip.validation import CheckpointError, InputError

RPM = [60.0, 100.0, 140.0]          # 3 rpm x 2 wob: stick-slip at 60 RPM, both at 100/140
WOB = [120.0, 300.0]
SHORT = SimSettings(duration=60.0)   # the grid keeps both regimes over this horizon
N = 20
TABLE = {"bit_rock.b0": {"dist": "normal", "mean": 5671.0, "std": 500.0, "low": 1000.0},
         "string.damping_ratio": {"dist": "uniform", "low": 0.15, "high": 0.35},
         "string.natural_frequency": {"dist": "lognormal", "median": 0.85, "sigma": 0.1}}
GAINS = {"kP": 2e3, "kD": 300.0, "kW": 20.0}
P0 = Parameters()
UNC = U.from_dict(TABLE, P0)


def _prob(**kw):
    kw = {"rpm": RPM, "wob": WOB, "settings": SHORT, "uncertainty": UNC, "samples": N,
          "seed": 1, **kw}
    return maps.run_map(kw.pop("strategy", "imposed"), **kw)


def _independent(models, rpm, wob, control=None, controls=None, settings=SHORT):
    """Every model alone through run_batch: sss and status as (samples, points)."""
    R, W = np.meshgrid(rpm, wob)
    sss, status = [], []
    for m in models:
        b = run_batch(R.ravel(), W.ravel(), control=control, controls=controls, params=m,
                      settings=settings)
        sss.append(b.metrics["sss"])
        status.append(b.metrics["status"])
    return np.array(sss), np.array(status)


def _check_against(res, sss, status, tol):
    shape = res.shape
    for k in range(sss.shape[1]):
        i, j = divmod(k, shape[1])
        ok = np.isfinite(sss[:, k])
        n = int(ok.sum())
        hits = int(np.sum(ok & ((sss[:, k] >= tol) | (status[:, k] == "stalled"))))
        assert res.probability[i, j] == hits / n
        ci = binomtest(hits, n).proportion_ci(0.95, method="exact")
        # measured: within 1.9e-13 of binomtest's exact interval (its own root finding)
        np.testing.assert_allclose(res.probability_ci[i, j], [ci.low, ci.high], rtol=0,
                                   atol=1e-12)
        x = sss[ok, k]
        # measured: within 3.4e-16 relative (nanmean / nanquantile vs mean / quantile)
        assert res["sss_mean"][i, j] == pytest.approx(np.mean(x), rel=1e-15, abs=0)
        for q, name in ((0.05, "sss_q05"), (0.5, "sss_q50"), (0.95, "sss_q95")):
            assert res[name][i, j] == pytest.approx(np.quantile(x, q), rel=1e-15, abs=0)
        assert res["samples_counted"][i, j] == n


# --- against an independent computation ---------------------------------------------------------
@pytest.mark.parametrize("strategy", ["imposed", "s2"])
def test_probability_and_quantiles_equal_an_independent_computation(strategy):
    gains = GAINS if strategy == "s2" else None
    res = _prob(strategy=strategy, gains=gains, keep_samples=True)
    models = U.sample_parameters(UNC, P0, N, seed=1)
    control = get_strategy("s2").law(GAINS) if gains else None
    sss, status = _independent(models, RPM, WOB, control=control)
    # the same engine on the same rows: every sample's SSS exactly equal
    np.testing.assert_array_equal(res["sss"].reshape(N, -1), sss)
    np.testing.assert_array_equal(res["status"].reshape(N, -1), status)
    _check_against(res, sss, status, SHORT.stable_tol)
    p = res.probability
    assert np.any((p > 0) & (p < 1))  # the uncertainty really decides some points
    for j, key in enumerate(UNC.names):   # the sampled values, as drawn
        np.testing.assert_array_equal(res[variable_name(key)], UNC.sample(N, 1)[:, j])


def test_tuned_strategy_is_tuned_on_the_nominal_model_and_every_sample_runs_its_gains():
    """s2 tuned per point on the nominal model (as the tuned map does), then every sample
    with that point's gains: against the nominal tuned map's gains and each model alone."""
    kw = dict(rpm=[60.0, 120.0], wob=[220.0], settings=SimSettings(duration=30.0),
              tune_options={"xtol": 1 / 16}, seed=3)
    nominal = maps.run_map("s2", **kw)
    res = maps.run_map("s2", **kw, uncertainty=UNC, samples=6, keep_samples=True)
    assert res.tuned
    for g, a in nominal.gains.items():
        np.testing.assert_array_equal(res[f"gain_{g}"], a)
    np.testing.assert_array_equal(res["cost"], nominal["cost"])
    s = get_strategy("s2")
    laws = [s.law({g: float(nominal.gains[g][0, j]) for g in s.gains}) for j in range(2)]
    models = U.sample_parameters(UNC, P0, 6, seed=3)
    sss, status = _independent(models, [60.0, 120.0], [220.0], controls=laws,
                               settings=kw["settings"])
    np.testing.assert_array_equal(res["sss"].reshape(6, -1), sss)
    _check_against(res, sss, status, 0.1)


def test_stalled_counts_as_stick_slip_and_diverged_is_left_out():
    sss = np.array([[0.01], [0.5], [np.nan], [0.02]])
    status = np.array([["stalled"], ["periodic"], ["diverged"], ["settled"]])
    r = reduce(sss, status, 0.1)
    assert r["probability"][0] == pytest.approx(2 / 3, rel=1e-15)
    assert r["samples_counted"][0] == 3
    assert r["sss_q50"][0] == 0.02  # the quantiles are of the SSS as measured


def test_vanishing_spread_gives_the_nominal_map():
    """b0 uniform over +-1e-9 relative around its nominal value: every sample is the nominal
    model to 1e-9, so P is the nominal map's 0/1 (not stable) and every quantile its SSS."""
    b0 = P0.bit_rock.b0
    tiny = U.from_dict({"bit_rock.b0": {"dist": "uniform", "low": b0 * (1 - 1e-9),
                                        "high": b0 * (1 + 1e-9)}}, P0)
    nominal = maps.run_map(rpm=RPM, wob=WOB, settings=SHORT)
    res = _prob(uncertainty=tiny, samples=8)
    np.testing.assert_array_equal(res.probability, (~nominal.stable()).astype(float))
    assert 0 < res.probability.sum() < res.probability.size  # both outcomes on the grid
    for name in ("sss_mean", "sss_q05", "sss_q50", "sss_q95"):
        # measured: every sample's SSS within 1.6e-9 of the nominal's (a 1e-9 change of b0)
        np.testing.assert_allclose(res[name], nominal.sss, rtol=0, atol=5e-9)


# --- determinism, checkpoint, files ---------------------------------------------------------------
def test_same_seed_identical_json_for_one_and_two_workers():
    a = _prob(workers=1, sampling="lhs", chunk_size=7)
    b = _prob(workers=2, sampling="lhs")
    assert json.dumps(a.to_json_dict()) == json.dumps(b.to_json_dict())
    assert a.identical(b)
    with ThreadPoolExecutor(2) as pool:   # executor= goes through to the run loop
        assert _prob(executor=pool, sampling="lhs", chunk_size=30).identical(a)
    c = _prob(workers=2, sampling="lhs", seed=2)
    assert c.to_json_dict()["probability"] != a.to_json_dict()["probability"]


def test_progress_per_chunk_of_cases(capsys):
    _prob(progress=True, chunk_size=40, samples=10)
    err = capsys.readouterr().err
    assert "60/60 runs" in err and "10 samples" in err
    _prob(progress=False, samples=10)
    assert capsys.readouterr().err == ""


def _interrupt_after(n):
    def cb(done, total):
        if done >= n:
            raise KeyboardInterrupt
    return cb


def test_interrupted_map_resumes_identically(tmp_path):
    ref = _prob(keep_samples=True)
    out = tmp_path / "p.nc"
    with pytest.raises(maps.MapInterrupted) as e:
        _prob(keep_samples=True, out=out, chunk_size=25, on_chunk=_interrupt_after(50))
    assert e.value.done == 50 and e.value.total == N * 6 and "rerun" in str(e.value)
    ck = tmp_path / "p.nc.ckpt"
    assert len(json.loads(ck.read_text())["points"]) == 50 and not out.exists()
    # the fingerprint holds the sampling: another seed, count, method or table is refused
    for kw in ({"seed": 2}, {"samples": N + 1}, {"sampling": "sobol"},
               {"uncertainty": U.from_dict({"bit_rock.b0": TABLE["bit_rock.b0"]}, P0)}):
        with pytest.raises(CheckpointError, match="different map"):
            _prob(keep_samples=True, out=out, **kw)
    seen = []
    res = _prob(keep_samples=True, out=out, chunk_size=25,
                on_chunk=lambda done, total: seen.append(done))
    assert seen == [75, 100, 120]                       # only the unfinished cases
    assert res.identical(ref) and ProbMapResult.load(out).identical(ref)
    assert not ck.exists() and not (tmp_path / "p.nc.ckpt.lock").exists()


def test_tuned_map_interrupted_in_the_samples_resumes_without_retuning(tmp_path):
    """The tuned points go to the checkpoint first: interrupted among the cases, the rerun
    runs only the unfinished cases (no tuning) and equals the uninterrupted map."""
    kw = dict(rpm=[60.0, 120.0], wob=[220.0], settings=SimSettings(duration=30.0),
              tune_options={"xtol": 1 / 16}, seed=3, uncertainty=UNC, samples=6,
              chunk_size=4)
    ref = maps.run_map("s2", **kw)
    out = tmp_path / "t.nc"
    calls = []

    def stop_in_cases(done, total):
        calls.append((done, total))
        if total == 12 and done >= 4:
            raise KeyboardInterrupt

    with pytest.raises(maps.MapInterrupted) as e:
        maps.run_map("s2", **kw, out=out, on_chunk=stop_in_cases)
    assert calls == [(1, 2), (2, 2), (4, 12)]   # two tuned points, then the first chunk
    assert e.value.done == 2 + 4 and e.value.total == 2 + 12 and "cases" in str(e.value)
    seen = []
    res = maps.run_map("s2", **kw, out=out, on_chunk=lambda d, t: seen.append((d, t)))
    assert seen == [(8, 12), (12, 12)]
    assert res.identical(ref) and ProbMapResult.load(out).identical(ref)


@pytest.mark.parametrize("keep", [False, True])
def test_netcdf_round_trip(tmp_path, keep):
    out = tmp_path / "p.nc"
    res = _prob(keep_samples=keep, out=out)
    back = ProbMapResult.load(out)
    assert back.identical(res) and back.kept_samples == keep
    ds = back.dataset
    assert ds["probability"].dims == ("wob", "rpm") and ds["probability"].attrs["units"] == "1"
    assert ds["rpm"].attrs["units"] == "RPM" and ds["wob"].attrs["units"] == "kN"
    assert ds.attrs["samples"] == N and ds.attrs["seed"] == 1 and ds.attrs["sampling"] == "mc"
    assert json.loads(ds.attrs["uncertainty"]) == UNC.to_dict()
    if keep:
        assert ds["sss"].dims == ("sample", "wob", "rpm") and ds.sizes["sample"] == N
        assert ds["status"].dims == ("sample", "wob", "rpm")
        v = ds[variable_name("bit_rock.b0")]
        assert v.dims == ("sample",) and v.attrs["parameter"] == "bit_rock.b0"
        assert ds[variable_name("string.natural_frequency")].attrs["units"] == "rad/s"
    else:
        assert "sample" not in ds.dims and "sss" not in ds
    with pytest.raises(InputError, match="not a stickslip map"):
        maps.MapResult.load(out)


def test_json_layout_and_plot(tmp_path):
    res = _prob()
    d = res.to_json_dict()
    assert tuple(d) == JSON_KEYS and d["samples"] == N
    assert d["rpm"] == RPM and d["wob"] == WOB
    for k in ("probability", "sss_mean", "sss_q05", "sss_q50", "sss_q95"):
        assert np.shape(d[k]) == (2, 3)
    assert np.shape(d["probability_ci"]) == (2, 3, 2)
    i, j = 0, 1  # wob 120, rpm 100
    assert d["probability"][i][j] == float(res.dataset.probability.sel(wob=120.0, rpm=100.0))
    lo, hi = d["probability_ci"][i][j]
    assert lo <= d["probability"][i][j] <= hi
    fig = res.plot(tmp_path / "p.png")
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    assert len(fig.axes[0].collections) >= 2  # the colour mesh and the contours


def test_cli_json_equals_the_api(tmp_path, capsys):
    cfg = tmp_path / "u.toml"
    cfg.write_text(_config(TABLE))
    out = tmp_path / "p.nc"
    code = cli.main(["map", "--rpm", "60:140:3", "--wob", "120:300:2", "--duration", "60",
                     "--samples", str(N), "--seed", "1", "--config", str(cfg), "--json",
                     "--out", str(out), "--keep-samples"])
    assert code == 0
    d = json.loads(capsys.readouterr().out)
    ref = _prob(keep_samples=True, params=Parameters.from_toml(cfg))
    assert d == json.loads(json.dumps(ref.to_json_dict()))
    assert ProbMapResult.load(out).identical(ref)


# --- bad input --------------------------------------------------------------------------------
def _config(table) -> str:
    lines = ["[uncertainty]"]
    for k, spec in table.items():
        items = ", ".join(f"{a} = {json.dumps(b)}" for a, b in spec.items())
        lines.append(f'"{k}" = {{ {items} }}')
    return "\n".join(lines) + "\n"


BASE = ["map", "--rpm", "60:140:3", "--wob", "120:300:2", "--duration", "5"]


@pytest.mark.parametrize("extra, table, needle", [
    (["--samples", "0"], TABLE, "samples must be an integer >= 1"),
    (["--samples", "-4"], TABLE, "samples must be an integer >= 1"),
    (["--samples", "5", "--no-config"], None, "--samples needs --config"),
    (["--samples", "5"], None, "[uncertainty]"),
    (["--keep-samples", "--out", "{dir}/p.nc"], TABLE, "--keep-samples needs --samples"),
    (["--samples", "5", "--keep-samples"], TABLE, "--keep-samples needs --out"),
    (["--seed", "3"], TABLE, "--seed needs --samples"),
    (["--sampling", "sobol"], TABLE, "--sampling needs --samples"),
    (["--samples", "5", "--sampling", "halton"], TABLE, "sampling must be one of mc, sobol, lhs"),
    (["--samples", "5", "--method", "linear"], TABLE,
     "--method nonlinear"),
    (["--samples", "5"], {"bit_rock.b9": {"dist": "uniform", "low": 1.0, "high": 2.0}},
     "unknown parameter 'bit_rock.b9'"),
    (["--samples", "5"], {"bit_rock.b0": {"dist": "normal", "mean": 5671.0, "std": 0.0,
                                          "low": 1000.0}}, "std must be > 0"),
    (["--samples", "5"], {"string.natural_frequency": {"dist": "lognormal", "median": 0.85,
                                                       "sigma": -0.1}}, "sigma must be > 0"),
    (["--samples", "5"], {"string.damping_ratio": {"dist": "uniform", "low": 0.3,
                                                   "high": 0.35}}, "exclude the nominal"),
])
def test_cli_bad_input_one_line_exit_2(tmp_path, capsys, extra, table, needle):
    cfg = tmp_path / "u.toml"
    cfg.write_text("" if table is None else _config(table))
    argv = BASE + [x.replace("{dir}", str(tmp_path)) for x in extra if x != "--no-config"]
    if "--no-config" not in extra:
        argv += ["--config", str(cfg)]
    assert cli.main(argv) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1, err
    assert needle in err and "Traceback" not in err
    assert not (tmp_path / "p.nc").exists()


@pytest.mark.parametrize("kw, needle", [
    ({"samples": 5, "uncertainty": None}, "samples need an uncertainty"),
    ({"samples": 0}, "samples must be an integer >= 1"),
    ({"samples": None, "uncertainty": UNC}, "uncertainty applies to probabilistic maps"),
    ({"samples": None, "uncertainty": None, "keep_samples": True}, "keep_samples applies"),
    ({"samples": None, "uncertainty": None, "sampling": "lhs"}, "sampling applies"),
    ({"sampling": "grid"}, "sampling must be one of"),
    ({"keep_samples": "yes"}, "keep_samples must be true or false"),
    ({"method": "linear"}, "method nonlinear"),
    ({"samples": 10 ** 9}, "samples: a probabilistic map of 1000000000 samples"),  # memory
])
def test_api_bad_input_raises_input_error(kw, needle):
    with pytest.raises(InputError, match=needle.replace("(", r"\(")) as e:
        _prob(**kw)
    assert "\n" not in str(e.value)
