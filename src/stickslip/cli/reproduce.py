"""``stickslip reproduce``: the whole study (figures, data, summary, report) into a folder."""
from __future__ import annotations

import sys

from .. import validation as v
from ..signals import exit_status
from . import common as c


def add(sub):
    r = sub.add_parser("reproduce", help="reproduce the whole study: figures, data, summary and report",
                       description="Run every stage of the study (docs/model.md §10) into --out: PNG figures "
                                   "with their NetCDF data, summary.json, report.md and a "
                                   "self-contained report.html. Finished stages are reused on a "
                                   "re-run. " + c.UNITS)
    r.add_argument("--out", default="results", help="output folder (default ./results)")
    r.add_argument("--quick", action="store_true",
                   help="coarser tuned maps (4 x 4) and fewer starts: about a minute")
    r.add_argument("--seed", type=int, default=0, help="seed of the tuning starts (default 0)")
    c.tuning_options(r)
    c.config_option(r)
    c.workers_option(r)
    c.cluster_options(r)
    r.set_defaults(func=run)


def run(a) -> int:
    from ..study.reproduce import check_plan_bounds, run_reproduce
    from ..sweeps.maps import MapInterrupted

    params = c.load_params(a.config)
    v.integer("seed", a.seed, minimum=0)  # before --out is created
    bounds, mode = c.tuning_choices(a)
    check_plan_bounds(bounds)
    workers = c.workers_arg(a)
    try:
        with c.sweep_executor(a) as executor:
            res = run_reproduce(a.out, quick=a.quick, seed=a.seed, params=params,
                                workers=workers, bounds=bounds or None, wob_limit_mode=mode,
                                executor=executor)
    except MapInterrupted as e:
        sys.stderr.write(f"stickslip reproduce: {e}\n")
        return exit_status()
    print(f"wrote {res.out}/report.html, report.md, summary.json and "
          f"{len(res.figures)} figures in {sum(res.timings.values()):.0f} s")
    for key, d in res.summary["strategies"].items():
        mx = d.get("max_sss")
        print(f"  {key:15s} stable {100 * d['stable_fraction']:5.1f} %"
              + ("" if mx is None else f"   max SSS {mx:.3f}"))
    return 0
