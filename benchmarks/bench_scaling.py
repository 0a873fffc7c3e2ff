"""Benchmark: the cost of a run against the string's length, this tree beside a baseline
tree in one process (targets: time per run ∝ N within 15 % from 100 to 1000 elements,
log-log slope <= 1.15; 334 elements <= 20 ms per 200 s run; 1000 elements <= 60 ms), the
full chain and its reduction (``SimSettings(reduce=True)``, docs/model.md §13.8).

string      3,337 m: 3,137 m of 5" pipe (ID 4.276") over 200 m of 6 1/2" collars (ID 2
            13/16"), steel, modal damping 0.05, top-drive 2900 kg·m², cut into --elements
            elements (max_element_length = 3337 m / N).
case        imposed top-drive speed 60 RPM, 245 kN, from rest, 200 s, SSS over the second
            half, early exits off (every run integrates the whole horizon).
timing      per N and tree: the cases prepared as run_batch prepares them (set-up, not
            timed), then ``run_cases(cases, settings, workers=1)`` in CPU time
            (``time.process_time``, one thread), --rounds rounds, the runs' order
            rotating; medians, the median of the rounds' baseline/new ratios, per
            element, the real-time factor (200 s / run), the log-log slope of the median
            time from the first N to each other; this tree's full chain and reduced.
baseline    --baseline REV (default: the engine before error-controlled steps): its
            ``src/stickslip`` from ``git archive`` into --workdir, imported beside this
            tree's as another package (bench_trees.copy_tree). Both compile (or load their
            kernel cache) in a warm-up run first.
accuracy    --reference: each N's SSS against scipy Radau at rtol 1e-9, atol 1e-12 on the
            same chain (tests/reference_chain.py, exact sparse Jacobian; slow: ~1 min at 100
            elements, ~3 min at 334, ~1 h at 1000), cached in --workdir by --elements
            (without --reference, the cached ones are shown).

    python benchmarks/bench_scaling.py                          # 100, 334, 1000, 3000
    python benchmarks/bench_scaling.py --elements 100 334 --rounds 3 --reference
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import gc
import importlib
import json
import math
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_trees import copy_tree, revision_src

ROOT = Path(__file__).resolve().parents[1]
WORKDIR = Path(tempfile.gettempdir()) / "stickslip_bench_scaling"
#: the engine before error-controlled implicit steps (its step 1.5 / ω_max)
BASELINE = "85b81b3"
LENGTH = 3337.0
RPM_60, WOB, DURATION = 60.0, 245.0, 200.0
STRING = """
[string]
top_drive_inertia = 2900.0
max_element_length = {el!r}
[string.damping]
modal_ratio = 0.05
[[string.section]]
length = 3137.0
od = 5.0
id = 4.276
diameter_unit = "in"
[[string.section]]
length = 200.0
od = 6.5
id = 2.8125
diameter_unit = "in"
"""


def config(elements: int, workdir: Path) -> Path:
    path = workdir / f"string_{elements}.toml"
    path.write_text(STRING.format(el=LENGTH / elements))
    return path


class Tree:
    """One tree's run of the case, prepared outside the timing."""

    def __init__(self, package: str, **settings):
        self.S = importlib.import_module(f"{package}.core.simulation")
        self.P = importlib.import_module(f"{package}.models.parameters").Parameters
        self.settings = self.S.SimSettings(duration=DURATION, integrator="implicit",
                                           early_exit=False, **settings)

    def prepared(self, path: Path):
        p = self.P.from_toml(path)
        cases = self.S.prepare([RPM_60], [WOB], params=p, settings=self.settings,
                               lazy_settle=True)
        for _, prep in cases.groups:
            prep.loop()
        return p, cases

    def timed(self, path: Path) -> tuple[float, dict]:
        p, cases = self.prepared(path)
        gc.collect()
        c = time.process_time()
        out, status, metrics = self.S.run_cases(cases, self.settings, workers=1)
        return time.process_time() - c, {"sss": float(metrics["sss"][0]),
                                         "steps": int(out["steps"][0]),
                                         "nodes": cases.groups[0][1].system.nodes,
                                         "elements": p.chain().elements}


