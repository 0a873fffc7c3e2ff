"""The executor path of the run loop on a real dask.distributed LocalCluster (2 worker
processes, one thread each) and on a thread pool: every chunk out at once, handled as it
finishes, results bit-identical to the local run; a worker killed mid-run loses nothing
and counts nothing twice; the map's checkpoint resumes on the cluster to the same file;
the CLI's --cluster / --scheduler."""
import os
import re
import signal
import socket
from concurrent.futures import ThreadPoolExecutor

import numpy as np

import pytest

distributed = pytest.importorskip("distributed")

from stickslip import cli  # noqa: E402
from stickslip.core import cluster  # noqa: E402
from stickslip.sweeps.maps import MapInterrupted, run_map  # noqa: E402
from stickslip.core.simulation import SimSettings, prepare, run_cases  # noqa: E402

# a 10 x 10 grid of the study's 2-DOF at imposed speed, most of it in stick-slip
RPM = np.linspace(40.0, 160.0, 10)
WOB = np.linspace(100.0, 300.0, 10)
SHORT = SimSettings(duration=40.0, window_start=20.0)

pytestmark = pytest.mark.cluster


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as lc, \
            distributed.Client(lc, set_as_default=False) as c:  # as the CLI's: not dask's default
        yield c


@pytest.fixture
def cluster_default(client):
    """A client of the same cluster that is dask's default scheduler (a user's usual
    Client(...)): xarray then locks its writes through the cluster unless told not to."""
    with distributed.Client(client.scheduler.address) as c:
        yield c


def _cases(settings=SHORT):
    r, w = np.meshgrid(RPM, WOB)
    return prepare(r.ravel(), w.ravel(), settings=settings)


def _same_out(a, b):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])  # bit for bit (NaN where both are NaN)


