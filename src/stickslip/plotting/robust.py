"""Figure of robust tuning: the probability of stick-slip over a grid for nominal and robust
gains side by side (docs/model.md §8.1). Matplotlib is imported here and in
:mod:`stickslip.plotting.figures` only; the numbers come from :func:`stickslip.sweeps.robust.stick_slip_maps`."""
from __future__ import annotations

import numpy as np

from .figures import STYLE, _edges, _save, plt


def plot_probability_compare(rpm, wob, panels: dict, path=None, title=None):
    """One panel per ``{label: P (n_wob, n_rpm)}`` entry, side by side, sharing the colour
    scale 0..1: P(stick-slip) over the samples, top-drive speed [RPM] across, weight-on-bit
    [kN] up, each cell's probability printed in it."""
    rpm, wob = np.asarray(rpm, float), np.asarray(wob, float)
    with plt.rc_context({**STYLE, "axes.grid": False}):
        fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels) + 1.2, 4.4),
                                 sharey=True, squeeze=False, layout="constrained")
        for ax, (label, p) in zip(axes[0], panels.items()):
            p = np.asarray(p, float)
            mesh = ax.pcolormesh(_edges(rpm), _edges(wob), p, vmin=0.0, vmax=1.0,
                                 cmap="magma_r", shading="flat")
            for i, w in enumerate(wob):
                for j, r in enumerate(rpm):
                    if np.isfinite(p[i, j]):
                        ax.text(r, w, f"{p[i, j]:.2f}", ha="center", va="center", fontsize=7,
                                color="white" if p[i, j] > 0.55 else "black")
            ax.set_title(label)
            ax.set_xlabel("top-drive speed [RPM]")
        axes[0, 0].set_ylabel("weight-on-bit [kN]")
        fig.colorbar(mesh, ax=axes[0].tolist(), label="P(stick-slip) over the samples")
        if title:
            fig.suptitle(title)
    return _save(fig, path)