def baseline_package(rev: str, workdir: Path) -> str:
    """The baseline's package, copied into ``workdir`` as ``tree_base``."""
    return copy_tree(revision_src(rev, workdir), "tree_base", workdir)


def reference_sss(elements: int, path: Path, workdir: Path, compute: bool) -> float:
    """SSS of scipy Radau (rtol 1e-9) on the same chain, cached in ``workdir`` (NaN if not
    cached and not ``compute``)."""
    cache = workdir / f"reference_{elements}.json"
    if cache.is_file():
        return json.loads(cache.read_text())["sss"]
    if not compute:
        return math.nan
    sys.path.insert(0, str(ROOT / "tests"))
    import reference_chain as rc
    from stickslip.models.parameters import Parameters
    t = time.perf_counter()
    sol = rc.solve(rc.model_from(Parameters.from_toml(path)), RPM_60, WOB, duration=DURATION,
                   method="Radau", rtol=1e-9, atol=1e-12)
    sss = float(sol.sss(step=2e-4))
    cache.write_text(json.dumps({"sss": sss, "seconds": time.perf_counter() - t}))
    return sss


def slope(ns, ts):
    return math.log(ts[-1] / ts[0]) / math.log(ns[-1] / ns[0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--elements", type=int, nargs="+", default=[100, 334, 1000, 3000])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--baseline", default=BASELINE, help="git revision of the baseline")
    ap.add_argument("--workdir", type=Path, default=WORKDIR)
    ap.add_argument("--reference", action="store_true",
                    help="SSS against scipy Radau at rtol 1e-9 (slow)")
    a = ap.parse_args(argv)
    a.workdir.mkdir(parents=True, exist_ok=True)
    sys.path.insert(0, str(a.workdir))
    package = copy_tree(ROOT / "src", "tree_new", a.workdir)
    new, red = Tree(package), Tree(package, reduce=True)
    old = Tree(baseline_package(a.baseline, a.workdir))
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; baseline {a.baseline}; load "
          f"{os.getloadavg()[0]:.2f}")
    rows = []
    trees = {"baseline": old, "full": new, "reduced": red}
    for n in a.elements:
        path = config(n, a.workdir)
        first = {k: tree.timed(path)[1] for k, tree in trees.items()}  # warm-up: compile
        times = {k: [] for k in trees}
        order = list(trees)
        for k in range(a.rounds):
            for name in order[k % 3:] + order[:k % 3]:
                times[name].append(trees[name].timed(path)[0])
        med = {k: float(np.median(t)) for k, t in times.items()}
        ratio = {k: float(np.median(np.array(times["baseline"]) / np.array(t)))
                 for k, t in times.items()}
        print(f"  {first['full']['elements']} elements: " + ", ".join(
            f"{k} {t * 1e3:.1f} ms" for k, t in med.items()), flush=True)
        ref = reference_sss(n, path, a.workdir, a.reference)
        rows.append((first["full"]["elements"], med, ratio, first, ref))
    print("\n| elements | run | nodes | per run | per element | real-time factor | steps | SSS "
          "| SSS − Radau | baseline / run |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n, med, ratio, first, ref in rows:
        for k in trees:
            r = first[k]
            print(f"| {n} | {k} | {r['nodes']} | {med[k] * 1e3:.1f} ms | "
                  f"{med[k] / n * 1e6:.2f} µs | {DURATION / med[k]:,.0f}× | {r['steps']} | "
                  f"{r['sss']:.6f} | {r['sss'] - ref:+.1e} | {ratio[k]:.2f}× |")
    ns = [r[0] for r in rows]
    for i in range(1, len(rows)):
        print(f"log-log slope {ns[0]} -> {ns[i]}: " + ", ".join(
            f"{k} {slope([ns[0], ns[i]], [rows[0][1][k], rows[i][1][k]]):.2f}" for k in trees))
    print(f"load {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
