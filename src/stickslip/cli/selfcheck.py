"""``stickslip selfcheck``: the numerical self-checks (exit 1 if any fails)."""
from __future__ import annotations

from .. import validation as v
from . import common as c


def add(sub):
    s = sub.add_parser("selfcheck", help="run the numerical self-checks (exit 1 if any fails)",
                       description="Numerical self-checks: RK4 convergence order, energy balance "
                                   "of a stick-slip run, agreement with scipy DOP853 at rtol "
                                   "1e-10 (SSS within 1e-3), linearized eigenvalues against "
                                   "the 1-DOF closed form, and the pre-run step bound for S1-S4 "
                                   "at their upper gains. A check that cannot be evaluated "
                                   "within its bound or does not apply is reported SKIP with the "
                                   "reason. Exit 0 when none fails, 1 otherwise. "
                                   + c.UNITS)
    s.add_argument("--json", action="store_true",
                   help='print {"passed": bool, "checks": [{"name", "value", "threshold", '
                        '"passed", "status", "reason", "description"}]} (status: passed, '
                        'failed or skipped; reason: why skipped, else null)')
    c.config_option(s)
    s.set_defaults(func=run)


def run(a) -> int:
    from ..core.selfcheck import run_all

    results = run_all(c.load_params(a.config))
    passed = not any(r.status == "failed" for r in results)  # a skipped check fails nothing
    if a.json:
        c.print_json({"passed": passed, "checks": [r.to_dict() for r in results]})
        return 0 if passed else 1
    for r in results:
        if r.skipped:
            print(f"SKIP  {r.name:<20} skipped: {v.one_line(r.skipped)}")
            continue
        th = (f"in [{r.threshold[0]:g}, {r.threshold[1]:g}]" if isinstance(r.threshold, tuple)
              else f"<= {r.threshold:.3g}")
        print(f"{'PASS' if r.passed else 'FAIL'}  {r.name:<20} {r.value:11.4g}  ({th})  "
              f"{r.description}")
    return 0 if passed else 1
