"""Benchmark: two source trees' warm speed side by side in one process (the project's
before/after benchmark of a change).

    python benchmarks/bench_trees.py OLD_SRC NEW_SRC [--rounds 15] [--only NAME ...]
                                     [--workdir DIR] [--tol 1e-9]

OLD_SRC and NEW_SRC are directories that hold ``stickslip/`` (a worktree's ``src``). Each
tree's package is copied into --workdir under its own name (``tree_old``, ``tree_new``; the
package imports itself relatively), so both are imported at once and their compiled code
lives in one process: the machine's speed, which on a shared machine drifts over seconds
and differs between processes, is the same for both sides of a round.

workloads (--only NAME, repeatable; default all), through public APIs both trees have:
  map     run_map("imposed") on bench_map.py's 40 x 40 grid (40..160 RPM x 100..300 kN),
          200 s from rest, progress and checkpoint off
  chain   simulate_batch of bench_chain.py's 100-element string at 60 RPM / 245 kN, 200 s
          from rest, integrator "implicit"
  field   bench_field.py's cases: s1, pi, softtorque and ztorque (one simulate_batch each)
          at its 6 points, 200 s from rest, early exits off
  tuning  tune("s2", 70, 260, settings=SimSettings(duration=40.0), starts=3, seed=5)

Every call runs on one thread (workers=1; OMP/BLAS threads 1) and is timed in CPU time
(``time.process_time``), after a garbage collection. Each tree first runs every workload
once (the warm-up: the JIT compiles, or loads its cache), and the two trees' numbers are
compared: the map's SSS, the runs' SSS and step counts, the tuned cost, SSS and gains. The
largest relative difference is printed per element and relative to the largest value of
its output (a settled case's SSS, ~1e-6 = settle_tol, carries round-off of the transient
left far above its own 1e-9); a difference of the latter beyond --tol, or any difference
of a status, a NaN or an integer (steps, evaluations), is reported as a MISMATCH and the
exit status is 1. Then, per workload, --rounds rounds of one call of each tree, the order
alternating (old first in even rounds): the median of each tree's times and the median of
the rounds' new/old ratios (the number to quote: the two calls of a round are adjacent in
time), and the load average.

The copies keep their compiled code between runs (the old engine's numba cache in
__pycache__ next to the copy's sources, or under $NUMBA_CACHE_DIR; the new engine's kernel
cache where stickslip.engine.cache puts it, ~/.cache/stickslip by default); a copy is
refreshed when its tree's sources change, and a fresh copy compiles for many minutes (on 2
shared cores: about 7 min for tuning, 7 min for chain, 16 min for field, both trees).
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import gc
import hashlib
import importlib
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

# the cases of these two (importing them imports no stickslip)
import bench_chain as BC
import bench_field as BF
import numpy as np

WORKDIR = Path(tempfile.gettempdir()) / "stickslip_bench_trees"
WORKLOADS = ("map", "chain", "field", "tuning")
MAP_GRID = 40  # bench_map.py's default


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
        return (f"{src}: no stickslip/core/simulation.py (a tree from before the "
                "subpackages): its public APIs are not the ones timed here")
    return None


def revision_src(rev: str, workdir: Path) -> Path:
    """``src`` of the git revision ``rev`` of this repository, extracted once into
    ``workdir/src_REV`` (a directory holding ``stickslip/``)."""
    import subprocess
    root = Path(__file__).resolve().parents[1]
    dest = workdir / f"src_{rev}"
    if not (dest / "stickslip").is_dir():
        dest.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(root), "archive", rev, "src/stickslip"],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "--strip-components=1", "-C", str(dest)], input=archive,
                       check=True)
    return dest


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
    """One tree's workloads: each a call of its public API returning the numbers that
    both trees must agree on."""

    def __init__(self, name: str):
        self.name = name
        def mod(m):
            return importlib.import_module(f"{name}.{m}")

        self.S = mod("core.simulation")
        self.maps = mod("sweeps.maps")
        self.tuning = mod("sweeps.tuning")
        self.params_100 = BC.params_100(mod("models.parameters").Parameters)
        self.field_laws = BF.laws(mod("control.controllers"))

    def call(self, workload: str) -> dict:
        return getattr(self, "_" + workload)()

    def timed(self, workload: str) -> float:
        gc.collect()
        c = time.process_time()
        self.call(workload)
        return time.process_time() - c

    def _map(self):
        grid = np.linspace(40.0, 160.0, MAP_GRID), np.linspace(100.0, 300.0, MAP_GRID)
        m = self.maps.run_map("imposed", *grid, progress=False, checkpoint=False, workers=1)
        return {"sss": np.asarray(m.sss), "status": np.asarray(m.status).astype(str)}

    def _chain(self):
        s = self.S.SimSettings(duration=BC.DURATION, integrator="implicit")
        b = self.S.simulate_batch([BC.RPM_60], [BC.WOB], params=self.params_100, settings=s,
                                  record=False, workers=1)
        return {"sss": b.metrics["sss"], "steps": b.steps,
                "status": np.asarray(b.metrics["status"]).astype(str)}

    def _field(self):
        r, w = BF.points()
        s = self.S.SimSettings(duration=BF.DURATION, early_exit=False)
        out = {}
        for law_name, law in self.field_laws.items():
            b = self.S.simulate_batch(r, w, control=law, settings=s, workers=1)
            out[f"{law_name} sss"] = b.metrics["sss"]
            out[f"{law_name} steps"] = b.steps
            out[f"{law_name} status"] = np.asarray(b.metrics["status"]).astype(str)
        return out

    def _tuning(self):
        t = self.tuning.tune("s2", 70, 260, settings=self.S.SimSettings(duration=40.0),
                             starts=3, seed=5, workers=1)
        return {"cost": np.array([t.cost]), "sss": np.array([t.sss]),
                "gains": np.array([t.gains[k] for k in sorted(t.gains)]),
                "gain names": np.array(sorted(t.gains)), "status": np.array([t.status]),
                "evaluations": np.array([t.evaluations])}


class Diff:
    """How two trees' numbers differ: the largest relative difference per element
    (``element``, at ``where``), the largest difference relative to the largest magnitude of
    its output (``scaled``, at ``scaled_where``: a settled case's SSS, ~1e-6, differs by
    round-off far above its own 1e-9), and the differences no tolerance excuses
    (``hard``: keys, shapes, NaNs, strings, integers such as step counts)."""

    def __init__(self, a: dict, b: dict):
        self.element, self.where, self.scaled, self.scaled_where = 0.0, "-", 0.0, "-"
        self.hard = []
        if a.keys() != b.keys():
            self.hard.append(f"outputs {sorted(a)} != {sorted(b)}")
            return
        for k, x in a.items():
            self._one(k, np.asarray(x), np.asarray(b[k]))

    def _one(self, k, x, y):
        if x.shape != y.shape:
            self.hard.append(f"{k}: shape {x.shape} != {y.shape}")
        elif x.dtype.kind in "USOiub" or y.dtype.kind in "USOiub":
            if not np.array_equal(x, y):
                self.hard.append(f"{k}: {int(np.sum(x != y))} of {x.size} differ")
        else:
            x, y = x.astype(float), y.astype(float)
            nan = np.isnan(x) != np.isnan(y)
            if nan.any():
                self.hard.append(f"{k}: NaN in one tree only at {int(nan.sum())} of {x.size}")
            ok = np.isfinite(x) & np.isfinite(y)
            if not ok.any():
                return
            x, y = x[ok], y[ok]
            diff = np.where(x == y, 0.0, np.abs(x - y))
            element = float(np.max(diff / np.maximum(np.abs(x), 1e-300)))
            scaled = float(np.max(diff) / max(np.max(np.abs(x)), 1e-300))
            if element > self.element:
                self.element, self.where = element, k
            if scaled > self.scaled:
                self.scaled, self.scaled_where = scaled, k

    def bad(self, tol) -> bool:
        return bool(self.hard) or self.scaled > tol

    def __str__(self):
        if not self.hard and self.element == 0.0:
            return "identical"
        text = (f"largest relative difference {self.element:.1e} per element ({self.where}), "
                f"{self.scaled:.1e} of the output's largest value ({self.scaled_where})")
        return text + "".join(f"; {h}" for h in self.hard)


def rounds(old: Tree, new: Tree, workload: str, n: int):
    """``n`` alternating rounds: (old times, new times, new/old ratios)."""
    to, tn = [], []
    for r in range(n):
        if r % 2 == 0:
            a, b = old.timed(workload), new.timed(workload)
        else:
            b, a = new.timed(workload), old.timed(workload)
        to.append(a)
        tn.append(b)
    return to, tn, [b / a for a, b in zip(to, tn)]


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg()) + f" on {os.cpu_count()} cores"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("old", type=Path, help="OLD_SRC: a directory holding stickslip/")
    ap.add_argument("new", type=Path, help="NEW_SRC: a directory holding stickslip/")
    ap.add_argument("--rounds", type=int, default=15, help="alternating rounds per workload")
    ap.add_argument("--only", action="append", choices=WORKLOADS, metavar="NAME",
                    help=f"a workload to time ({', '.join(WORKLOADS)}; repeatable; "
                         "default all)")
    ap.add_argument("--tol", type=float, default=1e-9,
                    help="largest difference of the two trees' numbers relative to the largest "
                         "value of each output (default 1e-9)")
    ap.add_argument("--workdir", type=Path, default=WORKDIR,
                    help=f"where the renamed copies live (default {WORKDIR})")
    a = ap.parse_args(argv)
    if a.rounds < 1:
        ap.error("--rounds: a count >= 1")
    for src in (a.old, a.new):
        if (why := tree_problem(src)) is not None:
            ap.error(why)
    todo = [w for w in WORKLOADS if a.only is None or w in a.only]
    a.workdir.mkdir(parents=True, exist_ok=True)
    names = copy_tree(a.old, "tree_old", a.workdir), copy_tree(a.new, "tree_new", a.workdir)
    sys.path.insert(0, str(a.workdir))
    old, new = Tree(names[0]), Tree(names[1])
    print(f"old {a.old.resolve()}, new {a.new.resolve()} (copies in {a.workdir}); "
          f"one thread, CPU time; load {load()}", flush=True)
    mismatch = False
    for w in todo:
        t0 = time.perf_counter()
        ref, got = old.call(w), new.call(w)  # warm-up: compile (or load the caches)
        diff = Diff(ref, got)
        mismatch |= diff.bad(a.tol)
        print(f"{w}: warm-up {time.perf_counter() - t0:.1f} s; numbers {diff}"
              + (f"  MISMATCH (--tol {a.tol:g})" if diff.bad(a.tol) else ""), flush=True)
    print(f"{'workload':>8} {'old s':>9} {'new s':>9} {'new/old':>8} {'rounds':>6}  "
          "range of new/old")
    for w in todo:
        to, tn, ratio = rounds(old, new, w, a.rounds)
        med = statistics.median
        print(f"{w:>8} {med(to):9.4f} {med(tn):9.4f} {med(ratio):8.3f} {a.rounds:6d}  "
              f"{min(ratio):.3f}-{max(ratio):.3f}", flush=True)
    print("old s, new s: medians of the rounds' CPU times; new/old: the median of the rounds' "
          f"ratios; load average {load()}")
    if mismatch:
        print("MISMATCH: the trees' numbers differ (above)")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
