"""``stickslip modes``: the natural frequencies and mode shapes of the string."""
from __future__ import annotations

import numpy as np

from .. import validation as v
from . import common as c


def add(sub):
    o = sub.add_parser("modes", help="natural frequencies and mode shapes of the string",
                       description="Natural frequencies and mode shapes of the undamped string "
                                   "(docs/model.md §13), from a [string] of [[string.section]] "
                                   "entries or the lumped form (one element). Frequencies in Hz "
                                   "and rad/s, impedance in N·m·s/rad, wave speed in m/s.")
    o.add_argument("--top", default="fixed",
                   help="fixed (default: node 0 held, as under imposed top-drive speed) or free "
                        "(node 0 with the top-drive inertia; the rigid-body mode left out)")
    o.add_argument("--count", type=int, default=None, help="modes to report (default 5, at most "
                   "the chain's degrees of freedom)")
    o.add_argument("--json", action="store_true",
                   help='print {"top", "elements", "frequencies_hz": [...], "sections": '
                        '[{"impedance", "wave_speed", ...}], "depth_m", "mode_shapes", ...}')
    o.add_argument("--plot", default=None, metavar="FILE.png", help="write the mode shapes vs depth")
    c.config_option(o)
    o.set_defaults(func=run)


def run(a) -> int:
    from ..models.modes import TOPS, modes

    v.choice("--top", a.top, TOPS)
    if a.count is not None:
        v.integer("--count", a.count, minimum=1)
    c.check_outputs((a.plot, "--plot"), inputs=[(a.config, "--config")])
    params = c.load_params(a.config)
    chain = params.chain()
    if a.count is not None and a.count > chain.elements:  # N elements: N modes, either top
        raise v.InputError(f"--count must be <= {chain.elements} (the modes of the chain's "
                           f"{chain.elements} elements), got {a.count}")
    r = modes(chain, a.top, a.count)
    sections = getattr(params.string, "sections", ())
    if a.json:
        c.print_json(r.to_json_dict(sections))
    else:
        _print_text(r, a.top, chain.elements, sections)
    if a.plot:
        from ..plotting.figures import plot_modes
        plot_modes(r, path=a.plot)
    return 0


def _print_text(r, top, n, sections):
    print(f"top {top}, {n} element{'s' if n != 1 else ''}; natural frequencies of the undamped string:")
    print(f"{'mode':>4} {'f Hz':>10} {'omega rad/s':>12} {'period s':>9} {'damping ratio':>13}")
    for j, (w, z) in enumerate(zip(r.omega, r.damping_ratios), start=1):
        print(f"{j:>4} {w / (2 * np.pi):>10.5g} {w:>12.5g} {2 * np.pi / w:>9.4g} {z:>13.4g}")
    for i, s in enumerate(sections, start=1):
        print(f"section {i}: impedance {s.impedance:.5g} N·m·s/rad, wave speed "
              f"{s.wave_speed:.5g} m/s{' (rigid)' if s.rigid else ''}")
