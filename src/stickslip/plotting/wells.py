"""Figures of a well: torque and drag along measured depth (docs/model.md §17.2). The numbers
come from :func:`stickslip.models.torque_drag.torque_drag`; the style is
:mod:`stickslip.plotting.figures`'."""
from __future__ import annotations

from .figures import STYLE, _save, plt

LABELS = {"tripping_out": "tripping out", "tripping_in": "tripping in",
          "rotating_off_bottom": "rotating off bottom",
          "rotating_on_bottom": "rotating on bottom"}


def plot_torque_drag(result, path=None, title=None):
    """Tension [kN], torque [kN·m] and normal force [kN/m] against measured depth [m] (down)
    for each operation of a :class:`~stickslip.models.torque_drag.TorqueDragResult`."""
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, 3, figsize=(11, 5), sharey=True)
        for op, p in result.profiles.items():
            mid = 0.5 * (p.md[:-1] + p.md[1:])
            axes[0].plot(p.tension / 1e3, p.md, label=LABELS[op])
            if op.startswith("rotating"):
                axes[1].plot(p.torque / 1e3, p.md, label=LABELS[op])
            axes[2].plot(p.normal / 1e3, mid, label=LABELS[op])
        for ax, x in zip(axes, ("tension [kN]", "torque [kN·m]", "normal force [kN/m]")):
            ax.set_xlabel(x)
            ax.grid(True, alpha=0.3)
        axes[0].set_ylabel("measured depth [m]")
        axes[0].invert_yaxis()
        axes[0].legend(fontsize=8)
        axes[1].legend(fontsize=8)
        fig.suptitle(title or f"Torque and drag (soft string), WOB {result.wob:g} kN, bit "
                              f"torque {result.tob / 1e3:.3g} kN·m")
        fig.tight_layout()
    return _save(fig, path)
