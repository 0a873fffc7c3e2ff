"""`stickslip reproduce` on a string from geometry (issue 11): every stage of the study runs
on the chain, and its numbers are the chain's (checked against direct calls)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from stickslip import cli
from stickslip.study import reproduce as R
from stickslip.models.systems import RPM
from stickslip.models.linear import max_real_eigenvalue
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import simulate, simulate_batch

ROOT = Path(__file__).resolve().parents[1]


def _coarse_2km(tmp_path) -> Path:
    """examples/short_well_2km.toml with 1000 m elements (2 flexible elements, 3 nodes): the
    same string, discretised coarsely so that the whole study runs in about a minute."""
    text = (ROOT / "examples" / "short_well_2km.toml").read_text()
    text = text.replace("[string]\n", "[string]\nmax_element_length = 1000.0\n", 1)
    p = tmp_path / "short_well_coarse.toml"
    p.write_text(text)
    return p


def _small_plan(quick, seed, bounds=None, wob_limit_mode="saturate"):
    """The quick plan on a 2 x 2 tuned grid with two kW bounds: every stage, fewer points."""
    b = R.check_plan_bounds(bounds)
    return R.Plan(quick=True, seed=seed, tuned_rpm=(60.0, 140.0), tuned_wob=(150.0, 300.0),
                  tune_options={"starts": 2}, bounds=b, wob_limit_mode=wob_limit_mode,
                  sensitivity_kw=(1.0, 1000.0))


@pytest.fixture(scope="module")
def geometry_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("repro_geometry")
    cfg = _coarse_2km(tmp)
    out = tmp / "out"
    mp = pytest.MonkeyPatch()
    mp.setattr(R.Plan, "make", classmethod(lambda cls, *a, **k: _small_plan(*a, **k)))
    try:
        code = cli.main(["reproduce", "--quick", "--config", str(cfg), "--out", str(out),
                         "--workers", "1"])
    finally:
        mp.undo()
    assert code == 0
    return out, Parameters.from_toml(cfg)


@pytest.mark.slow
def test_every_stage_runs_on_the_chain(geometry_run):
    out, params = geometry_run
    assert params.chain().elements == 2
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["strategies"]) == {"imposed", "imposed_steady", "linear", "s1",
                                          "s1_warm", "s2", "s3", "s4"}
    for st in R.stages(_small_plan(True, 0)):
        assert (out / f"{st.figure}.png").stat().st_size > 0
        assert (out / f"{st.figure}.nc").is_file()
    # the study's own fingerprints are not these: the parameters are part of them
    study = json.loads((ROOT / "tests" / "data" / "quick_summary.json").read_text())
    assert not set(summary["fingerprints"].values()) & set(study["fingerprints"].values())
    report = (out / "report.md").read_text()
    assert "a chain of 2 elements" in report and "I0 (top-drive inertia)" not in report


@pytest.mark.slow
def test_the_stages_hold_the_chains_numbers(geometry_run):
    out, params = geometry_run
    ts = xr.load_dataset(out / "fig02_time_series.nc", engine="h5netcdf")
    direct = simulate_batch(list(R.TIME_SERIES_RPM), [R.TIME_SERIES_WOB] * 3, params=params,
                            record=False)
    assert np.array_equal(ts["sss"].values, [r.sss for r in direct])
    lumped = simulate_batch(list(R.TIME_SERIES_RPM), [R.TIME_SERIES_WOB] * 3, record=False)
    assert np.all(np.abs(ts["sss"].values - [r.sss for r in lumped]) > 1e-3)  # not the study's
    imp = xr.load_dataset(out / "fig03_imposed.nc", engine="h5netcdf")
    i, j = 4, 7
    one = simulate(float(imp["rpm"][j]), float(imp["wob"][i]), params=params, record=False)
    assert imp["sss"].values[i, j] == one.sss
    lin = xr.load_dataset(out / "fig05_linear.nc", engine="h5netcdf")
    e = max_real_eigenvalue(params, None, float(lin["rpm"][j]) * RPM, float(lin["wob"][i]))
    assert lin["max_real_eig"].values[i, j] == pytest.approx(float(e), rel=1e-12, abs=1e-15)
    for name in ("s1", "s2", "s3", "s4"):
        fig = next(st.figure for st in R.stages(_small_plan(True, 0)) if st.key == name)
        ds = xr.load_dataset(out / f"{fig}.nc", engine="h5netcdf")
        gains = [v for v in ds.data_vars if v.startswith("gain_")]
        assert gains and all(np.all(ds[g].values >= 0) for g in gains)
