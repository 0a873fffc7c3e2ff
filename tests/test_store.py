"""Probabilistic maps streamed to a Zarr store: the same numbers as the in-memory (NetCDF)
path, bit for bit; a store interrupted (Ctrl-C, or the process killed with SIGKILL)
resumes without redoing a finished chunk; the store refuses another map's or a foreign
folder; the bounded window of chunks in flight; the CLI. (A worker killed mid-sweep on a
LocalCluster: tests/test_distributed.py.)"""
import json
import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import xarray as xr

from stickslip import cli
from stickslip.core import cluster
from stickslip.core.simulation import SimSettings
from stickslip.models import uncertainty as U
from stickslip.models.parameters import Parameters
from stickslip.progress import ProgressBar
from stickslip.sweeps import maps, store
from stickslip.sweeps.probabilistic import ProbMapResult
from stickslip.validation import CheckpointError, InputError

RPM = [60.0, 100.0, 140.0]      # stick-slip at 60 RPM, both regimes over the grid
WOB = [120.0, 300.0]
SHORT = SimSettings(duration=60.0)
TABLE = {"bit_rock.b0": {"dist": "normal", "mean": 5671.0, "std": 500.0, "low": 1000.0},
         "string.damping_ratio": {"dist": "uniform", "low": 0.15, "high": 0.35},
         "string.natural_frequency": {"dist": "lognormal", "median": 0.85, "sigma": 0.1}}
UNC = U.from_dict(TABLE, Parameters())
N = 23                          # samples: 5 chunks of 5 (the last one of 3)


@pytest.fixture(autouse=True)
def small_chunks(monkeypatch):
    monkeypatch.setattr(store, "CHUNK_RUNS", 30)   # 5 samples x 6 points a chunk


def _prob(**kw):
    kw = {"rpm": RPM, "wob": WOB, "settings": SHORT, "uncertainty": UNC, "samples": N,
          "seed": 3, "progress": False, **kw}
    return maps.run_map(kw.pop("strategy", "imposed"), **kw)


def _same_as_memory(streamed, memory):
    """The store's map equals the in-memory map with kept samples: every per-point
    variable and attribute identical, every sample's SSS and status equal."""
    per_sample = ["sss", "status"]
    assert streamed.dataset.drop_vars(per_sample).identical(memory.dataset.drop_vars(per_sample))
    np.testing.assert_array_equal(streamed["sss"], memory["sss"])
    np.testing.assert_array_equal(streamed["status"], memory["status"].astype(str))


@pytest.fixture(scope="module")
def memory():
    return _prob(keep_samples=True)   # (its chunking is the run loop's own)


def test_streamed_map_equals_the_in_memory_map(tmp_path, memory):
    out = tmp_path / "m.zarr"
    res = _prob(out=out)
    p = memory.probability   # both regimes, and points between them
    assert p.min() == 0 and p.max() == 1 and np.sum((p > 0) & (p < 1)) == 3
    _same_as_memory(res, memory)
    assert store.is_sample_store(out)
    _same_as_memory(ProbMapResult.load(out), memory)
    # xarray alone reads the store: the status as CF flags
    ds = xr.open_zarr(out, consolidated=False)
    assert ds["sss"].encoding["chunks"] == (5, 2, 3) and ds["sss"].shape == (N, 2, 3)
    assert ds["status"].attrs["flag_meanings"].split()[2] == "periodic"
    np.testing.assert_array_equal(ds["probability"].values, memory.probability)
    assert not (tmp_path / "m.zarr.lock").exists()


def test_interrupted_store_resumes_without_redoing_a_chunk(tmp_path, memory):
    out = tmp_path / "m.zarr"
    with pytest.raises(maps.MapInterrupted) as e:
        _prob(out=out, on_chunk=_stop_after(2))
    assert (e.value.done, e.value.total) == (60, 6 * N)
    assert "60 of 138 runs kept in" in str(e.value)
    kept = _chunk_times(out)
    assert len(kept) == 2
    again = []
    res = _prob(out=out, on_chunk=lambda done, total: again.append(done))
    assert again == [90, 120, 138]   # the three chunks not on disk, and only those
    assert all(_chunk_times(out)[k] == t for k, t in kept.items())
    _same_as_memory(res, memory)