def _same(a, b):
    """Two run_cases results ``(out, status, metrics)`` are the same, bit for bit."""
    _same_out(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[2].keys() == b[2].keys()
    for k in a[2]:
        np.testing.assert_array_equal(a[2][k], b[2][k])


def _run(executor, todo=None, chunk_size=None, settings=SHORT):
    cases = _cases(settings)
    seen = []
    res = run_cases(cases, settings, todo=todo, chunk_size=chunk_size,
                    on_chunk=lambda idx, m: seen.append((idx.copy(), m)), executor=executor)
    return res, seen


def _once_each(seen, todo):
    got = np.sort(np.concatenate([idx for idx, _ in seen]))
    np.testing.assert_array_equal(got, np.sort(todo))  # every case once, none twice


@pytest.mark.parametrize("kind", ["threads", "cluster"])
@pytest.mark.slow
def test_executor_results_bit_identical_and_chunks_reported_once(kind, client):
    local = run_cases(_cases(), SHORT, workers=2)
    assert np.any(local[2]["sss"] > SHORT.stable_tol)  # stick-slip cases among them
    if kind == "threads":
        with ThreadPoolExecutor(2) as ex:
            res, seen = _run(ex)
    else:
        res, seen = _run(client)
    _same(res, local)
    # the default chunk: 100 cases on 2 slots, CHUNKS_PER_SLOT chunks each
    assert len(seen) == 2 * cluster.CHUNKS_PER_SLOT
    _once_each(seen, np.arange(100))
    for idx, m in seen:  # each chunk's metrics are its own cases'
        np.testing.assert_array_equal(m["sss"], local[2]["sss"][idx])


def test_cluster_runs_a_subset_in_small_chunks(client):
    todo = np.arange(3, 100, 2)
    local = run_cases(_cases(), SHORT, todo=todo, workers=2)
    res, seen = _run(client, todo=todo, chunk_size=7)
    _same_out(res[0], local[0])
    np.testing.assert_array_equal(res[1], local[1])
    assert local[2] is None
    assert res[2] is None and len(seen) == 7  # 49 cases in chunks of 7
    _once_each(seen, todo)


@pytest.mark.slow
def test_worker_killed_mid_run_loses_nothing_and_counts_nothing_twice(client):
    # every case to its horizon (no early exit): ~60 ms a chunk, so the other chunks are
    # still running when the first one reports (with the early exits a chunk of the study's
    # cases takes ~2 ms, about the scheduler's own latency)
    long = SimSettings(duration=2000.0, window_start=1000.0, early_exit=False)
    cases = _cases(long)
    local = run_cases(cases, long, workers=2)
    killed = []

    def on_chunk(idx, m):
        seen.append(idx.copy())
        if killed:
            return
        busy = {w: k for w, k in client.processing().items() if k}
        assert busy  # the other chunks are still running: kill a worker in the middle
        addr = sorted(busy)[0]
        killed.append((addr, len(busy[addr])))
        pid = client.run(os.getpid, workers=[addr])[addr]
        os.kill(pid, signal.SIGKILL)  # the worker process dies at once, its chunk unfinished

    seen = []
    res = run_cases(cases, long, chunk_size=4, on_chunk=on_chunk, executor=client)
    _same(res, local)
    _once_each([(i, None) for i in seen], np.arange(100))
    assert len(seen) == 25
    addr, tasks = killed[0]
    assert tasks >= 1
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it, under a new address
    assert addr not in client.scheduler_info()["workers"]


def test_map_interrupted_and_resumed_on_the_cluster_writes_the_same_file(cluster_default,
                                                                         tmp_path):
    client = cluster_default
    ref = tmp_path / "local.nc"
    run_map(rpm=RPM, wob=WOB, settings=SHORT, out=ref, workers=2, progress=False)
    out = tmp_path / "cluster.nc"
    calls = []

    def stop(done, total):
        calls.append(done)
        if len(calls) == 3:
            raise KeyboardInterrupt

    with pytest.raises(MapInterrupted):
        run_map(rpm=RPM, wob=WOB, settings=SHORT, out=out, executor=client, chunk_size=10,
                on_chunk=stop, progress=False)
    assert calls == [10, 20, 30] and not out.exists()
    assert (tmp_path / "cluster.nc.ckpt").exists()
    resumed = []
    run_map(rpm=RPM, wob=WOB, settings=SHORT, out=out, executor=client, chunk_size=10,
            on_chunk=lambda done, total: resumed.append(done), progress=False)
    assert resumed == [40, 50, 60, 70, 80, 90, 100]  # only the 70 cases left, once each
    assert out.read_bytes() == ref.read_bytes()
    assert not (tmp_path / "cluster.nc.ckpt").exists()


def test_tuned_map_on_the_cluster_equals_local(client):
    # tune_grid's cost function runs every poll's batch through run_cases's executor path
    kw = dict(rpm=[60.0, 120.0], wob=[200.0], settings=SHORT, progress=False,
              tune_options={"starts": 2, "max_evals": 40})
    local = run_map("s2", workers=2, **kw)
    dist = run_map("s2", executor=client, **kw)
    assert dist.identical(local)
    assert np.all(np.asarray(local["evaluations"]) > 2)


# --- the CLI ----------------------------------------------------------------------------------
def _one_line_exit_2(capsys, argv):
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    assert e.value.code == 2
    return _err(capsys)


def _err(capsys):
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


@pytest.mark.parametrize("bad", ["local:0", "local:x", "other:2", "local:", "local:-1"])
def test_bad_cluster_value_one_line_exit_2(bad, capsys):
    assert cli.main(["map", "--rpm", "80:80:1", "--wob", "200:200:1", "--cluster", bad]) == 2
    err = _err(capsys)
    assert "--cluster must be local:N with N >= 1" in err


def test_a_cluster_beyond_the_machine_is_refused_before_it_starts(capsys, monkeypatch):
    """local:100000 once started spawning; now bound by the cores and the memory (one
    ~300 MB worker process each within half the available memory)."""
    import os
    from stickslip.core import budget, cluster
    assert cluster.max_local_workers() == min(os.cpu_count(), int(
        budget.MEMORY_SHARE * budget.available_memory() // cluster.WORKER_BYTES))
    assert cli.main(["map", "--rpm", "80:80:1", "--wob", "200:200:1", "--cluster",
                     "local:100000"]) == 2
    err = _err(capsys)
    assert f"runs at most {cluster.max_local_workers()} worker processes" in err
    # memory binds when it is short: 1 GB available holds one worker in its half
    monkeypatch.setattr(budget, "available_memory", lambda: 1_000_000_000)
    assert cluster.max_local_workers() == 1
    assert cli.main(["map", "--rpm", "80:80:1", "--wob", "200:200:1", "--cluster",
                     "local:2"]) == 2
    assert "runs at most 1 worker processes" in _err(capsys)


def test_a_scheduler_address_that_answers_as_something_else_fails_in_seconds(tmp_path):
    """An HTTP server (the dashboard's port is a plausible mistake) kept dask's client waiting
    for over 60 s despite its 5 s connect timeout."""
    import http.server
    import subprocess
    import sys
    import threading
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        addr = f"tcp://127.0.0.1:{server.server_address[1]}"
        p = subprocess.run([sys.executable, "-m", "stickslip.cli", "map", "--scheduler", addr,
                            "--rpm", "80:80:1", "--wob", "200:200:1"], capture_output=True,
                           text=True, timeout=60, cwd=tmp_path)
    finally:
        server.shutdown()
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
    assert f"{addr} accepts connections but is not a dask scheduler" in p.stderr


def test_scheduler_and_cluster_exclude_each_other(capsys):
    err = _one_line_exit_2(capsys, ["map", "--scheduler", "tcp://127.0.0.1:1",
                                    "--cluster", "local:2"])
    assert "not allowed with argument" in err


@pytest.mark.slow
def test_unreachable_scheduler_one_line_exit_2(capsys):
    with socket.socket() as s:  # a port nobody listens on: bound, then closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert cli.main(["map", "--rpm", "80:80:1", "--wob", "200:200:1", "--duration", "40",
                     "--window-start", "20", "--scheduler", f"tcp://127.0.0.1:{port}"]) == 2
    err = _err(capsys)
    assert f"--scheduler: cannot reach a dask scheduler at tcp://127.0.0.1:{port} within 5 s" in err


@pytest.mark.parametrize("address", ["nonsense", "tcp://[::1"])
def test_malformed_scheduler_address_one_line_exit_2(address, capsys):
    assert cli.main(["map", "--rpm", "80:80:1", "--wob", "200:200:1",
                     "--scheduler", address]) == 2
    assert f"--scheduler: {address!r} is not a scheduler address such as tcp://HOST:8786" \
        in _err(capsys)


@pytest.mark.parametrize("option", [["--cluster", "local:2"], ["--scheduler", "tcp://h:1"]])
def test_without_distributed_the_options_say_how_to_install(option, capsys, monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "distributed", None)  # import fails
    assert cli.main(["map", "--rpm", "80:80:1", "--wob", "200:200:1", *option]) == 2
    err = _err(capsys)
    assert f"{option[0]} needs dask.distributed: pip install 'stickslip[distributed]'" in err


@pytest.mark.slow
def test_cli_map_on_a_local_cluster_equals_threads(capsys):
    import json
    argv = ["map", "--rpm", "40:160:4", "--wob", "100:300:3", "--duration", "40",
            "--window-start", "20", "--json"]
    assert cli.main(argv + ["--workers", "2"]) == 0
    local = json.loads(capsys.readouterr().out)
    assert cli.main(argv + ["--cluster", "local:2"]) == 0
    got = capsys.readouterr()
    assert json.loads(got.out) == local
    assert re.search(r"^dask dashboard: http://127\.0\.0\.1:\d+/status$", got.err, re.M)


def test_cli_map_on_a_running_scheduler_equals_threads(client, capsys, tmp_path):
    import json
    argv = ["map", "--rpm", "40:160:3", "--wob", "100:300:3", "--duration", "40",
            "--window-start", "20", "--json"]
    assert cli.main(argv + ["--workers", "2"]) == 0
    local = json.loads(capsys.readouterr().out)
    assert cli.main(argv + ["--scheduler", client.scheduler.address]) == 0
    got = capsys.readouterr()
    assert json.loads(got.out) == local
    # the dashboard's address, where the workers can be watched, on stderr
    assert f"dask dashboard: {client.dashboard_link}\n" in got.err
    assert len(client.scheduler_info()["workers"]) == 2  # the cluster is left running


@pytest.mark.slow
def test_cli_compare_on_a_local_cluster_equals_threads(capsys):
    import json
    argv = ["compare", "--strategies", "imposed", "--rpm", "40:160:3", "--wob", "100:300:2",
            "--duration", "40", "--window-start", "20", "--json"]
    assert cli.main(argv + ["--workers", "2"]) == 0
    local = json.loads(capsys.readouterr().out)
    assert cli.main(argv + ["--cluster", "local:2"]) == 0
    assert json.loads(capsys.readouterr().out) == local


def test_reproduce_refuses_a_bad_cluster_before_writing(tmp_path, capsys):
    out = tmp_path / "results"
    assert cli.main(["reproduce", "--quick", "--out", str(out), "--cluster", "local:0"]) == 2
    assert "--cluster must be local:N" in _err(capsys)
    assert not out.exists()


def test_recorded_batch_on_the_cluster_equals_local(client):
    from stickslip.models.parameters import Parameters
    from stickslip.core.simulation import run_batch
    kw = dict(rpm=[50.0, 80.0, 120.0], wob=[250.0, 200.0, 150.0], settings=SHORT, record=True,
              sample_interval=0.05, params=Parameters())
    local = run_batch(workers=2, **kw)
    dist = run_batch(executor=client, **kw)
    assert local.rec.shape == dist.rec.shape and local.rec.shape[:2] == (3, local.t.size)
    np.testing.assert_array_equal(dist.rec, local.rec)
    _same_out(dist.out, local.out)
    np.testing.assert_array_equal(dist.status, local.status)


def test_a_thread_pool_never_imports_distributed():
    import subprocess
    import sys
    code = ("import sys\nfrom concurrent.futures import ThreadPoolExecutor\n"
            "from stickslip import cluster\n"
            "with ThreadPoolExecutor(2) as ex:\n"
            "    assert not cluster.is_dask_client(ex)\n"
            "    got = sorted(cluster.as_finished(ex, pow, [(2, 3), (3, 2), (5, 1)]))\n"
            "assert got == [(0, 8), (1, 9), (2, 5)], got\n"
            "assert 'distributed' not in sys.modules\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


UNCERTAIN = os.path.join(os.path.dirname(__file__), os.pardir, "examples", "study_uncertain.toml")


@pytest.mark.parametrize("argv", [
    ["map", "--rpm", "40:160:3", "--wob", "100:300:2", "--samples", "12", "--seed", "3"],
    ["sensitivity", "--rpm", "60", "--wob", "100", "--samples", "8", "--seed", "2"],
    ["tune", "--strategy", "s1", "--rpm", "60", "--wob", "245", "--samples", "3",
     "--starts", "2"],
], ids=["probabilistic-map", "sensitivity", "robust-tune"])
@pytest.mark.slow
def test_cli_sampled_sweeps_on_a_running_scheduler_equal_threads(argv, client, capsys):
    """The sweeps of many sampled models (probabilistic map, Sobol' indices, robust tuning)
    on the cluster give the same JSON as on local threads."""
    import json
    argv = argv + ["--config", UNCERTAIN, "--duration", "40", "--window-start", "20", "--json"]
    assert cli.main(argv + ["--workers", "2"]) == 0
    local = json.loads(capsys.readouterr().out)
    assert cli.main(argv + ["--scheduler", client.scheduler.address]) == 0
    got = capsys.readouterr()
    assert json.loads(got.out) == local
    # the dashboard's address, where the workers can be watched, on stderr
    assert f"dask dashboard: {client.dashboard_link}\n" in got.err


@pytest.mark.slow
def test_streamed_map_loses_no_chunk_to_a_killed_worker(client, tmp_path, monkeypatch):
    """A probabilistic map streamed to a Zarr store on the cluster (a window of chunks in
    flight): a busy worker killed after the first chunk is written; every chunk ends in the
    store once, and the numbers are the threads' in-memory map's."""
    from stickslip.models import uncertainty as U
    from stickslip.models.parameters import Parameters
    from stickslip.sweeps import store
    monkeypatch.setattr(store, "CHUNK_RUNS", 40)   # 4 samples x 10 points a chunk: 6 chunks
    table = {"bit_rock.b0": {"dist": "normal", "mean": 5671.0, "std": 500.0, "low": 1000.0},
             "string.damping_ratio": {"dist": "uniform", "low": 0.15, "high": 0.35}}
    long = SimSettings(duration=2000.0, window_start=1000.0, early_exit=False)  # ~0.5 s a chunk
    kw = dict(rpm=RPM[:5], wob=WOB[:2], settings=long, samples=24, seed=4, progress=False,
              uncertainty=U.from_dict(table, Parameters()))
    ref = run_map(keep_samples=True, workers=2, **kw)
    killed, seen = [], []

    def on_chunk(done, total):
        seen.append(done)
        if killed:
            return
        busy = {w: k for w, k in client.processing().items() if k}
        assert busy   # the window keeps the other slot's chunks running
        addr = sorted(busy)[0]
        killed.append(addr)
        os.kill(client.run(os.getpid, workers=[addr])[addr], signal.SIGKILL)

    res = run_map(out=tmp_path / "m.zarr", executor=client, on_chunk=on_chunk, **kw)
    assert killed and seen == [40, 80, 120, 160, 200, 240]
    np.testing.assert_array_equal(res["sss"], ref["sss"])
    np.testing.assert_array_equal(res["status"], ref["status"].astype(str))
    for k in ("probability", "sss_mean", "sss_q50", "samples_counted"):
        np.testing.assert_array_equal(res[k], ref[k])
    client.wait_for_workers(2, timeout=60)
