"""``stickslip reflection``: the top-drive's reflection coefficient |R(f)| under the field
controllers."""
from __future__ import annotations

import numpy as np

from .. import validation as v
from . import common as c


def add(sub):
    rf = sub.add_parser("reflection", help="the top-drive's reflection coefficient |R(f)| "
                        "under the field controllers",
                        description="|R(f)| = |(Z_TD - zeta)/(Z_TD + zeta)| (docs/model.md §14): "
                                    "the share of a torsional wave coming up the pipe that the "
                                    "top-drive reflects back down, for each field controller set "
                                    "by its tuning rule on the string. Frequencies in Hz, "
                                    "impedance in N·m·s/rad.")
    names = c.field_names()
    rf.add_argument("--strategies", default=names.replace(", ", ","),
                    help=f"comma-separated: {names} (default all)")
    rf.add_argument("--zeta", type=float, default=None,
                    help="the string's impedance [N·m·s/rad] (default: from the string)")
    rf.add_argument("--f-c", dest="f_c", type=float, default=None,
                    help="SoftTorque's tuning frequency [Hz] (default: the first fixed-top mode)")
    rf.add_argument("--json", action="store_true",
                    help='print {"zeta", "f_c", "frequencies_hz": [...], "reflection": '
                         '{NAME: [...]}}')
    rf.add_argument("--plot", default=None, metavar="FILE.png", help="write |R(f)| against f")
    c.config_option(rf)
    rf.set_defaults(func=run)


def run(a) -> int:
    from ..control.field import reflection_table

    names = _names(a.strategies)
    c.check_outputs((a.plot, "--plot"), inputs=[(a.config, "--config")])
    params = c.load_params(a.config)
    zeta = None if a.zeta is None else v.positive("--zeta", a.zeta, unit="N·m·s/rad")
    f_c = None if a.f_c is None else v.positive("--f-c", a.f_c, unit="Hz")
    t = reflection_table(params.string, names, zeta=zeta, f_c=f_c)
    f = t["frequencies_hz"]
    if a.json:
        c.print_json({"zeta": t["zeta"], "f_c": t["f_c"], "frequencies_hz": f.tolist(),
                      "reflection": {n: r.tolist() for n, r in t["reflection"].items()}})
    else:
        _print_text(t)
    if a.plot:
        from ..plotting.field import plot_reflection
        plot_reflection(t["rules"], t["zeta"], f_c=t["f_c"], f=f, path=a.plot)
    return 0


def _names(text) -> list:
    """--strategies as a list of field rules."""
    from ..control.field import rules
    known = rules()
    names = [x.strip() for x in text.split(",") if x.strip()]
    if not names:
        raise v.InputError(f"--strategies must name one or more of {', '.join(known)}")
    for n in names:
        v.choice("--strategies", n, known)
    return names


def _print_text(t):
    """|R| of each rule at 0.5, 1, 2 and 5 times SoftTorque's tuning frequency."""
    from ..control.field import reflection
    print(f"zeta = {t['zeta']:.5g} N·m·s/rad, f_c = {t['f_c']:.4g} Hz")
    at = np.array([0.5 * t["f_c"], t["f_c"], 2 * t["f_c"], 5 * t["f_c"]])
    heads = [f"|R| at {x:.3g} Hz" for x in at]
    print(f"{'strategy':>10} " + " ".join(heads))
    for n, rule in t["rules"].items():
        print(f"{n:>10} " + " ".join(f"{r:>{len(h)}.3f}"
                                     for r, h in zip(reflection(rule, t["zeta"], at), heads)))
