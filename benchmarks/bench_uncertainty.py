"""Benchmark: a probabilistic 10 x 10 imposed-speed stability map with 1000 samples per point
(10^5 runs; target <= 60 s on this machine).

``run_map("imposed", samples=1000, uncertainty=<examples/study_uncertain.toml's table>)`` end
to end on the study's grid and horizon (200 s, from rest, early exit on): the seeded draw,
the rows of every (sample, point) case, the compiled batch on all cores in checkpoint-sized
chunks (no checkpoint file: nothing is written), the reductions and the dataset. An untimed
small map (--warmup-samples) loads the compiled engine first; then the median of --repeats
timed runs is printed, with the runs per second.

    python benchmarks/bench_uncertainty.py                  # 1000 samples, 1 repeat
    python benchmarks/bench_uncertainty.py --repeats 3 --samples 1000
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from stickslip.models import uncertainty as U
from stickslip.sweeps.maps import run_map

CONFIG = Path(__file__).resolve().parents[1] / "examples" / "study_uncertain.toml"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--samples", type=int, default=1000, help="samples per point (default 1000)")
    p.add_argument("--grid", type=int, default=10, help="N for the N x N map (default 10)")
    p.add_argument("--repeats", type=int, default=1, help="timed runs (median; default 1)")
    p.add_argument("--warmup-samples", type=int, default=10,
                   help="samples of the untimed warm-up map (default 10)")
    p.add_argument("--workers", type=int, default=None, help="threads (default all cores)")
    a = p.parse_args(argv)

    from stickslip.models.parameters import Parameters
    params = Parameters.from_toml(CONFIG)
    unc = U.from_toml(CONFIG, params)
    rpm = np.linspace(40.0, 160.0, a.grid)
    wob = np.linspace(100.0, 300.0, a.grid)
    kw = dict(params=params, uncertainty=unc, seed=0, workers=a.workers)
    run_map("imposed", rpm, wob, samples=a.warmup_samples, **kw)  # warm-up, not timed

    times, res = [], None
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        res = run_map("imposed", rpm, wob, samples=a.samples, **kw)
        times.append(time.perf_counter() - t0)
    runs = a.samples * rpm.size * wob.size
    med = statistics.median(times)
    print(f"probabilistic map {a.grid} x {a.grid}, {a.samples} samples per point = {runs} runs")
    print(f"  wall time: median {med:.2f} s of {a.repeats} "
          f"({', '.join(f'{t:.2f}' for t in times)}); {runs / med:,.0f} runs/s; "
          f"target <= 60 s for 10^5 runs")
    p = res.probability
    print(f"  probability over the grid: min {np.nanmin(p):.3f}, max {np.nanmax(p):.3f}, "
          f"points with 0 < P < 1: {int(np.sum((p > 0) & (p < 1)))}")


if __name__ == "__main__":
    main()
