"""Convergence of the lumped chain's natural frequencies to the continuum (docs/model.md §13.4).

Prints the tables of §13.4: (A) the 5 km land well with its BHA rigid (a uniform pipe with a
tip inertia: the closed form x tan x = I_pipe / I_B) against the element length, with the
observed order; (B) the fewest elements over the pipe that put the first 5 fixed-top
frequencies within 0.1 % of the closed form, for tip inertias from 1/10 to 10⁴ times below
the pipe's; (C) the examples at their own discretisation against the exact continuum of their
sections (transfer matrices). Takes about a second.

    .venv/bin/python scripts/string_convergence.py
"""
import math
from pathlib import Path

import numpy as np

from stickslip.models.modes import (
    continuum_frequencies, natural_frequencies, uniform_tip_frequencies)
from stickslip.models.parameters import Parameters
from stickslip.models.strings import INCH, GeometryString, Section

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
MODES = 5
TARGET = 1e-3


def land_well(h, rigid=True, tip_ratio=None):
    dp = Section(5000.0, 5 * INCH, 4.276 * INCH, name="dp")
    bha = Section(200.0, 6.5 * INCH, (2 + 13 / 16) * INCH, rigid=rigid, name="bha")
    if tip_ratio is None:
        return GeometryString((dp, bha), top_drive_inertia=2900.0, max_element_length=h)
    return GeometryString((dp,), top_drive_inertia=2900.0, bit_inertia=dp.inertia / tip_ratio,
                          max_element_length=h)


def closed_form(s):
    dp = s.sections[0]
    tip = s.bit_inertia + sum(x.inertia for x in s.sections if x.rigid)
    return uniform_tip_frequencies(dp.inertia, tip, dp.length, dp.wave_speed, MODES)


def table_a():
    print(f"(A) 5 km land well, rigid BHA (I_pipe/I_B = "
          f"{land_well(50).sections[0].inertia / land_well(50).sections[1].inertia:.3f}): "
          "relative error of f_n against the closed form")
    print("| h [m] | elements | " + " | ".join(f"mode {n}" for n in range(1, MODES + 1))
          + " | order (mode 1 … 5) |")
    print("|---|---|" + "---|" * MODES + "---|")
    prev = None
    for h in (400.0, 200.0, 100.0, 50.0, 25.0, 12.5, 6.25):
        s = land_well(h)
        err = np.abs(natural_frequencies(s.chain(), "fixed", MODES) / closed_form(s) - 1)
        order = "–" if prev is None else " ".join(f"{x:.3f}" for x in np.log2(prev / err))
        print(f"| {h:g} | {s.element_count} | " + " | ".join(f"{e:.2e}" for e in err)
              + f" | {order} |")
        prev = err


def fewest_elements(tip_ratio):
    for n in range(50, 2000):  # (B) needs more than 50 for every ratio
        s = land_well(5000.0 / n, tip_ratio=tip_ratio)
        err = np.abs(natural_frequencies(s.chain(), "fixed", MODES) / closed_form(s) - 1).max()
        if err <= TARGET:
            return n, err
    raise RuntimeError("no n found")


def table_b():
    print(f"\n(B) fewest elements N over a uniform pipe for the first {MODES} fixed-top "
          f"frequencies within {TARGET:.1%}")
    print("| I_pipe / I_B | N | largest error at N |")
    print("|---|---|---|")
    for r in (0.1, 1.0, 4.219, 10.0, 100.0, 1e4):
        n, err = fewest_elements(r)
        print(f"| {r:g} | {n} | {err:.2e} |")


def table_c():
    print(f"\n(C) the examples: largest relative error of the first {MODES} fixed-top "
          "frequencies against the exact continuum of their sections")
    print("| example | elements | largest error |")
    print("|---|---|---|")
    for f in sorted(EXAMPLES.glob("*.toml")):
        s = Parameters.from_toml(f).string
        if not isinstance(s, GeometryString):
            continue
        w = natural_frequencies(s.chain(), "fixed", MODES)
        err = np.abs(w / continuum_frequencies(s, "fixed", MODES) - 1).max()
        print(f"| {f.name} | {s.element_count} | {err:.2e} |")


if __name__ == "__main__":
    table_a()
    table_b()
    table_c()
    print(f"\n(mode frequencies of the rigid-BHA well at 50 m: "
          f"{', '.join(f'{x / (2 * math.pi):.5f}' for x in closed_form(land_well(50)))} Hz)")
