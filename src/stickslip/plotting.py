"""All figures. Computation modules never import this; results' ``.plot()`` delegate here.

One style for every figure: titled, axes labelled with units (RPM, kN, s, N·m).
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # files, not windows: the CLI and CI have no screen
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .models import RPM  # noqa: E402

STYLE = {"figure.dpi": 110, "axes.grid": True, "grid.alpha": 0.3, "font.size": 10,
         "axes.titlesize": 11, "axes.spines.top": False, "axes.spines.right": False}


def _save(fig, path):
    if path is not None:
        from .files import atomic_path
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", bbox_inches="tight")
        plt.close(fig)
    return fig


def plot_runs(runs, path=None, title=None):
    """Bit speed vs time for one or more runs (overlaid), with SSS in the legend.

    Controlled (2-DOF) runs add panels for the top-drive speed, torque and weight-on-bit.
    """
    runs = list(runs)
    controlled = any(r.control is not None for r in runs)
    with plt.rc_context(STYLE):
        n = 4 if controlled else 1
        fig, axes = plt.subplots(n, 1, figsize=(8, 3.0 + 2.0 * (n - 1)), sharex=True, squeeze=False)
        axes = axes[:, 0]
        for r in runs:
            s = r.series
            lab = f"{r.rpm:g} RPM, {r.wob:g} kN: SSS = {r.sss:.3f}"
            line, = axes[0].plot(r.t, s["bit_speed"] / RPM, lw=1.0, label=lab)
            axes[0].axhline(r.rpm, color=line.get_color(), lw=0.6, ls="--")
            if controlled:
                axes[1].plot(r.t, s["top_speed"] / RPM, lw=1.0, color=line.get_color())
                axes[2].plot(r.t, s["top_torque"] / 1e3, lw=1.0, color=line.get_color())
                axes[3].plot(r.t, s["wob"], lw=1.0, color=line.get_color())
        axes[0].set_ylabel("bit speed [RPM]")
        if controlled:
            axes[1].set_ylabel("top-drive speed [RPM]")
            axes[2].set_ylabel("top-drive torque [kN·m]")
            axes[3].set_ylabel("weight-on-bit [kN]")
        axes[-1].set_xlabel("time [s]")
        axes[0].legend(loc="upper right", fontsize=8)
        kind = "controlled" if controlled else "imposed top-drive speed"
        axes[0].set_title(title or f"Bit speed vs time ({kind}, init = {runs[0].init})")
        fig.tight_layout()
    return _save(fig, path)


def plot_bit_rock(law, wob_values=(100.0, 245.0, 300.0), w_max=20.0, path=None):
    """The bit-rock torque curve vs bit speed at a few weights-on-bit."""
    w = np.linspace(0.0, w_max, 800)
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(7, 4))
        for W in wob_values:
            ax.plot(w / RPM, -law.torque(w, W) / 1e3, label=f"W = {W:g} kN")
        ax.set_xlabel("bit speed [RPM]")
        ax.set_ylabel("bit-rock torque $-T_{bit}$ [kN·m]")
        ax.set_title("Bit-rock interaction: velocity-weakening torque")
        ax.legend()
        fig.tight_layout()
    return _save(fig, path)
