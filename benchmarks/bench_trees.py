"""Benchmark: two source trees' implicit kernels side by side in one process, on the
100-element string of bench_chain.py (issue 11), optionally paired with scipy BDF.

    python benchmarks/bench_trees.py OLD_SRC NEW_SRC [--pairs 60] [--bdf 15] [--workdir DIR]

Each tree's ``stickslip`` package is copied into --workdir under its own name (``tree_old``,
``tree_new``; the package imports itself relatively), so both are imported at once and
their JIT code lives in one process. This machine-independent pairing is what the
per-process timings of bench_ab.py --chain lack where the machine's speed depends on the
process or drifts over seconds (the README's runs 7 and 8).

pairs   --pairs rounds of one kernel call (``engine.run_arrays`` on the rows that
        ``prepare`` builds, CPU time) of each tree, the order alternating: the median of
        the rounds' NEW / OLD ratios, and both medians.
bdf     --bdf rounds of one scipy BDF run (bench_chain.scipy_run: rtol 1e-6, the banded
        Jacobian pattern) between the medians of 3 whole ``simulate_batch`` calls of each
        tree: the medians of the rounds' BDF / OLD and BDF / NEW ratios (the target >= 100x).

The copies keep their numba cache between runs (a copy is refreshed when its tree's
sources change); a fresh copy compiles for a few minutes. OLD_SRC and NEW_SRC are
directories that hold ``stickslip/`` (a worktree's ``src``).
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import hashlib  # noqa: E402
import importlib  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import bench_chain as BC  # noqa: E402

WORKDIR = Path(tempfile.gettempdir()) / "stickslip_bench_trees"


def _digest(pkg: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(pkg.rglob("*.py")):
        h.update(str(f.relative_to(pkg)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def tree_problem(src: Path) -> str | None:
    """Why ``src`` cannot be timed here (None: it can): it must hold the package in its
    subpackage layout (``stickslip/core/simulation.py``)."""
    if not (src / "stickslip" / "__init__.py").is_file():
        return f"{src} holds no stickslip/ package"
    if not (src / "stickslip" / "core" / "simulation.py").is_file():
        return f"{src}: a tree from before the subpackages (no stickslip/core/); use bench_ab.py"
    return None


def copy_tree(src: Path, name: str, workdir: Path) -> str:
    """``src/stickslip`` as the package ``name`` in ``workdir`` (kept while unchanged)."""
    pkg = src / "stickslip"
    dest = workdir / name
    stamp = workdir / f"{name}.sha256"
    digest = _digest(pkg)
    if not (dest.is_dir() and stamp.is_file() and stamp.read_text() == digest):
        shutil.rmtree(dest, ignore_errors=True)
        shutil.copytree(pkg, dest, ignore=shutil.ignore_patterns("__pycache__"))
        stamp.write_text(digest)
    return name


class Tree:
    """One tree's 100-element case: its kernel call and its whole simulate_batch call."""

    def __init__(self, name: str):
        P = importlib.import_module(name + ".models.parameters")
        S = importlib.import_module(name + ".core.simulation")
        E = importlib.import_module(name + ".core.engine")
        p = P.Parameters.from_toml(BC.EXAMPLE)
        self.params = replace(p, string=replace(p.string, max_element_length=BC.ELEMENT_LENGTH))
        self.settings = S.SimSettings(duration=BC.DURATION, integrator="implicit")
        self.S, self.E = S, E
        self.rows = S.prepare([BC.RPM_60], [BC.WOB], params=self.params, settings=self.settings,
                              lazy_settle=True)
        self.out = self.kernel_out()  # warm-up: JIT compile

    def kernel_out(self):
        return self.E.run_arrays(*self.rows, workers=1)

    def kernel(self) -> float:
        c = time.process_time()
        self.kernel_out()
        return time.process_time() - c

    def run(self) -> float:
        c = time.process_time()
        self.S.simulate_batch([BC.RPM_60], [BC.WOB], params=self.params,
                              settings=self.settings, record=False, workers=1)
        return time.process_time() - c


