"""Batches on an executor: a ``concurrent.futures.Executor`` or a dask.distributed ``Client``.

:func:`as_finished` submits every chunk at once and hands each result back as it finishes
(the run loop, :func:`stickslip.core.simulation.run_cases`, uses it); :func:`start` connects to a
running scheduler or starts a ``LocalCluster`` (the CLI's ``--scheduler`` / ``--cluster``).
dask.distributed is optional (``pip install 'stickslip[distributed]'``): nothing here
imports it unless a cluster is asked for.
"""
from __future__ import annotations

import concurrent.futures as cf
import logging
import math
import os
import sys
from contextlib import contextmanager

from .. import validation as v

# runs per chunk sent to an executor, at most (fewer when the batch is small: every slot
# gets CHUNKS_PER_SLOT chunks). Chosen from benchmarks/bench_distributed.py (docs/choices.md,
# "Running on a cluster")
CHUNK_RUNS = 1000
CHUNKS_PER_SLOT = 4
# seconds to reach a scheduler before --scheduler gives up
CONNECT_TIMEOUT = 5.0
INSTALL = "pip install 'stickslip[distributed]'"


def is_dask_client(executor) -> bool:
    """Whether ``executor`` is a dask.distributed Client (without importing distributed: if
    it is not imported, nothing can be one of its clients)."""
    dist = sys.modules.get("distributed")
    return dist is not None and isinstance(executor, dist.Client)


def slots(executor) -> int:
    """Tasks the executor runs at once: a cluster's worker threads, a pool's workers."""
    if is_dask_client(executor):
        return max(1, sum(executor.nthreads().values()))
    return int(getattr(executor, "_max_workers", 0) or os.cpu_count() or 1)


def chunk_runs(n: int, executor) -> int:
    """The default chunk of ``n`` runs on ``executor``: CHUNK_RUNS, or fewer so that every
    slot gets CHUNKS_PER_SLOT chunks (cases end early at different times)."""
    return max(1, min(CHUNK_RUNS, math.ceil(n / (CHUNKS_PER_SLOT * slots(executor)))))


def as_finished(executor, fn, jobs, window=None):
    """Submit ``fn(*args)`` for every ``args`` of ``jobs``; yield ``(j, result)`` (j the
    job's position) as each finishes, every job exactly once. ``window``: at most this many
    jobs submitted and unfinished at once, the next taken from ``jobs`` as one finishes (a
    sweep's memory stays bounded: ``jobs`` may be a generator); None: all at once.

    A dask Client: ``pure=False`` (no hashing of the rows; two equal chunks are two tasks)
    and no ``retries``: the engine is deterministic, so a task that raised would raise
    again; a worker that dies mid-task is the scheduler's business (it reruns the task on
    another worker, up to its ``allowed-failures``) and the future finishes once either way.
    Any other executor with ``submit``: its futures as they finish if they are
    ``concurrent.futures`` ones, else in order. On an error or an interrupt the unfinished
    jobs are cancelled."""
    jobs = enumerate(jobs)
    window = math.inf if window is None else max(1, int(window))
    if is_dask_client(executor):
        yield from _dask_finished(executor, fn, jobs, window)
        return
    live = {}   # future -> position

    def fill():
        while len(live) < window:
            nxt = next(jobs, None)
            if nxt is None:
                return
            live[executor.submit(fn, *nxt[1])] = nxt[0]

    try:
        fill()
        while live:
            if all(isinstance(f, cf.Future) for f in live):
                finished = cf.wait(live, return_when=cf.FIRST_COMPLETED).done
            else:
                finished = [next(iter(live))]
            for f in sorted(finished, key=live.get):
                j = live.pop(f)
                yield j, f.result()
            fill()
    finally:
        for f in live:
            f.cancel()  # a no-op on finished or running ones


def _dask_finished(client, fn, jobs, window):
    from distributed import as_completed
    live = {}   # key -> (position, future)

    def submit():
        nxt = next(jobs, None)
        if nxt is None:
            return None
        f = client.submit(fn, *nxt[1], pure=False)
        live[f.key] = (nxt[0], f)
        return f

    first = []
    while len(first) < window and (f := submit()) is not None:
        first.append(f)
    # this client's loop: it need not be the default client
    done = as_completed(first, loop=client.loop, with_results=True)
    try:
        for f, result in done:
            j = live.pop(f.key)[0]
            nxt = submit()
            if nxt is not None:
                done.add(nxt)
            yield j, result
    finally:
        client.cancel([f for _, f in live.values()])


