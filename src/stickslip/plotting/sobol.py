"""Figure of the Sobol' indices of SSS (docs/model.md §16): per parameter, the first-order
and total indices as bars with their confidence intervals, one panel per grid point.
Matplotlib is imported here and in :mod:`stickslip.plotting.figures` only; the style is that
module's. The numbers come from :class:`stickslip.sweeps.sensitivity.SensitivityResult`."""
from __future__ import annotations

import textwrap

import numpy as np

from .figures import STYLE, _save, plt

MAX_PANELS = 36  # a larger grid is refused: the bars would be unreadable


def plot_sobol(result, path=None, title=None):
    """A panel per grid point (rows: weight-on-bit, columns: top-drive speed): bars of S1
    and ST per parameter with the ``confidence`` bootstrap half-widths as error bars, on
    [-0.25, 1.25]; a point not analysed shows its reason instead, an imprecise one says so
    in its title."""
    from ..validation import InputError

    n_w, n_r = result.status.shape
    n = n_w * n_r
    if n > MAX_PANELS:
        raise InputError(f"plot: at most {MAX_PANELS} grid points get a panel each, the grid "
                         f"has {n}; plot a smaller grid (the JSON holds every point)")
    rows, cols = n_w, n_r  # laid out as the grid: a row per weight-on-bit
    x = np.arange(len(result.names))
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols + 0.8, 3.4 * rows),
                                 squeeze=False)
        for k, ax in enumerate(axes.ravel()):
            if k >= n:
                ax.set_visible(False)
                continue
            i, j = divmod(k, n_r)
            ax.set_title(f"{result.rpm[j]:g} RPM, {result.wob[i]:g} kN", fontsize=9)
            if result.status[i, j] not in ("ok", "imprecise"):
                ax.text(0.5, 0.5, "not analysed:\n" + textwrap.fill(str(result.reason[i, j]), 36),
                        ha="center", va="center", fontsize=8, transform=ax.transAxes)
                ax.set_xticks([])
                ax.set_yticks([])
                continue
            ax.bar(x - 0.2, result.S1[i, j], 0.4, yerr=result.S1_conf[i, j], capsize=3,
                   label="first order S1")
            ax.bar(x + 0.2, result.ST[i, j], 0.4, yerr=result.ST_conf[i, j], capsize=3,
                   label="total ST")
            ax.set_xticks(x, result.names, rotation=20, ha="right", fontsize=8)
            # indices live in [0, 1]; an imprecise point's wild estimates are clipped
            ax.set_ylim(-0.25, 1.25)
            if result.status[i, j] == "imprecise":
                ax.set_title(f"{result.rpm[j]:g} RPM, {result.wob[i]:g} kN: imprecise "
                             f"(interval > ±0.5)", fontsize=9, color="C3")
            ax.axhline(0.0, color="k", lw=0.6)
            ax.set_ylabel("Sobol' index of SSS [–]")
            ax.legend(fontsize=7)
        fig.suptitle(title or f"Sobol' indices of SSS, {result.strategy}, N = {result.samples} "
                              f"({result.runs_per_point} runs per point), error bars "
                              f"{100 * result.confidence:g} % bootstrap")
        fig.tight_layout()
    return _save(fig, path)