def pairs(old: Tree, new: Tree, rounds: int):
    to, tn, ratio = [], [], []
    for r in range(rounds):
        if r % 2 == 0:
            a, b = old.kernel(), new.kernel()
        else:
            b, a = new.kernel(), old.kernel()
        to.append(a)
        tn.append(b)
        ratio.append(b / a)
    return statistics.median(to), statistics.median(tn), statistics.median(ratio)


def bdf_rounds(old: Tree, new: Tree, rounds: int):
    params = BC.params_100()
    med3 = lambda f: statistics.median(f() for _ in range(3))  # noqa: E731
    ro, rn = [], []
    for r in range(rounds):
        first, second = (old, new) if r % 2 == 0 else (new, old)
        t1 = med3(first.run)
        bdf = BC.scipy_run(params, "BDF", 1e-6)[3]
        t2 = med3(second.run)
        t_old, t_new = (t1, t2) if first is old else (t2, t1)
        ro.append(bdf / t_old)
        rn.append(bdf / t_new)
        print(f"  round {r}: BDF {bdf * 1e3:.0f} ms, old {t_old * 1e3:.1f} ms ({ro[-1]:.1f}x), "
              f"new {t_new * 1e3:.1f} ms ({rn[-1]:.1f}x)", flush=True)
    return ro, rn


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("old", type=Path, help="OLD_SRC: a directory holding stickslip/")
    ap.add_argument("new", type=Path, help="NEW_SRC: a directory holding stickslip/")
    ap.add_argument("--pairs", type=int, default=60, help="kernel A/B rounds (0: none)")
    ap.add_argument("--bdf", type=int, default=0, help="rounds paired with scipy BDF (0: none)")
    ap.add_argument("--workdir", type=Path, default=WORKDIR,
                    help=f"where the renamed copies live (default {WORKDIR})")
    a = ap.parse_args()
    if a.pairs < 0 or a.bdf < 0:
        ap.error("--pairs and --bdf: a count >= 0")
    for src in (a.old, a.new):
        if (why := tree_problem(src)) is not None:
            ap.error(why)
    a.workdir.mkdir(parents=True, exist_ok=True)
    names = copy_tree(a.old, "tree_old", a.workdir), copy_tree(a.new, "tree_new", a.workdir)
    sys.path.insert(0, str(a.workdir))
    print(f"compiling both trees (a fresh copy takes minutes) in {a.workdir}", flush=True)
    old, new = Tree(names[0]), Tree(names[1])
    same = np.array_equal(old.out[0], new.out[0], equal_nan=True)
    diff = np.nanmax(np.abs(old.out[0] - new.out[0]) / np.maximum(np.abs(old.out[0]), 1e-300))
    print(f"outputs: identical {same}, largest relative difference {diff:.1e}")
    if a.pairs:
        mo, mn, mr = pairs(old, new, a.pairs)
        print(f"kernel, {a.pairs} alternating pairs (CPU): old {mo * 1e3:.2f} ms, new "
              f"{mn * 1e3:.2f} ms; new/old median of the pairs' ratios {mr:.3f}")
    if a.bdf:
        ro, rn = bdf_rounds(old, new, a.bdf)
        med = statistics.median
        print(f"paired with BDF, {a.bdf} rounds (CPU): old median {med(ro):.1f}x (range "
              f"{min(ro):.1f}-{max(ro):.1f}x), new median {med(rn):.1f}x (range "
              f"{min(rn):.1f}-{max(rn):.1f}x), {sum(x < 100 for x in rn)} of the new's rounds "
              f"below 100x; new/old median per round {med(x / y for x, y in zip(ro, rn)):.3f}")
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} on "
          f"{os.cpu_count()} cores")


if __name__ == "__main__":
    main()