# --- the CLI's clusters -------------------------------------------------------------------------
#: a local worker process's memory once it has run a map (measured 201 MB RSS), rounded up
WORKER_BYTES = 300e6


def max_local_workers() -> int:
    """The most worker processes a local cluster may have here: one a core (the engine is
    bound by arithmetic: more processes than cores only share them) and no more than the
    sweep's share of the available memory holds (core.budget)."""
    from .budget import MEMORY_SHARE, available_memory
    n = os.cpu_count() or 1
    mem = available_memory()
    if mem is not None:
        n = min(n, max(1, int(MEMORY_SHARE * mem // WORKER_BYTES)))
    return n


def parse_cluster(text: str) -> int:
    """``local:N`` (1 <= N <= :func:`max_local_workers` worker processes) -> N."""
    kind, _, n = str(text).partition(":")
    if kind != "local" or not n.strip().isdigit() or int(n) < 1:
        raise v.InputError(f"--cluster must be local:N with N >= 1 worker processes, got "
                           f"{text!r}")
    most = max_local_workers()
    if int(n) > most:
        raise v.InputError(f"--cluster local:{int(n)}: this machine runs at most {most} worker "
                           f"processes ({os.cpu_count()} cores, ~{WORKER_BYTES / 1e6:.0f} MB "
                           "each within half the available memory); use a scheduler "
                           "(--scheduler) for more")
    return int(n)


def _require_distributed(option: str):
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise v.InputError(f"{option} needs dask.distributed: {INSTALL}") from None


def _probe(scheduler: str, timeout: float):
    """Refuse, within ``timeout`` s, a TCP address that accepts connections but is no dask
    scheduler (e.g. its dashboard's HTTP port): a scheduler writes its handshake as soon as
    it accepts, an HTTP server waits for a request, and dask's client would wait for ever.
    Other protocols (tls, ucx, inproc) are left to dask."""
    import socket
    from distributed.comm.addressing import parse_address, parse_host_port
    try:
        scheme, loc = parse_address(scheduler)
        if scheme != "tcp":
            return
        host, port = parse_host_port(loc)
    except (ValueError, TypeError):
        return  # dask's own message names what is wrong with the address
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            sock.settimeout(timeout)
            first = sock.recv(16)
    except socket.timeout:
        first = None
    except OSError:
        return  # unreachable: dask's connect says so, after its timeout
    if first is None or not first or first[:4] == b"HTTP":
        raise v.InputError(f"--scheduler: {scheduler} accepts connections but is not a dask "
                           f"scheduler (no handshake within {timeout:g} s; a scheduler "
                           "listens on port 8786 by default, its dashboard on 8787)")


@contextmanager
def start(scheduler: str | None = None, cluster: str | None = None,
          timeout: float = CONNECT_TIMEOUT):
    """A dask Client for ``scheduler`` (an address of a running scheduler) or ``cluster``
    (``local:N``: a LocalCluster of N worker processes of one thread each, closed at the end,
    also on an interrupt); None if neither. An unreachable scheduler is an InputError after
    ``timeout`` seconds."""
    if scheduler is None and cluster is None:
        yield None
        return
    if scheduler is not None and cluster is not None:
        raise v.InputError("--scheduler and --cluster exclude each other; give one")
    n = parse_cluster(cluster) if cluster is not None else None
    _require_distributed("--cluster" if cluster is not None else "--scheduler")
    from distributed import Client, LocalCluster

    local = None
    if n is not None:
        # its workers' warnings (e.g. a task cancelled by Ctrl-C) are not the user's
        local = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                             dashboard_address=":0", silence_logs=logging.ERROR)
        client = Client(local, set_as_default=False)
    else:
        _probe(scheduler, timeout)
        try:
            client = Client(scheduler, timeout=timeout, set_as_default=False)
        except (ValueError, TypeError) as e:  # not an address at all
            raise v.InputError(f"--scheduler: {scheduler!r} is not a scheduler address such "
                               f"as tcp://HOST:8786 ({v.one_line(e)})") from None
        except (OSError, TimeoutError) as e:
            raise v.InputError(f"--scheduler: cannot reach a dask scheduler at {scheduler} "
                               f"within {timeout:g} s ({v.one_line(e)})") from None
    try:
        yield client
    finally:
        client.close()
        if local is not None:
            local.close()
