"""Benchmark: cold-start times of the command line, each run from an empty cache.

    python benchmarks/bench_coldstart.py [--repeats 3] [--only NAME ...] [--src DIR]
                                         [--timeout 3600]

Every run is a fresh process ``python -m stickslip.cli ...`` (this interpreter) with a
fresh HOME, XDG_CACHE_HOME and NUMBA_CACHE_DIR (new empty temporary folders, removed after
the run) and without STICKSLIP_CACHE_DIR or MPLCONFIGDIR: nothing compiled before is found
(the engine's kernel cache is $NUMBA_CACHE_DIR/stickslip; a tree from before the engine's
own cache keeps numba's cache in __pycache__ next to its sources unless NUMBA_CACHE_DIR is
set, so the fresh folder isolates it too), nor matplotlib's font cache. Python's bytecode
(.pyc) is not part of what is timed cold. The commands (--only NAME, repeatable):

  simulate          simulate --rpm 60 --wob 245
  simulate-ztorque  simulate --rpm 60 --wob 245 --strategy ztorque
  reproduce-quick   reproduce --quick --out TMP
  reproduce         reproduce --out TMP
  warmup-all        warmup --all (on all cores: its default)

--src DIR runs a tree's ``src`` (PYTHONPATH=DIR) instead of the installed package; a
command the tree does not have (e.g. ``warmup`` before the engine's kernel cache) is
skipped with a note. The rounds run every command once each, --repeats times; reported:
each run's wall-clock seconds and their median, the median CPU seconds of the run's
processes (children included), and the machine (cores, CPU model, load average).
"""
from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: name -> the command's arguments ("{out}": a fresh output folder)
COMMANDS = {
    "simulate": ["simulate", "--rpm", "60", "--wob", "245"],
    "simulate-ztorque": ["simulate", "--rpm", "60", "--wob", "245", "--strategy", "ztorque"],
    "reproduce-quick": ["reproduce", "--quick", "--out", "{out}"],
    "reproduce": ["reproduce", "--out", "{out}"],
    "warmup-all": ["warmup", "--all"],
}
#: what a fresh run must not inherit
DROPPED = ("STICKSLIP_CACHE_DIR", "MPLCONFIGDIR")


def fresh_env(root: Path, src: Path | None) -> dict:
    """The environment of one cold run: fresh HOME and caches under ``root``."""
    env = {k: v for k, v in os.environ.items() if k not in DROPPED}
    for var, sub in (("HOME", "home"), ("XDG_CACHE_HOME", "cache"), ("NUMBA_CACHE_DIR", "numba")):
        (root / sub).mkdir(parents=True)
        env[var] = str(root / sub)
    if src is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(src), *filter(None, [env.get("PYTHONPATH")])])
    return env


def package_file(src: Path | None, timeout: float) -> str:
    """Where the runs' ``stickslip`` comes from (a check that --src is the one run)."""
    with tempfile.TemporaryDirectory(prefix="stickslip_cold_") as d:
        r = subprocess.run([sys.executable, "-c", "import stickslip; print(stickslip.__file__)"],
                           env=fresh_env(Path(d), src), capture_output=True, text=True,
                           timeout=timeout, check=False)
    if r.returncode:
        sys.exit(f"stickslip does not import{' from ' + str(src) if src else ''}: "
                 f"{r.stderr.strip().splitlines()[-1:]}")
    return r.stdout.strip()


def has_command(command: str, src: Path | None, timeout: float) -> bool:
    """Whether the tree's CLI knows ``command`` (its ``--help`` exits 0)."""
    with tempfile.TemporaryDirectory(prefix="stickslip_cold_") as d:
        r = subprocess.run([sys.executable, "-m", "stickslip.cli", command, "--help"],
                           env=fresh_env(Path(d), src), capture_output=True, text=True,
                           timeout=timeout, check=False)
    return r.returncode == 0


