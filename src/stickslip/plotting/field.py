"""Figures of the field controllers: the top-drive reflection coefficient |R(f)|
(docs/model.md §14.4). Matplotlib is imported here and in :mod:`stickslip.plotting.figures` only; the
style is that module's. The numbers come from :func:`stickslip.control.field.reflection`."""
from __future__ import annotations

import numpy as np

from ..control.field import reflection
from .figures import STYLE, _save, plt


def plot_reflection(rules, zeta, f_c=None, f=None, path=None, title=None):
    """|R(f)| of each rule (a dict name -> rule, or a list of rules) against frequency [Hz]
    on a log axis (default 1e-3 … 10 Hz), with the tuning frequency ``f_c`` marked."""
    if not isinstance(rules, dict):
        rules = {r.kind: r for r in rules}
    f = np.logspace(-3, 1, 400) if f is None else np.asarray(f, dtype=float)
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(7, 4))
        for name, rule in rules.items():
            ax.semilogx(f, reflection(rule, zeta, f), label=name)
        if f_c is not None:
            ax.axvline(f_c, color="k", lw=0.7, ls="--", label=f"f_c = {f_c:.3g} Hz")
        ax.set_ylim(0, 1.05)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("|R(f)|  (reflected share of a torsional wave)")
        ax.set_title(title or f"Top-drive reflection coefficient, zeta = {zeta:.4g} N·m·s/rad")
        ax.legend()
    return _save(fig, path)
