"""Speed of reading and analysing logs (not a test): medians of repeats.

analyze on a 10^6-sample log (a 2.8 h record at 100 Hz built by tiling a generated 120 s
log, with noise and spikes), and calibrate on a generated 120 s noisy log at 50 Hz.
With --load, also Log.load of a 10^7-sample x 6-channel log written as CSV, NetCDF and
MAT v7.3 (time and peak traced memory against the 480 MB of the channels themselves).
Run: .venv/bin/python benchmarks/bench_analysis.py [--load]
"""
import statistics
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from stickslip.analysis import Log, analyze, calibrate
from stickslip.analysis.synthetic import synthetic_log, write_log


def median_time(f, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def big_log(n=10 ** 6):
    base = synthetic_log(noise_rpm=1.0, noise_torque=100.0, spikes=50, sample_rate=100.0)
    reps = -(-n // len(base))
    span = base.t[-1] + 0.01
    t = (base.t[None, :] + span * np.arange(reps)[:, None]).ravel()[:n]
    data = {k: np.tile(x, reps)[:n] for k, x in base.data.items()}
    return Log.from_arrays(t, **data)


def bench_load(n=10 ** 7):
    """Log.load of an n-sample, 6-channel log in each format: median time and peak memory."""
    log = big_log(n)
    data_mb = (len(log.data) + 1) * n * 8 / 1e6
    with tempfile.TemporaryDirectory() as d:
        for name, kw in (("log.csv", {}), ("log.nc", {}), ("log.mat", {"mat_version": "7.3"})):
            path = Path(d) / name
            t0 = time.perf_counter()
            write_log(log, path, **kw)
            written = time.perf_counter() - t0
            t = median_time(lambda: Log.load(path), 3)
            tracemalloc.start()
            Log.load(path)
            peak = tracemalloc.get_traced_memory()[1] / 1e6
            tracemalloc.stop()
            print(f"Log.load {name}, {n:.0e} samples x {len(log.data) + 1} channels "
                  f"({path.stat().st_size / 1e6:.0f} MB on disk, written in {written:.0f} s): "
                  f"{t:.2f} s (median of 3), peak traced memory {peak:.0f} MB "
                  f"= {peak / data_mb:.2f}x the channels' {data_mb:.0f} MB")


if __name__ == "__main__":
    if "--load" in sys.argv:
        bench_load()
    log = big_log()
    analyze(log)  # warm-up
    print(f"analyze, {len(log):.0e} samples: {median_time(lambda: analyze(log), 5):.2f} s "
          "(median of 5)")
    small = synthetic_log(noise_rpm=1.0, noise_torque=100.0, spikes=20, jitter=0.5,
                          gaps=[(50.0, 55.0)], sample_rate=50.0)
    calibrate(small)  # warm-up (compiles nothing new, loads scipy)
    print(f"calibrate, {len(small)} samples: {median_time(lambda: calibrate(small), 3):.2f} s "
          "(median of 3)")
