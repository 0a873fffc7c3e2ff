"""Benchmark: a 10^7-row surface export read and analysed, whole process, beside the
baseline tree's reading alone (the baseline cannot analyse a log of the surface alone).

file        a rig's CSV export (RIG_EXPORT's columns: ISO 8601 time stamps, Bit Depth m,
            Averaged RPM rpm, Average Surface Torque kN.m, Averaged WOB kkgf, Rate of
            Penetration m/h, a sparse MWD stick-slip peak-to-peak), 10^7 rows at 1 Hz (116
            days): the model's stands (rig_log: the study's string at 60 RPM / 245 kN, then
            100 RPM / 245 kN, with connections) tiled, time and depth running on; written
            once into --workdir (~45 s, ~0.6 GB).
runs        wall clock of a fresh process, --rounds rounds in rotating order, medians:
            ``stickslip analyze FILE --json`` (this tree; with pyarrow, and with its reader
            switched off: pandas' parser), and the baseline's ``Log.load`` of the same file
            (its channels named, the new ones left out), from ``git archive --baseline``.
target      <= 10 s whole process on 2 cores.

    python benchmarks/bench_rig_export.py [--rows 10000000] [--rounds 3] [--baseline REV]
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_trees import revision_src

ROOT = Path(__file__).resolve().parents[1]
WORKDIR = Path(tempfile.gettempdir()) / "stickslip_bench_rig_export"
#: the tree before logs were read as rigs export them
BASELINE = "ba5afdd"
ANALYZE = "import sys; from stickslip.cli import main; sys.exit(main(['analyze', sys.argv[1], '--json']))"
SLOW = ("import sys; from stickslip.analysis import logs; logs._fast_csv = lambda *a: None; "
        "from stickslip.cli import main; sys.exit(main(['analyze', sys.argv[1], '--json']))")
BASE = ("import sys; from stickslip.analysis import Log; Log.load(sys.argv[1], channels={"
        "'time': 'Time', 'top_speed': 'Averaged RPM rpm', "
        "'top_torque': 'Average Surface Torque kN.m', 'wob': 'Averaged WOB kkgf'}, "
        "units={'wob': 'kN'})")


def export(rows: int, workdir: Path) -> Path:
    """The tiled export (module docstring), written once."""
    from stickslip.analysis.synthetic import rig_log, write_rig_export
    path = workdir / f"export_{rows}.csv"
    if path.is_file():
        return path
    cols, _ = rig_log([(60, 245, 3300, 28), (100, 245, 3300, 30)])
    n = cols["time"].size
    reps = -(-rows // n)
    span = cols["time"][-1] + 1.0
    out = {k: np.tile(v, reps)[:rows] for k, v in cols.items()}
    k = np.repeat(np.arange(reps), n)[:rows]
    out["time"] = out["time"] + span * k
    out["depth"] = out["depth"] + (cols["depth"][-1] - cols["depth"][0]) * k
    t = time.perf_counter()
    write_rig_export(out, path)
    print(f"wrote {path} ({path.stat().st_size / 1e9:.2f} GB) in {time.perf_counter() - t:.0f} s")
    return path


def wall(code: str, path: Path, pythonpath: Path | None = None) -> float:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, str(path)], check=True, env=env,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", type=int, default=10 ** 7)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--baseline", default=BASELINE)
    ap.add_argument("--workdir", type=Path, default=WORKDIR)
    a = ap.parse_args(argv)
    a.workdir.mkdir(parents=True, exist_ok=True)
    path = export(a.rows, a.workdir)
    base = revision_src(a.baseline, a.workdir)
    runs = {"analyze (pyarrow)": (ANALYZE, None), "analyze (pandas)": (SLOW, None),
            f"baseline {a.baseline} Log.load": (BASE, base)}
    times = {k: [] for k in runs}
    names = list(runs)
    wall(ANALYZE, path)   # the file into the page cache
    for r in range(a.rounds):
        for k in names[r % 3:] + names[:r % 3]:
            times[k].append(wall(*runs[k][:1], path, runs[k][1]))
    print(f"{a.rows:.0e} rows, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")
    ref = statistics.median(times[names[0]])
    for k, ts in times.items():
        m = statistics.median(ts)
        print(f"  {k:<32} {m:6.2f} s (median of {len(ts)}; {min(ts):.2f}-{max(ts):.2f}), "
              f"{m / ref:.2f}x the first")


if __name__ == "__main__":
    main()
