"""Result objects of simulations (and, in later modules, of maps and tuning).

Results hold plain arrays with units in their names or docs; ``.plot()`` delegates to
:mod:`stickslip.plotting.figures` so computation never imports matplotlib.
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field

import numpy as np

from ..engine import kernel as E
from .metrics import WINDOW_SCORES
from ..models.systems import RPM

SCALAR_KEYS = ("sss", "status", "stick_fraction", "period_s", "bit_rpm_min", "bit_rpm_max",
               "bit_rpm_mean", "rms_top_error", "bit_range", *WINDOW_SCORES)


@dataclass
class SimulationResult:
    """One run: metrics and, if recorded, the time series.

    ``series`` maps channel name to array (SI: rad/s, rad, N·m; ``wob`` in kN).
    """

    rpm: float
    wob: float
    metrics: dict
    t: np.ndarray | None = None
    series: dict | None = None
    init: str = "rest"
    control: object = None
    steps: int = 0
    simulated_time: float = 0.0
    #: recorded runs: speed of every node (n_nodes, n_samples) [rad/s], node 0 the top-drive
    #: (w_ref under imposed speed), the last the bit; ``node_depth`` their depths [m] (NaN
    #: for the lumped string)
    node_speed: np.ndarray | None = None
    node_depth: np.ndarray | None = None
    #: recorded runs: twist of every element th_e - th_{e+1} (N, n_samples) [rad]
    element_twist: np.ndarray | None = None

    def __getattr__(self, name):
        m = self.__dict__.get("metrics", {})
        if name in m:
            return m[name]
        raise AttributeError(name)

    def estimation_error(self, window_start: float) -> tuple[float, float] | None:
        """RMS and largest ``|ŵ_bit − w_bit|`` [rad/s] over the recorded samples from
        ``window_start`` [s] of a run on the observed bit speed; None for another run."""
        if self.series is None or "bit_speed_estimate" not in self.series:
            return None
        keep = self.t >= window_start - 1e-12
        e = self.series["bit_speed_estimate"][keep] - self.series["bit_speed"][keep]
        return float(np.sqrt(np.mean(e ** 2))), float(np.max(np.abs(e)))

    def to_dict(self) -> dict:
        d = {"rpm": self.rpm, "wob_kN": self.wob, "init": self.init}
        for k in SCALAR_KEYS:
            x = self.metrics[k]
            d[k] = x if isinstance(x, str) else (None if not np.isfinite(x) else float(x))
        if self.control is not None:
            d["control"] = self.control.to_dict()
        return d

    def plot(self, path=None, **kw):
        """The recorded series against time; the figure (matplotlib), also written to
        ``path`` (PNG, PDF or SVG by its extension) if given."""
        from ..plotting import figures as plotting
        _check_recorded([self], "plot()")
        return plotting.plot_runs([self], path=path, **kw)


@dataclass
class BatchResult:
    """A batch of runs; index it for :class:`SimulationResult` objects."""

    rpm: np.ndarray
    wob: np.ndarray
    metrics: dict
    t: np.ndarray | None
    rec: np.ndarray | None
    params: object = None
    settings: object = None
    init: str = "rest"
    controls: list = field(default_factory=list)
    steps: np.ndarray | None = None
    simulated_time: np.ndarray | None = None

    @classmethod
    def from_engine(cls, out, metrics, rec, t, *, params, settings, init, controls, control,
                    points):
        """From the engine's named outputs ``out`` and the batch's metrics; ``points``:
        the (rpm, wob) arrays as the caller gave them."""
        rpm, wob = points
        n = np.size(rpm)
        ctl = list(controls) if controls is not None else [control] * n
        return cls(rpm=np.asarray(rpm, float), wob=np.asarray(wob, float), metrics=metrics, t=t,
                   rec=rec if t is not None else None, params=params, settings=settings,
                   init=init, controls=ctl, steps=out["steps"].astype(int),
                   simulated_time=out["t_stop"])

    def __len__(self):
        return self.rpm.size

    def __getitem__(self, i) -> SimulationResult:
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        series = node_speed = twist = depth = None
        if self.rec is not None:
            r = self.rec[i]
            series = {name: r[:, j] for j, name in enumerate(E.CHANNELS)}
            series["wob"] = series["wob"] / 1e3
            reduced = getattr(self.settings, "reduce", False)
            if r.shape[1] > E.NCH and not reduced:  # every node's speed and angle follow
                n = (self.params.chain().inertia.size if self.params is not None
                     else (r.shape[1] - E.NCH) // 2)
                node_speed = r[:, E.NCH:E.NCH + n].T
                twist = -np.diff(r[:, E.NCH + n:E.NCH + 2 * n].T, axis=0)
                if r.shape[1] >= E.NCH + 4 * n and _observed(self.controls[i]):
                    # the observer's states follow: its bit-speed estimate is the (2n-1)-th
                    series["bit_speed_estimate"] = r[:, E.NCH + 4 * n - 2]
            else:
                node_speed = np.vstack([series["top_speed"], series["bit_speed"]])
                twist = series["twist"][None, :]
            if self.params is not None:
                depth = self.params.chain().depth
                if reduced:  # the reduction's nodes are not places: the top and the bit
                    depth = depth[[0, -1]]
        return SimulationResult(rpm=float(self.rpm[i]), wob=float(self.wob[i]),
                                metrics={k: a[i] for k, a in self.metrics.items()},
                                t=self.t, series=series, init=self.init,
                                control=self.controls[i], steps=int(self.steps[i]),
                                simulated_time=float(self.simulated_time[i]),
                                node_speed=node_speed, node_depth=depth,
                                element_twist=twist)

    def __iter__(self):
        return (self[i] for i in range(len(self)))


def _observed(control) -> bool:
    return getattr(control, "bit_speed", "measured") == "observed"


CSV_COLUMNS = (("t_s", None), ("rpm_ref", None), ("wob_ref_kN", None),
               ("top_speed_rpm", "top_speed"), ("bit_speed_rpm", "bit_speed"),
               ("twist_rad", "twist"), ("top_torque_Nm", "top_torque"),
               ("wob_kN", "wob"), ("bit_torque_Nm", "bit_torque"))


def _check_recorded(runs, what):
    from ..validation import InputError
    if any(getattr(r, "series", None) is None for r in runs):
        raise InputError(f"{what} needs recorded time series: simulate with record=True")


def runs_to_csv(runs, path):
    """Write recorded runs as one long table; units in the column names. ``path`` may be
    ``-`` (standard output), a device or a FIFO (written through), or a file (atomically)."""
    from ..files import atomic_write_text, check_writable

    runs = list(runs)
    _check_recorded(runs, "runs_to_csv")
    check_writable(path, "csv", allow_stdout=True)
    atomic_write_text(path, runs_csv_text(runs), "csv", allow_stdout=True)


def runs_csv_text(runs) -> str:
    """The table :func:`runs_to_csv` writes, as text."""
    runs = list(runs)
    _check_recorded(runs, "runs_csv_text")
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow([c for c, _ in CSV_COLUMNS])
    for r in runs:
        s = r.series
        cols = [r.t, np.full(r.t.size, r.rpm), np.full(r.t.size, r.wob)]
        for name, key in CSV_COLUMNS[3:]:
            x = s[key]
            cols.append(x / RPM if name.endswith("_rpm") else x)
        for row in zip(*cols):
            w.writerow([f"{x:.9g}" for x in row])
    return buf.getvalue()