def cold_run(args: list[str], src: Path | None, timeout: float):
    """One run from empty caches: ``(wall s, CPU s, None)`` or ``(None, None, why)``."""
    root = Path(tempfile.mkdtemp(prefix="stickslip_cold_"))
    try:
        env = fresh_env(root, src)
        argv = [a.format(out=root / "out") for a in args]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        try:
            r = subprocess.run([sys.executable, "-m", "stickslip.cli", *argv], env=env,
                               cwd=root, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True, timeout=timeout, check=False)
        except subprocess.TimeoutExpired:
            return None, None, f"timed out after {timeout:g} s"
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        if r.returncode:
            last = (r.stderr.strip().splitlines() or ["(no message)"])[-1]
            return None, None, f"exit status {r.returncode}: {last}"
        return wall, cpu, None
    finally:
        shutil.rmtree(root, ignore_errors=True)


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="runs of each command (median)")
    ap.add_argument("--only", action="append", choices=list(COMMANDS), metavar="NAME",
                    help=f"a command to time ({', '.join(COMMANDS)}; repeatable; default all)")
    ap.add_argument("--src", type=Path, default=None,
                    help="a tree's src to run (PYTHONPATH); default the installed package")
    ap.add_argument("--timeout", type=float, default=3600.0,
                    help="seconds one run may take (default 3600)")
    a = ap.parse_args(argv)
    if a.repeats < 1:
        ap.error("--repeats: a count >= 1")
    if a.src is not None:
        a.src = a.src.resolve()
        if not (a.src / "stickslip" / "__init__.py").is_file():
            ap.error(f"--src {a.src}: no stickslip/ package there")
    names = [n for n in COMMANDS if a.only is None or n in a.only]
    print(f"machine: {os.cpu_count()} cores, {cpu_model()}; load average {load()}")
    print(f"python {sys.executable} ({sys.version.split()[0]}); stickslip from "
          f"{package_file(a.src, a.timeout)}", flush=True)
    known = {c: has_command(c, a.src, a.timeout) for c in {COMMANDS[n][0] for n in names}}
    skipped = [n for n in names if not known[COMMANDS[n][0]]]
    for n in skipped:
        print(f"skipped {n}: this tree's CLI has no '{COMMANDS[n][0]}' command")
    names = [n for n in names if n not in skipped]
    walls = {n: [] for n in names}
    cpus = {n: [] for n in names}
    failed = {}
    for k in range(a.repeats):
        for n in names:
            if n in failed:
                continue
            wall, cpu, why = cold_run(COMMANDS[n], a.src, a.timeout)
            if why is not None:
                failed[n] = why
                print(f"round {k} {n}: FAILED ({why})", flush=True)
                continue
            walls[n].append(wall)
            cpus[n].append(cpu)
            print(f"round {k} {n}: {wall:.1f} s (CPU {cpu:.1f} s); load {load()}", flush=True)
    width = max([len(f"stickslip {' '.join(COMMANDS[n])}") for n in names] + [7])
    print(f"\n{'command':<{width}}  {'runs [s]':<24} {'median [s]':>10} {'CPU [s]':>8}")
    for n in names:
        cmd = "stickslip " + " ".join(COMMANDS[n]).replace("{out}", "TMP")
        if n in failed:
            print(f"{cmd:<{width}}  FAILED: {failed[n]}")
            continue
        runs = ", ".join(f"{t:.1f}" for t in walls[n])
        print(f"{cmd:<{width}}  {runs:<24} {statistics.median(walls[n]):10.1f} "
              f"{statistics.median(cpus[n]):8.1f}")
    for n in skipped:
        print(f"{'stickslip ' + ' '.join(COMMANDS[n]):<{width}}  skipped (no such command)")
    print(f"each run from empty caches in a fresh process (fresh HOME, XDG_CACHE_HOME, "
          f"NUMBA_CACHE_DIR); wall clock, CPU of the run's processes; {os.cpu_count()} cores, "
          f"{cpu_model()}, load average {load()}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
