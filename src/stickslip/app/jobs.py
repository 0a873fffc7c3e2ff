"""Background maps for the page: one separate process per map, cancellable.

A map runs in its own (spawned) process, so the server's threads and its compiled engine
are never shared with it and the page stays responsive. The process reports progress after
every chunk (``run_map``'s ``on_chunk``) and stops there when asked (the callback raises);
a tuned point can take a while, so a process that has not stopped after ``GRACE`` seconds
is terminated. Jobs belong to a page session: a new map replaces the session's old one,
closing the tab (a beacon) cancels it, and so does a session that has not polled for
``idle_timeout`` seconds (a tab that died without the beacon).
"""
from __future__ import annotations

import multiprocessing as mp
import queue
import threading
import time
import uuid
from pathlib import Path

GRACE = 3.0


class _Cancelled(Exception):
    pass


def _worker(kwargs: dict, out: str, q, cancel) -> None:  # runs in the child process
    from .. import validation as v
    from ..sweeps.maps import run_map

    def on_chunk(done, total):
        q.put(("progress", done, total))
        if cancel.is_set():
            raise _Cancelled

    try:
        n = kwargs["rpm"].size * kwargs["wob"].size
        run_map(**kwargs, out=out, checkpoint=False, progress=False, on_chunk=on_chunk,
                chunk_size=max(4, n // 50))
        q.put(("done",))
    except _Cancelled:
        q.put(("cancelled",))
    except v.InputError as e:
        q.put(("error", v.one_line(e)))
    except BaseException as e:  # anything else: one line to the page, never a traceback
        q.put(("error", f"the map failed: {type(e).__name__}: {v.one_line(e)}"))


class MapJob:
    """One map in a child process: ``state`` is running, done, cancelled or failed."""

    def __init__(self, kwargs: dict, workdir: Path):
        ctx = mp.get_context("spawn")
        self.total = int(kwargs["rpm"].size * kwargs["wob"].size)
        self.done = 0
        self.state = "running"
        self.message = ""
        self.out = Path(workdir) / f"map_{uuid.uuid4().hex}.nc"
        self.started = time.monotonic()
        self._q = ctx.Queue()
        self._cancel = ctx.Event()
        self._proc = ctx.Process(target=_worker, args=(kwargs, str(self.out), self._q,
                                                       self._cancel), daemon=True)
        self._proc.start()

    def poll(self) -> "MapJob":
        """Take in the child's reports; notice a child that died without one."""
        while True:
            try:
                msg = self._q.get_nowait()
            except (queue.Empty, OSError, ValueError):
                break
            if msg[0] == "progress":
                self.done = msg[1]
            elif self.state == "running":
                self.state = {"done": "done", "cancelled": "cancelled", "error": "failed"}[msg[0]]
                self.message = msg[1] if len(msg) > 1 else ""
        if self.state == "running" and not self._proc.is_alive():
            time.sleep(0.05)  # a last report may still be in the pipe
            if self._q.empty():
                self.state = "failed"
                self.message = f"the map process ended unexpectedly (exit {self._proc.exitcode})"
            else:
                return self.poll()
        return self

    def cancel(self) -> None:
        """Stop at the next chunk; terminate the process if it has not stopped in GRACE s."""
        if self.state == "running":
            self.state = "cancelled"
            self.message = f"cancelled after {self.done} of {self.total} points"
        self._cancel.set()
        threading.Thread(target=self._reap, daemon=True).start()

    def _reap(self) -> None:
        self._proc.join(GRACE)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(GRACE)
        self.out.unlink(missing_ok=True)

    @property
    def alive(self) -> bool:
        return self._proc.is_alive()


class Jobs:
    """The map jobs of every page session (at most one each)."""

    def __init__(self, workdir: Path, idle_timeout: float = 90.0):
        self.workdir = Path(workdir)
        self.idle_timeout = idle_timeout
        self._jobs: dict[str, MapJob] = {}
        self._all: list[MapJob] = []  # every job started, for alive()
        self._seen: dict[str, float] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        threading.Thread(target=self._watch, daemon=True).start()

    def start(self, session: str, kwargs: dict) -> MapJob:
        with self._lock:
            old = self._jobs.pop(session, None)
            if old is not None:
                old.cancel()
            job = self._jobs[session] = MapJob(kwargs, self.workdir)
            recent = self._all[-20:]  # finished jobs kept for states(); live ones always
            self._all = [j for j in self._all if j.alive or j in recent] + [job]
            self._seen[session] = time.monotonic()
        return job

    def get(self, session: str) -> MapJob | None:
        with self._lock:
            self._seen[session] = time.monotonic()
            job = self._jobs.get(session)
        return None if job is None else job.poll()

    def cancel(self, session: str) -> MapJob | None:
        with self._lock:
            job = self._jobs.get(session)
        if job is not None:
            job.cancel()
        return job

    def close(self, session: str) -> None:
        """The page is gone: stop its work and forget it."""
        with self._lock:
            job = self._jobs.pop(session, None)
            self._seen.pop(session, None)
        if job is not None:
            job.cancel()

    def running(self) -> int:
        with self._lock:
            jobs = list(self._jobs.values())
        return sum(j.poll().state == "running" for j in jobs)

    def alive(self) -> int:
        """Map processes still alive (a cancelled one lives until it reaches its next chunk)."""
        with self._lock:
            jobs = list(self._all)
        return sum(j.alive for j in jobs)

    def states(self) -> list[str]:
        """The state of every job started, oldest first (running, done, cancelled, failed)."""
        with self._lock:
            jobs = list(self._all)
        return [j.poll().state for j in jobs]

    def _watch(self) -> None:
        while not self._stop.wait(min(2.0, self.idle_timeout / 2)):
            now = time.monotonic()
            with self._lock:
                idle = [s for s, t in self._seen.items() if now - t > self.idle_timeout]
            for s in idle:
                self.close(s)

    def shutdown(self) -> None:
        self._stop.set()
        with self._lock:
            sessions = list(self._jobs)
        for s in sessions:
            self.close(s)