def _stop_after(k):
    """An on_chunk that interrupts the map at its k-th call."""
    calls = []

    def stop(done, total):
        calls.append(done)
        if len(calls) == k:
            raise KeyboardInterrupt
    return stop


def _chunk_times(path):
    folder = path / "status" / "c"
    return {d.name: (d / "0" / "0").stat().st_mtime_ns for d in folder.iterdir()
            if (d / "0" / "0").is_file()}


@pytest.mark.slow
def test_store_killed_with_sigkill_resumes_to_the_same_numbers(tmp_path):
    """The CLI killed at once (no handler runs) mid-sweep: the rerun keeps every chunk on
    disk and ends with the numbers of an uninterrupted run (default chunking: 10 samples x
    100 points a chunk, 12 chunks)."""
    cfg = tmp_path / "u.toml"
    cfg.write_text(open(os.path.join(os.path.dirname(__file__), "..", "examples",
                                     "study_uncertain.toml")).read())
    args = ["map", "--samples", "120", "--config", str(cfg), "--rpm", "40:160:10",
            "--wob", "100:300:10", "--seed", "2"]
    out = tmp_path / "k.zarr"
    proc = subprocess.Popen([sys.executable, "-m", "stickslip.cli", *args, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while proc.poll() is None and time.monotonic() - t0 < 120:
        if (out / "status" / "c").is_dir() and len(_chunk_times(out)) >= 3:
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the map ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    kept = _chunk_times(out)
    assert 3 <= len(kept) < 12
    done = subprocess.run([sys.executable, "-m", "stickslip.cli", *args, "--out", str(out),
                           "--json"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert all(_chunk_times(out)[k] == t for k, t in kept.items())
    ref = subprocess.run([sys.executable, "-m", "stickslip.cli", *args, "--json"],
                         capture_output=True, text=True, check=True)
    assert json.loads(done.stdout) == json.loads(ref.stdout)


def test_tuned_map_streamed_equals_the_in_memory_map(tmp_path):
    kw = dict(strategy="s1", rpm=[60.0, 140.0], wob=[150.0], samples=11,
              tune_options={"starts": 2})
    memory = _prob(keep_samples=True, **kw)
    out = tmp_path / "t.zarr"
    with pytest.raises(maps.MapInterrupted):   # two points tuned, one chunk of samples
        _prob(out=out, on_chunk=_stop_after(3), **kw)
    assert not (tmp_path / "t.zarr.tuning.ckpt").exists()   # its gains are in the store
    res = _prob(out=out, **kw)
    _same_as_memory(res, memory)
    assert "gain_kP" in res.dataset and np.all(res["gain_kP"] == memory["gain_kP"])


def test_store_of_another_map_or_a_foreign_folder_is_refused(tmp_path):
    out = tmp_path / "m.zarr"
    _prob(out=out, samples=6)
    with pytest.raises(CheckpointError, match="belongs to a different map"):
        _prob(out=out, samples=7)
    res = _prob(out=out, samples=7, restart=True)
    assert res.samples == 7
    foreign = tmp_path / "data.zarr"
    foreign.mkdir()
    (foreign / "mine.txt").write_text("keep")
    for restart in (False, True):
        with pytest.raises(CheckpointError, match="is not a stickslip map store"):
            _prob(out=foreign, samples=6, restart=restart)
    assert (foreign / "mine.txt").read_text() == "keep"


def test_store_in_use_is_refused(tmp_path):
    from filelock import FileLock
    out = tmp_path / "m.zarr"
    with FileLock(str(out) + ".lock"):
        with pytest.raises(CheckpointError, match="in use by another running map"):
            _prob(out=out, samples=6)


def test_bad_store_targets_are_refused(tmp_path):
    file = tmp_path / "f.zarr"
    file.write_text("")
    with pytest.raises(InputError, match="is not a Zarr store"):
        _prob(out=file)
    with pytest.raises(InputError, match="does not exist"):
        _prob(out=tmp_path / "no" / "m.zarr")
    with pytest.raises(InputError, match="its own checkpoint"):
        _prob(out=tmp_path / "m.zarr", checkpoint=tmp_path / "c.ckpt")


def test_window_bounds_the_chunks_in_flight():
    """as_finished takes a new job only as one finishes: never more than the window
    submitted and unfinished, every job once, whatever the order they finish in."""
    lock = threading.Lock()
    live, peak, pulled = [0], [0], []

    def task(k):
        with lock:
            live[0] += 1
            peak[0] = max(peak[0], live[0])
        time.sleep(0.002 * (k % 3))
        with lock:
            live[0] -= 1
        return k * k

    def jobs():
        for k in range(40):
            pulled.append(k)
            yield (k,)

    with ThreadPoolExecutor(4) as ex:
        got = {}
        for j, r in cluster.as_finished(ex, task, jobs(), window=3):
            assert len(pulled) - len(got) <= 3
            got[j] = r
    assert got == {k: k * k for k in range(40)} and peak[0] <= 3


def test_progress_counts_runs_and_chunks():
    import io
    s = io.StringIO()
    bar = ProgressBar(100, "map", stream=s, unit="runs", chunks=4, chunks_done=1,
                      initial=25, min_interval=0.0)
    bar.update(25, chunks=1)
    bar.close()
    last = s.getvalue().strip().split("\r")[-1]
    assert "50/100 runs (2/4 chunks)" in last and "runs/s" in last and "s left" in last


def test_nominal_map_to_a_zarr_store_round_trips(tmp_path):
    out = tmp_path / "n.zarr"
    res = maps.run_map(rpm=RPM, wob=WOB, settings=SHORT, out=out, progress=False)
    assert maps.MapResult.load(out).identical(res)
    again = maps.run_map(rpm=RPM, wob=WOB, settings=SHORT, out=out, progress=False)
    assert maps.MapResult.load(out).identical(again)


def test_cli_store_one_line_errors(tmp_path, capsys):
    file = tmp_path / "f.zarr"
    file.write_text("")
    cfg = tmp_path / "u.toml"
    cfg.write_text("[uncertainty]\n\"bit_rock.b0\" = { dist = \"uniform\", low = 5000.0, "
                   "high = 6000.0 }\n")
    code = cli.main(["map", "--samples", "4", "--config", str(cfg), "--out", str(file)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--out" in err and "Zarr store" in err


def test_reduction_blocks_cover_the_grid_within_their_bytes(tmp_path, monkeypatch, memory):
    """Blocks of part of a row (a few hundred bytes a block here) give the same map."""
    monkeypatch.setattr(store, "REDUCE_BYTES", 9 * N * 2)   # two points a block
    _same_as_memory(_prob(out=tmp_path / "m.zarr"), memory)


def test_client_memory_does_not_grow_with_the_runs(tmp_path, monkeypatch):
    """5x the samples: the in-memory map's peak of traced allocations (numpy's included)
    grows by its ~1.5 kB a case; the streamed map's by less than a tenth of that, what
    the reduction of one point holds (every sample of it at once, 9 bytes a sample and
    its quantiles' copies; store.REDUCE_BYTES, here one point's worth, bounds the block)."""
    import tracemalloc
    monkeypatch.setattr(store, "REDUCE_BYTES", 9 * 500)

    def peak(samples, **kw):
        tracemalloc.start()
        try:
            _prob(samples=samples, **kw)
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    # each measured twice, the least kept: a first run also loads what it uses once
    streamed = [min(peak(s, out=tmp_path / f"{s}-{k}.zarr") for k in range(2))
                for s in (100, 500)]
    memory = [min(peak(s) for _ in range(2)) for s in (100, 500)]
    cases = 400 * 6
    assert memory[1] - memory[0] > 1000 * cases   # the control: a path that holds its cases
    assert streamed[1] - streamed[0] < 0.1 * (memory[1] - memory[0]), (streamed, memory)


def test_a_store_killed_while_it_is_created_leaves_nothing_in_the_way(tmp_path, monkeypatch,
                                                                      memory):
    """The store is built beside its path and renamed into place: a creation that dies
    half-way leaves no folder at the path (a leftover build is cleared by the next run)."""
    import xarray

    def die(*a, **k):
        raise KeyboardInterrupt
    with monkeypatch.context() as mp:
        mp.setattr(xarray.Dataset, "to_zarr", die)
        with pytest.raises(KeyboardInterrupt):
            _prob(out=tmp_path / "m.zarr")
    assert not (tmp_path / "m.zarr").exists() and list(tmp_path.iterdir()) == []
    (tmp_path / ".m.zarr.0123abcd.tmp").mkdir()   # as a SIGKILL would leave it
    _same_as_memory(_prob(out=tmp_path / "m.zarr"), memory)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.zarr"]


@pytest.mark.parametrize("damage", ["truncate status", "truncate sss", "delete sss",
                                    "code status"])
def test_damaged_chunks_are_run_again(tmp_path, memory, damage, capsys):
    """A chunk whose files do not decode, whose SSS is missing (NaN where the status says
    the run ended well) or whose status is no known code is run again, alone."""
    import zarr
    out = tmp_path / "m.zarr"
    _prob(out=out)
    what, var = damage.split()
    f = out / var / "c" / "2" / "0" / "0"
    if what == "truncate":
        f.write_bytes(f.read_bytes()[:10])
    elif what == "delete":
        f.unlink()
    else:
        zarr.open_array(str(out / "status"), mode="r+")[10:15] = 99
    again = []
    res = _prob(out=out, on_chunk=lambda done, total: again.append(done))
    assert len(again) == 1   # that chunk alone
    assert "1 chunk(s) on disk do not read back" in capsys.readouterr().err
    _same_as_memory(res, memory)


def test_a_nominal_map_never_replaces_a_streamed_store(tmp_path):
    out = tmp_path / "m.zarr"
    _prob(out=out, samples=6)
    with pytest.raises(InputError, match="streamed map's store"):
        maps.run_map(rpm=RPM, wob=WOB, settings=SHORT, out=out, progress=False)
    assert store.is_sample_store(out)


def test_restart_of_a_tuned_store_tunes_again(tmp_path):
    kw = dict(strategy="s1", rpm=[60.0, 140.0], wob=[150.0], samples=4,
              tune_options={"starts": 2})
    out = tmp_path / "t.zarr"
    with pytest.raises(maps.MapInterrupted, match="1 of 2 tuned points kept in"):
        _prob(out=out, on_chunk=_stop_after(1), **kw)   # after the first tuned point
    counted = []
    res = _prob(out=out, on_chunk=lambda d, t: counted.append(d), restart=True, seed=5, **kw)
    assert counted[:2] == [1, 2]   # both points tuned again, from the start
    assert res.dataset.attrs["seed"] == 5


def test_store_name_is_by_suffix():
    assert store.is_store("a/.zarr") and store.is_store("X.ZARR") and not store.is_store("x.nc")


def test_a_map_too_big_for_memory_is_pointed_at_a_store(monkeypatch):
    from stickslip.core import budget
    monkeypatch.setattr(budget, "available_memory", lambda: 200_000)   # 100 kB for the sweep
    with pytest.raises(InputError, match=r"samples: .* or stream it to a Zarr store \(--out"):
        _prob(samples=1000)


def test_streamed_map_on_an_executor_keeps_a_window_of_chunks(tmp_path, memory):
    """On an executor of 2 slots at most 2 x 2 chunks are submitted and unfinished at once
    (of 5), and the map is the same. (Each task first sleeps 50 ms, so none finishes while
    the first ones are submitted.)"""
    lock = threading.Lock()
    live, peak = [0], [0]

    class Counting(ThreadPoolExecutor):
        def submit(self, fn, *args, **kw):
            with lock:
                live[0] += 1
                peak[0] = max(peak[0], live[0])
            def slow(*a, **k):
                time.sleep(0.05)
                return fn(*a, **k)
            fut = super().submit(slow, *args, **kw)
            fut.add_done_callback(lambda f: _done())
            return fut

    def _done():
        with lock:
            live[0] -= 1

    with Counting(2) as ex:
        res = _prob(out=tmp_path / "m.zarr", executor=ex)
    assert peak[0] == 4
    _same_as_memory(res, memory)
