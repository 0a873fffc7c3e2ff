"""Benchmark: a probabilistic map of 10^6 runs streamed to a Zarr store, side by side with
the in-memory path, and its resume after ``kill -9`` (targets: the client's peak RSS within
the documented bound of 500 MB, runs/s >= 0.9x the in-memory path's).

The study's string (examples/study_uncertain.toml), imposed speed, a 10 x 10 grid with
--samples samples per point (default 10^4: 10^6 runs of 200 s from rest), all cores. Each
measurement runs in a fresh process (its peak RSS is its own ``ru_maxrss``), after an
untimed small map that loads the compiled engine:

1. ``memory``: ``run_map(..., samples=N)``, every case held until the end (the NetCDF path);
2. ``zarr``: the same with ``out=STORE.zarr``, each chunk written as it arrives;
3. ``resume``: ``stickslip map --samples N --out STORE.zarr`` killed with SIGKILL once half
   of its chunks are on disk, then the same command again: the time to the first new chunk
   and to the end, whether any chunk on disk at the kill was written again (its file's
   modification time), and whether the result equals (2)'s bit for bit.

    python benchmarks/bench_scale.py                    # 10^6 runs (~25 min on 2 cores)
    python benchmarks/bench_scale.py --samples 1000     # 10^5 runs
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "study_uncertain.toml"

CHILD = r"""
import json, resource, sys, time
import numpy as np
from stickslip.models import uncertainty as U
from stickslip.models.parameters import Parameters
from stickslip.sweeps.maps import run_map
cfg, grid, samples, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
p = Parameters.from_toml(cfg)
unc = U.from_toml(cfg, p)
rpm, wob = np.linspace(40.0, 160.0, grid), np.linspace(100.0, 300.0, grid)
run_map("imposed", rpm, wob, params=p, uncertainty=unc, samples=4, seed=0)   # warm-up
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
r = run_map("imposed", rpm, wob, params=p, uncertainty=unc, samples=samples, seed=0,
            out=None if out == "-" else out)
t = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"seconds": t, "base_kb": base, "peak_kb": peak,
                  "probability": np.nan_to_num(r.probability, nan=-1).tolist()}))
"""


def child(args, grid, samples, out):
    res = subprocess.run([sys.executable, "-c", CHILD, str(CONFIG), str(grid), str(samples),
                          out], capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def chunk_files(store: Path) -> dict:
    folder = store / "status" / "c"
    if not folder.is_dir():
        return {}
    out = {}
    for d in folder.iterdir():
        f = d / "0" / "0"
        if f.is_file():
            out[d.name] = f.stat().st_mtime_ns
    return out


def resume(grid, samples, store: Path, chunks_total: int):
    cmd = [sys.executable, "-m", "stickslip.cli", "map", "--samples", str(samples),
           "--config", str(CONFIG), "--rpm", f"40:160:{grid}", "--wob", f"100:300:{grid}",
           "--seed", "0", "--out", str(store)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    while len(chunk_files(store)) < chunks_total // 2 and proc.poll() is None:
        time.sleep(0.05)
    if proc.poll() is not None:
        raise SystemExit(f"the map ended (exit {proc.returncode}) before half its chunks")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = chunk_files(store)
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = None
    while proc.poll() is None:
        if first is None and len(chunk_files(store)) > len(before):
            first = time.perf_counter() - t0
        time.sleep(0.02)
    total = time.perf_counter() - t0
    after = chunk_files(store)
    rewritten = sum(after.get(k) != m for k, m in before.items())
    return {"kept": len(before), "first_new_chunk_s": first, "rerun_s": total,
            "rewritten": rewritten, "rc": proc.returncode, "chunks": len(after)}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--samples", type=int, default=10_000, help="samples per point (10^4)")
    p.add_argument("--grid", type=int, default=10, help="N for the N x N grid (10)")
    a = p.parse_args(argv)
    from stickslip.sweeps.store import chunk_samples
    runs = a.samples * a.grid ** 2
    chunks = -(-a.samples // chunk_samples(a.grid ** 2))
    print(f"probabilistic map {a.grid} x {a.grid} x {a.samples} samples = {runs:,} runs, "
          f"{os.cpu_count()} cores, {chunks} chunks of the store", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        mem = child(a, a.grid, a.samples, "-")
        zarr = child(a, a.grid, a.samples, str(Path(tmp) / "z.zarr"))
        res = resume(a.grid, a.samples, Path(tmp) / "r.zarr", chunks)
        from stickslip.sweeps.probabilistic import ProbMapResult
        import numpy as np
        same = (np.array_equal(np.nan_to_num(ProbMapResult.load(Path(tmp) / "r.zarr")
                                             .probability, nan=-1), zarr["probability"])
                and mem["probability"] == zarr["probability"])
    print("| path | time | runs/s | vs memory | peak RSS | RSS after warm-up |")
    print("|---|---|---|---|---|---|")
    for name, r in (("memory (NetCDF path)", mem), ("zarr (streamed)", zarr)):
        print(f"| {name} | {r['seconds']:.1f} s | {runs / r['seconds']:,.0f} | "
              f"{mem['seconds'] / r['seconds']:.3f}x | {r['peak_kb'] / 1024:.0f} MB | "
              f"{r['base_kb'] / 1024:.0f} MB |")
    print(f"kill -9 at {res['kept']} of {chunks} chunks on disk; rerun: first new chunk after "
          f"{res['first_new_chunk_s']:.1f} s, done after {res['rerun_s']:.1f} s (exit "
          f"{res['rc']}), {res['chunks']} chunks in the store, {res['rewritten']} of the kept "
          f"chunks written again; same probabilities as the uninterrupted runs: {same}")


if __name__ == "__main__":
    main()
