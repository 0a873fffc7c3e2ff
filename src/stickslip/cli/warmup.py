"""``stickslip warmup``: the engine's kernels compiled into the on-disk cache ahead of use
(:mod:`stickslip.core.warmup`), so the first run of each composition does not wait for the
compiler."""
from __future__ import annotations

import os
import time

from .. import validation as v
from . import common as c


def add(sub):
    w = sub.add_parser("warmup", help="compile the engine's kernels into the cache ahead of use",
                       description="Compile the kernel of each composition of parts (string, "
                                   "bit-rock law, controller, estimator, integrator) into the "
                                   "on-disk kernel cache, so that a command's first run of it "
                                   "does not wait for the compiler. Kernels already in the "
                                   "cache are kept.")
    w.add_argument("--all", action="store_true",
                   help="every string, bit-rock law, controller, estimator and integrator "
                        "(default: both strings with the config's law, default the study's, "
                        "under every controller and its integrators)")
    w.add_argument("--status", action="store_true",
                   help="print the cache folder and which compositions are compiled and which "
                        "missing; compile nothing")
    w.add_argument("--workers", type=int, default=None, metavar="N",
                   help="processes compiling at once, 1 to the number of cores (default: all "
                        "cores)")
    w.add_argument("--json", action="store_true",
                   help='print {"cache_dir", "compiled": [...], "missing": [...]} with '
                        '--status, else {"cache_dir", "seconds", "compositions": [{"name", '
                        '"seconds", "cached"}]}')
    c.config_option(w)
    w.set_defaults(func=run)


def run(a) -> int:
    from ..core import warmup

    law = c.load_params(a.config).bit_rock.name
    if a.status:
        if a.workers is not None:
            raise v.InputError("--workers is for compiling; --status compiles nothing")
        _print_status(warmup.status(a.all, law), a.json)
        return 0
    workers = None if a.workers is None else v.integer("--workers", a.workers, minimum=1,
                                                       maximum=os.cpu_count() or 1)
    start = time.perf_counter()
    report = None if a.json else _Progress(start)
    done = warmup.run(a.all, workers, on_done=report, law=law)
    seconds = time.perf_counter() - start
    cache = warmup.status(a.all, law)["cache_dir"]
    if a.json:
        c.print_json({"cache_dir": cache, "seconds": seconds, "compositions": done})
    else:
        compiled = sum(not d["cached"] for d in done)
        print(f"{len(done)} compositions ready ({compiled} compiled, {len(done) - compiled} "
              f"already compiled) in {seconds:.1f} s; cache: {cache}")
    return 0


class _Progress:
    """One line per composition as it finishes, with the time left at the pace so far."""

    def __init__(self, start):
        self.start = start

    def __call__(self, item, done, total):
        left = (time.perf_counter() - self.start) / done * (total - done)
        what = (f"{item['name']} already compiled" if item["cached"] else
                f"compiled {item['name']} in {item['seconds']:.1f} s")
        eta = f", about {left:.0f} s left" if done < total else ""
        print(f"[{done}/{total}] {what}{eta}", flush=True)


def _print_status(s, as_json):
    if as_json:
        c.print_json(s)
        return
    total = len(s["compiled"]) + len(s["missing"])
    print(f"cache: {s['cache_dir']}")
    print(f"compiled: {len(s['compiled'])} of {total}")
    for name in s["missing"]:
        print(f"missing: {name}")
