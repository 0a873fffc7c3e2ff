"""End to end: `stickslip reproduce --quick` through the CLI, then a resumed re-run."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from stickslip.sweeps.maps import MapResult
from stickslip.study.reproduce import Plan, map_summary, stages

KEYS = {"imposed", "imposed_steady", "linear", "s1", "s1_warm", "s2", "s3", "s4"}


def _run(out: Path, *extra):
    return subprocess.run([sys.executable, "-m", "stickslip.cli", "reproduce", "--quick",
                           "--out", str(out), *extra], capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    p = _run(out)
    assert p.returncode == 0, p.stderr
    return out, p


@pytest.mark.slow
def test_every_figure_and_its_data(quick_run):
    out, _ = quick_run
    plan = Plan.make(True, 0)
    for st in stages(plan):
        png, nc = out / f"{st.figure}.png", out / f"{st.figure}.nc"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", st.figure
        ds = xr.load_dataset(nc, engine="h5netcdf")
        assert "reproduce_fingerprint" in ds.attrs
    ts = xr.load_dataset(out / "fig02_time_series.nc", engine="h5netcdf")
    assert list(ts["rpm"].values) == [60.0, 100.0, 140.0]
    assert ts["time"].values[-1] == pytest.approx(200.0)


@pytest.mark.slow
def test_summary_matches_the_maps_on_disk(quick_run):
    out, _ = quick_run
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["strategies"]) == KEYS
    for st in stages(Plan.make(True, 0)):
        if st.kind != "map":
            continue
        m = MapResult(xr.load_dataset(out / f"{st.figure}.nc", engine="h5netcdf"))
        d = summary["strategies"][st.key]
        assert d == json.loads(json.dumps(map_summary(m)))
        if st.key == "linear":
            assert d["stable_fraction"] == pytest.approx(np.mean(m.max_real_eig < 0))
        else:
            assert d["max_sss"] == pytest.approx(np.nanmax(m.sss))
            assert d["stable_fraction"] == pytest.approx(np.mean(m.sss < 0.1))
        if st.key.startswith("s"):
            assert m.shape == (4, 4)
            for name, (lo, hi) in d["gain_ranges"].items():
                assert 0.0 <= lo <= hi
                assert hi <= (1e5 if name.startswith("kP") else 1e3)
        else:
            assert m.shape == (10, 10)


def test_summary_values_computed_independently_from_the_map_data(quick_run):
    """Each number of summary.json recomputed here from the NetCDF variables with plain numpy,
    not by the function that wrote the summary."""
    out, _ = quick_run
    summary = json.loads((out / "summary.json").read_text())["strategies"]
    tol = json.loads((out / "summary.json").read_text())["stable_tol"]
    for st in stages(Plan.make(True, 0)):
        if st.kind != "map":
            continue
        ds = xr.load_dataset(out / f"{st.figure}.nc", engine="h5netcdf")
        d = summary[st.key]
        if st.key == "linear":
            e = np.asarray(ds["max_real_eig"].values, float)
            assert d["max_real_eig"] == np.nanmax(e) and d["points"] == e.size
            assert d["stable_fraction"] == pytest.approx(np.mean(e < 0), abs=1e-15)
            continue
        sss = np.asarray(ds["sss"].values, float)
        status = np.asarray(ds["status"].values).astype(str)
        assert d["points"] == sss.size and d["diverged"] == int(np.sum(status == "diverged"))
        assert d["max_sss"] == np.nanmax(sss)
        assert d["stable_fraction"] == pytest.approx(np.mean(sss < tol), abs=1e-15)
        if st.key.startswith("s"):
            assert d["max_cost"] == np.nanmax(np.asarray(ds["cost"].values, float))
            gains = [k[5:] for k in ds.data_vars if k.startswith("gain_")]
            assert sorted(d["gain_ranges"]) == sorted(gains) and gains
            for g in gains:
                a = np.asarray(ds[f"gain_{g}"].values, float)
                assert d["gain_ranges"][g] == [np.nanmin(a), np.nanmax(a)], g


def _assert_same(got, want, path="summary"):
    """Equal structure and values; floats to rel 1e-9 (the runs are deterministic: they
    agree exactly on one machine, and to round-off across machines)."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and sorted(got) == sorted(want), path
        for k in want:
            _assert_same(got[k], want[k], f"{path}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), path
        for i, (a, b) in enumerate(zip(got, want)):
            _assert_same(a, b, f"{path}[{i}]")
    elif isinstance(want, float) and not isinstance(want, bool):
        assert got == pytest.approx(want, rel=1e-9, abs=1e-300), path
    else:
        assert got == want, path


def test_fresh_run_reproduces_the_stored_summary(quick_run):
    """The module's first run computed every stage in an empty folder (nothing reused); its
    summary equals tests/data/quick_summary.json, stored from the code as committed.
    Regenerate that file with ``python tests/data/make_quick_summary.py`` when a change is
    meant to move the results."""
    out, _ = quick_run
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["reused"] == []
    stored = json.loads((Path(__file__).parent / "data" / "quick_summary.json").read_text())
    got = json.loads((out / "summary.json").read_text())
    for key in ("version", "fingerprints"):  # identity hashes (they include the version)
        got.pop(key, None), stored.pop(key, None)
    _assert_same(got, stored)


def test_report_is_self_contained(quick_run):
    out, _ = quick_run
    html = (out / "report.html").read_text()
    md = (out / "report.md").read_text()
    assert html.count("data:image/png;base64,") == 11  # figures 1-10 (6a and 6b) with fig. 10 the sensitivity
    # nothing fetched from elsewhere: every src is an embedded image
    assert all(s.startswith("data:") for s in re.findall(r'src="([^"]*)"', html))
    assert "<link" not in html and "<script" not in html
    for name in ("Provenance", "Summary", "Model and parameters", "unstated choices"):
        assert name in md and name in html
    # every figure the Markdown points to exists beside it
    for path in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md):
        assert (out / path).is_file()


