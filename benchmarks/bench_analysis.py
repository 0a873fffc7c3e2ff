"""Speed of reading and analysing logs (not a test): medians of repeats.

analyze on a 10^6-sample log (a 2.8 h record at 100 Hz built by tiling a generated 120 s
log, with noise and spikes), and calibrate on a generated 120 s noisy log at 50 Hz.
Run: .venv/bin/python benchmarks/bench_analysis.py
"""
import statistics
import time

import numpy as np

from stickslip.analysis import Log, analyze, calibrate
from stickslip.analysis.synthetic import synthetic_log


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


if __name__ == "__main__":
    log = big_log()
    analyze(log)  # warm-up
    print(f"analyze, {len(log):.0e} samples: {median_time(lambda: analyze(log), 5):.2f} s "
          "(median of 5)")
    small = synthetic_log(noise_rpm=1.0, noise_torque=100.0, spikes=20, jitter=0.5,
                          gaps=[(50.0, 55.0)], sample_rate=50.0)
    calibrate(small)  # warm-up (compiles nothing new, loads scipy)
    print(f"calibrate, {len(small)} samples: {median_time(lambda: calibrate(small), 3):.2f} s "
          "(median of 3)")
