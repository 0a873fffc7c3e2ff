"""What a sweep will cost, checked before it starts: refuse what cannot fit in memory.

A sweep keeps a few hundred bytes per point for its whole duration (engine rows, outputs,
per-point records, the checkpoint and the dataset), so a grid that passes validation can
still exhaust the machine's memory hours into the run. :func:`check_memory` compares an
estimate with the memory available *now* (``MemAvailable`` of ``/proc/meminfo``, else
``os.sysconf``), of which a sweep may use ``MEMORY_SHARE``, and refuses with both numbers
in the message. Time is only estimated (for that message): a long sweep that fits is not
refused, its progress line shows the remaining time as it runs (docs/choices.md, Maps).

The per-point figures were measured with ``tracemalloc`` (peak) and cross-checked with
``getrusage`` (growth of the resident set) on 200 x 200 and 400 x 400 grids, then rounded up:

=========================  =================================  ===============
sweep                      measured peak                      used here
=========================  =================================  ===============
nonlinear map              740 B/point, 990 with checkpoint   ``"map"`` 1000
                           (RSS growth 830 without)
linear map                 563 B/point (RSS 585)              ``"linear"`` 600
simulate_batch, no record  568 B/point                        ``"batch"`` 600
tuning (cache of every     840-990 B per evaluation (S1, S4)  1300 x max_evals
simulation of a point)     + 288 B since a record holds the   per point
                           four window scores (getsizeof)
=========================  =================================  ===============
"""
from __future__ import annotations

import os

from .. import validation as v

#: peak bytes per point of each kind of sweep (measured, see the module docstring)
BYTES_PER_POINT = {"map": 1000, "linear": 600, "batch": 600}
#: bytes per cached tuning evaluation; a point keeps at most ``max_evals`` of them
BYTES_PER_EVALUATION = 1300
#: share of the available memory one sweep may use: the rest is left to the other
#: processes and to the allocator's fragmentation, and MemAvailable itself is an estimate
MEMORY_SHARE = 0.5
#: seconds per RK4 step of one case on one core, early exit off: benchmarks/bench_engine.py
#: a linear map's peak bytes per squared state (m states): its Jacobians, their central
#: differences, the set-up's spectra and eigenvectors (complex); measured 575 B on a
#: 1000-element string (2002 states: 2.3 GB above the process's own), rounded up
LINEAR_BYTES_PER_STATE2 = 600
#: measured 2.0-2.2 ms per 10^4-step run (docs/performance.md), rounded up
SECONDS_PER_STEP = 0.25e-6
#: an error-controlled stepper's steps per longest step (dt_max) of the horizon: 1.43
#: measured at stick-slip on the 3,337 m string (14,314 steps over 200 s at 20 ms), rounded
#: up
ADAPTIVE_STEPS = 2.0
#: a step's cost per state [s] on a long string (2.3 us a step of the 210-state 5 km chain
#: on RODAS3), rounded up
SECONDS_PER_STATE_STEP = 1.2e-8


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation now, or None if it cannot be told."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def fmt_bytes(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def fmt_seconds(s: float) -> str:
    for unit, size in (("years", 365.25 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if s >= size:
            return f"{s / size:.3g} {unit}"
    return f"{s:.2g} s"


def run_seconds(points: int, steps_per_point: float, threads: int, states: int = 4) -> float:
    """Rough wall time of ``points`` runs of ``steps_per_point`` steps of a loop of
    ``states`` states (no early exit): a step costs at least SECONDS_PER_STEP, and
    SECONDS_PER_STATE_STEP a state on long strings."""
    per_step = max(SECONDS_PER_STEP, states * SECONDS_PER_STATE_STEP)
    return points * steps_per_point * per_step / max(1, threads)


def check_memory(name: str, what: str, points: int, bytes_per_point: float, *,
                 work=None, available: int | None = None,
                 remedy: str = "split the sweep") -> None:
    """Refuse (InputError naming ``name``) a sweep of ``points`` whose estimated memory
    exceeds ``MEMORY_SHARE`` of the available memory. ``what`` describes the sweep;
    ``work()``, called only when refusing, says how long it would run (e.g. from
    :func:`run_seconds`), for the message; ``remedy`` ends it."""
    avail = available_memory() if available is None else available
    if avail is None:  # nothing to compare with: do not guess
        return
    need = points * bytes_per_point
    allowed = MEMORY_SHARE * avail
    if need <= allowed:
        return
    time = ""
    if work is not None:
        try:
            time = f" and {work()}"
        except v.InputError:  # a case the run itself would refuse: the memory says enough
            time = ""
    most = int(allowed // bytes_per_point)
    raise v.InputError(
        f"{name}: {what} ({points:.3g} points) needs about {fmt_bytes(need)} of memory "
        f"(~{fmt_bytes(bytes_per_point)} a point){time}, but {fmt_bytes(avail)} is available "
        f"and a sweep may use {MEMORY_SHARE:.0%} of it ({fmt_bytes(allowed)}): use at most "
        f"~{most:.3g} points, or {remedy}")
