"""Benchmark: the same imposed-speed work on local threads vs a 2-process dask LocalCluster
(target: the cluster path within 25 % of the threads; the cluster's chunk
size chosen from this; a paper-style estimate of a 10^7-run study on 100 cluster cores).

Work: --runs runs (default 20 000) of the study's 2-DOF at imposed speed, the 10 x 10 grid
(40-160 RPM x 100-300 kN) repeated, from rest, the study's 200 s horizon with early exit,
prepared once (``core.simulation.prepare``). Each round, interleaved: ``run_cases(...,
workers=2)`` (numba threads in this process), then ``run_cases(..., executor=client,
chunk_size=c)`` for every --chunks c on a
``LocalCluster(n_workers=2, threads_per_worker=1, processes=True)``, and once with the
default chunk (stickslip.core.cluster.chunk_runs). Medians over --rounds rounds after one warm-up
(numba's cache loaded in every worker); each cluster result is checked bit-identical to the
threads'.

Model of the cluster's wall time: T(c) = (runs * cost + (runs / c) * overhead) / slots,
with cost the core-seconds of one run and overhead the core-seconds a chunk costs beyond
its runs (submission, (de)serialisation, scheduling, the result's return); fitted by least
squares to the medians T(c) against runs / c. The 10^7-run estimate on 100 cores applies
the same model (--chunk for the chunk size), and also states the bound if the scheduler
handled every chunk's overhead one after the other (a central scheduler: not divided by
the cores). The overhead is also measured alone: --rounds batches of 400 tasks of no runs
(``engine.run.run`` on an empty subset of the prepared cases, as the cluster path ships
a chunk: the composition, its records and case values, pickled).

    python benchmarks/bench_distributed.py
    python benchmarks/bench_distributed.py --runs 5000 --rounds 2 --chunks 50,500
"""
from __future__ import annotations

import argparse
import functools
import os
import statistics
import time

import numpy as np

EMPTY_TASKS = 400


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _same(a, b):
    """Two run_cases results equal: every named output (NaN where NaN) and the status."""
    return (a[0].keys() == b[0].keys()
            and all(np.array_equal(a[0][k], b[0][k], equal_nan=True) for k in a[0])
            and np.array_equal(a[1], b[1]))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--runs", type=int, default=20000)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--chunks", default="20,100,500,1000,2000",
                   help="chunk sizes of the cluster path (runs per task), comma-separated")
    p.add_argument("--study-runs", type=float, default=1e7)
    p.add_argument("--study-cores", type=int, default=100)
    p.add_argument("--chunk", type=int, default=None,
                   help="chunk size of the estimate (default stickslip.core.cluster.CHUNK_RUNS)")
    a = p.parse_args()
    from distributed import Client, LocalCluster

    from stickslip.core import cluster
    from stickslip.core.simulation import SimSettings, prepare, run_cases
    from stickslip.engine import run as R

    chunks = [int(c) for c in a.chunks.split(",")]
    slots = 2
    s = SimSettings()
    r, w = np.meshgrid(np.linspace(40.0, 160.0, 10), np.linspace(100.0, 300.0, 10))
    reps = -(-a.runs // 100)
    rpm, wob = np.tile(r.ravel(), reps)[:a.runs], np.tile(w.ravel(), reps)[:a.runs]
    cases = prepare(rpm, wob, settings=s)
    n = len(cases)
    (_, prep), = cases.groups  # one composition: the imposed-speed 2-DOF on RK4
    tol = (s.settle_tol, s.settle_hold, s.cycle_tol)
    warm = np.arange(min(200, n))
    t0 = time.perf_counter()
    lc = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
    client = Client(lc, set_as_default=False)
    startup = time.perf_counter() - t0
    try:
        # warm-up: numba's compiled code loaded here and in both workers
        run_cases(cases, s, todo=warm, workers=2)
        run_cases(cases, s, todo=warm, executor=client, chunk_size=50)
        auto = cluster.chunk_runs(n, client)
        sizes = {f"cluster c={c}": c for c in chunks}
        if auto not in chunks:
            sizes[f"cluster auto c={auto}"] = auto
        configs = ["threads", *sizes]
        times = {k: [] for k in configs}
        identical = True
        empty = []  # the overhead alone: tasks of no runs, the same path
        task = functools.partial(R.run, workers=1)
        jobs = [(prep.subset(np.arange(0)), tol)] * EMPTY_TASKS
        for _ in range(a.rounds):
            t, _ = _timed(lambda: list(cluster.as_finished(client, task, jobs)))
            empty.append(t * slots / EMPTY_TASKS)
            t, ref = _timed(lambda: run_cases(cases, s, workers=2))
            times["threads"].append(t)
            for k, c in sizes.items():
                t, got = _timed(lambda c=c: run_cases(cases, s, executor=client,
                                                          chunk_size=c))
                times[k].append(t)
                identical &= _same(got, ref)
    finally:
        client.close()
        lc.close()

    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"{n} imposed-speed runs of the study's 2-DOF (200 s, from rest), {os.cpu_count()} "
          f"cores, load {os.getloadavg()[0]:.2f}; medians of {a.rounds} rounds; LocalCluster "
          f"start {startup:.1f} s (not in the times)")
    print(f"{'path':>22} {'chunk':>6} {'chunks':>7} {'time [s]':>9} {'runs/s':>8} "
          f"{'vs threads':>10}")
    for k in configs:
        c = sizes.get(k)
        print(f"{k:>22} {c or '-':>6} {(-(-n // c)) if c else '-':>7} {med[k]:9.2f} "
              f"{n / med[k]:8.0f} {med[k] / med['threads']:9.2f}x")
    print(f"cluster results bit-identical to the threads': {identical}")

    # fit T(c) = A + B * (n / c): A = n * cost / slots, B = overhead / slots
    x = np.array([n / c for c in sizes.values()], float)
    y = np.array([med[k] for k in sizes], float)
    B, A = np.polyfit(x, y, 1)
    cost, overhead = A * slots / n, B * slots
    thread_cost = med["threads"] * slots / n
    print(f"fit over the chunk sizes: per-run cost {cost * 1e3:.3f} ms (core-seconds; "
          f"threads: {thread_cost * 1e3:.3f} ms), per-chunk overhead {overhead * 1e3:.2f} ms")
    print(f"measured alone ({EMPTY_TASKS} tasks of no runs): per-chunk overhead "
          f"{statistics.median(empty) * 1e3:.2f} ms (core-seconds; rounds: "
          + ", ".join(f"{e * 1e3:.2f}" for e in empty) + ")")
    c = a.chunk or cluster.CHUNK_RUNS
    N, cores = a.study_runs, a.study_cores
    n_chunks = N / c
    compute = N * cost / cores
    spread = n_chunks * overhead / cores
    serial = n_chunks * overhead
    print(f"estimate, {N:.3g} runs on {cores} cores in chunks of {c} ({n_chunks:.3g} chunks): "
          f"T = runs*cost/cores + chunks*overhead/cores = {compute:.0f} s + {spread:.1f} s = "
          f"{(compute + spread) / 60:.1f} min; if a central scheduler took every chunk's "
          f"overhead in turn: about max(runs*cost/cores, chunks*overhead) = "
          f"{max(compute, serial) / 60:.1f} min (chunks*overhead = {serial:.0f} s)")


if __name__ == "__main__":
    main()