@pytest.mark.slow
def test_rerun_reuses_every_stage_and_gives_the_same_summary(quick_run):
    out, _ = quick_run
    before = (out / "summary.json").read_text()
    p = _run(out)
    assert p.returncode == 0, p.stderr
    prov = json.loads((out / "provenance.json").read_text())
    assert set(prov["reused"]) == {st.key for st in stages(Plan.make(True, 0))}
    assert (out / "summary.json").read_text() == before


@pytest.mark.slow
def test_a_changed_stage_file_is_recomputed(quick_run, tmp_path):
    out, _ = quick_run
    # copy the run, then damage one stage: only that stage is computed again
    import shutil
    dst = tmp_path / "copy"
    shutil.copytree(out, dst)
    (dst / "fig03_imposed.nc").write_bytes(b"not a netcdf file")
    p = _run(dst)
    assert p.returncode == 0, p.stderr
    prov = json.loads((dst / "provenance.json").read_text())
    assert "imposed" not in prov["reused"] and "s4" in prov["reused"]
    assert (dst / "summary.json").read_text() == (out / "summary.json").read_text()


@pytest.mark.slow
def test_bad_input_is_one_line(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    for args in (["--seed", "-1"], ["--out", str(f)], ["--seed", "x"]):
        p = subprocess.run([sys.executable, "-m", "stickslip.cli", "reproduce", "--quick", *args],
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 2, (args, p.stderr)
        assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr


def test_a_second_run_into_the_same_folder_is_refused(tmp_path, capsys):
    from stickslip import cli
    from stickslip.study.reproduce import _folder_lock
    with _folder_lock(tmp_path):  # as a running reproduce holds it
        code = cli.main(["reproduce", "--quick", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "in use by another running stickslip reproduce" in err, err
    assert len(err.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written, lock gone


@pytest.mark.slow
def test_summary_is_not_written_over_data_another_run_replaced(quick_run, tmp_path,
                                                               monkeypatch):
    """A stage file replaced during the run (another run's data, another fingerprint): the
    summary and report are refused, not written over data they do not describe."""
    import shutil
    from stickslip.study import reproduce as R
    from stickslip.validation import InputError
    out = tmp_path / "r"
    shutil.copytree(quick_run[0], out)
    for name in ("summary.json", "report.md", "report.html"):
        (out / name).unlink()
    real = R._run_stage

    def run_stage(st, *a):
        res = real(st, *a)
        if st.key == "s4":  # the last stage: replace fig03's data as a --quick/full mix would
            ds = xr.load_dataset(out / "fig03_imposed.nc", engine="h5netcdf")
            ds.attrs["reproduce_fingerprint"] = "another run"
            R._save_dataset(ds, out / "fig03_imposed.nc")
        return res

    monkeypatch.setattr(R, "_run_stage", run_stage)
    with pytest.raises(InputError, match="fig03_imposed.nc no longer holds"):
        R.run_reproduce(out, quick=True, progress=False)
    assert not any((out / n).exists() for n in ("summary.json", "report.md", "report.html"))
    assert json.loads((quick_run[0] / "summary.json").read_text())["fingerprints"]["s4"]


@pytest.mark.slow
def test_sensitivity_block_matches_maps_computed_directly(quick_run):
    """The summary's sensitivity numbers equal tuned maps run directly on its grid: one that
    the stage computed (S2, constrain, kW <= 10) and one it reused from the S3 map
    (saturate, kW <= 1e3, the study's reading and bound)."""
    from stickslip.sweeps.maps import run_map
    out, _ = quick_run
    sens = json.loads((out / "summary.json").read_text())["sensitivity"]
    plan = Plan.make(True, 0)
    assert sens["kw_bounds"] == [1.0, 10.0, 100.0, 1000.0]
    assert sens["grid"]["rpm"] == list(np.array(plan.tuned_rpm)[::2])
    for strategy, mode, kw in [("s2", "constrain", 10.0), ("s3", "saturate", 1000.0)]:
        m = run_map(strategy, sens["grid"]["rpm"], sens["grid"]["wob"],
                    tune_options=dict(plan.tune_options), bounds={"kW": (0.0, kw)},
                    wob_limit_mode=mode, checkpoint=False, progress=False)
        q = sens["kw_bounds"].index(kw)
        block = sens[strategy][mode]
        assert block["stable_fraction"][q] == m.stable_fraction()
        assert block["max_sss"][q] == float(np.nanmax(m.sss))
        assert block["max_tuned_kw"][q] == float(m.gains["kW"].max())
    ds = xr.load_dataset(out / "fig10_sensitivity.nc", engine="h5netcdf")
    assert ds["reused"].values.sum() == 2  # S2 and S3 at the study's bound and reading
