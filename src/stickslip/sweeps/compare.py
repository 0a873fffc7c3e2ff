"""Strategies compared on one string and one grid.

``run_compare(["s1", "s3", ...], rpm, wob, ...)`` runs every strategy's stability map on
the same grid and string through :func:`stickslip.sweeps.maps.run_map`: a tuned strategy
(s1..s4, pi-tuned) is tuned per point (the tuned map), a field controller runs as its rule
sets it, a strategy with given gains at those, ``imposed`` holds the top-drive speed. It returns a :class:`CompareResult`: the maps, and per strategy a
scoreboard computed from its map's own arrays (:func:`scoreboard`). Names come from
``stickslip.control.controllers.STRATEGIES`` (and ``imposed``); nothing here lists them.
Interface units: RPM, kN, kN·m.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import validation as v
from .maps import DEFAULT_RPM, DEFAULT_WOB, MapResult, _json_list, run_map
from ..core.metrics import WINDOW_SCORES
from ..models.parameters import Parameters
from ..core.simulation import SimSettings

#: the scoreboard's keys, in the JSON's order (then "sss")
SCORE_KEYS = ("stable_fraction", "stalled_fraction", "max_sss", "mean_sss", "mean_wob_kn",
              "peak_top_torque_knm", "rms_top_torque_knm", "rms_speed_error_rpm")
JSON_NAME = "compare.json"
FIGURE_NAME = "compare.png"


def strategy_names() -> tuple[str, ...]:
    """Every name ``compare`` accepts: ``imposed`` and the registered strategies (read when
    called, so strategies registered by other modules count)."""
    from ..control.controllers import STRATEGIES
    return ("imposed", *STRATEGIES)


def check_strategies(names) -> list[str]:
    """A list of strategy names (or ``"s1,s3"``), each known, none twice; else
    InputError."""
    if isinstance(names, str):
        names = [s.strip() for s in names.split(",")]
    try:
        names = list(names)
    except TypeError:
        raise v.InputError("strategies must be a list of names, e.g. s1,s3") from None
    if not names or any(not isinstance(s, str) or not s for s in names):
        raise v.InputError("strategies must be one or more names separated by commas, e.g. "
                           f"s1,s3; allowed: {', '.join(strategy_names())}")
    for s in names:
        v.choice("strategies", s, strategy_names())
    twice = [s for i, s in enumerate(names) if s in names[:i]]
    if twice:
        raise v.InputError(f"strategies: {twice[0]} is given twice")
    return names


def map_file(name: str) -> str:
    """The NetCDF file of strategy ``name``'s map inside a compare's folder."""
    return f"map_{name}.nc"


def _map_options(name: str, bounds, wob_limit_mode, gains=None) -> dict:
    """run_map's options for strategy ``name``: at ``gains`` when given, else tuned (gains
    None) when it is a tuned strategy, else at its rule; ``bounds`` kept to the gains it
    has."""
    if name == "imposed":
        return {}
    from ..control.controllers import get_strategy
    s = get_strategy(name)
    if gains is not None or not s.tuned:
        return {"gains": gains or {}, "wob_limit_mode": wob_limit_mode}
    own = {g: b for g, b in (bounds or {}).items() if g in s.gains}
    return {"bounds": own or None, "wob_limit_mode": wob_limit_mode}


def scoreboard(m: MapResult) -> dict:
    """One strategy's scoreboard from its map's arrays (docs/choices.md, "compare"):
    stable fraction (:meth:`~stickslip.sweeps.maps.MapResult.stable_fraction`: diverged, infeasible and stalled
    points are not stable) and stalled fraction (the bit stopped: its SSS is small, never
    good); the largest and the mean SSS over the points whose bit turns (not stalled), the
    mean of the points' mean weight-on-bit [kN], the largest peak top-drive torque [kN·m],
    and the RMS top-drive torque [kN·m] and speed error [RPM] pooled over the points'
    windows (all of one length: the root of the mean of the points' mean squares), each over
    the points that have a number (a diverged or infeasible run has none; NaN if no point
    has); ``sss`` the map's, every point's."""
    sss = np.asarray(m.sss, dtype=float)
    stalled = np.asarray(m.status).astype(str) == "stalled"
    turning = np.where(stalled, np.nan, sss)

    def over(a, f):
        a = np.asarray(a, dtype=float)
        a = a[np.isfinite(a)]
        return float(f(a)) if a.size else math.nan

    def rms(a):
        return over(np.asarray(a, dtype=float) ** 2, lambda x: math.sqrt(np.mean(x)))

    return {"stable_fraction": m.stable_fraction(),
            "stalled_fraction": float(np.mean(stalled)),
            "max_sss": over(turning, np.max), "mean_sss": over(turning, np.mean),
            "mean_wob_kn": over(m["mean_wob_kn"], np.mean),
            "peak_top_torque_knm": over(m["peak_top_torque_knm"], np.max),
            "rms_top_torque_knm": rms(m["rms_top_torque_knm"]),
            "rms_speed_error_rpm": rms(m["rms_speed_error_rpm"]),
            "sss": sss}


@dataclass(eq=False)
class CompareResult:
    """Maps of several strategies on one grid, ``maps`` in the order compared."""

    maps: dict

    @property
    def strategies(self) -> list[str]:
        return list(self.maps)

    @property
    def rpm(self) -> np.ndarray:
        return next(iter(self.maps.values())).rpm

    @property
    def wob(self) -> np.ndarray:
        return next(iter(self.maps.values())).wob

    def scoreboard(self, name: str | None = None) -> dict:
        """``{strategy: scoreboard}``, or one strategy's (:func:`scoreboard`)."""
        if name is not None:
            return scoreboard(self.maps[name])
        return {s: scoreboard(m) for s, m in self.maps.items()}

    def to_json_dict(self) -> dict:
        """``{"rpm": [...], "wob": [...], "strategies": {NAME: {stable_fraction, max_sss,
        stalled_fraction, mean_sss, mean_wob_kn, peak_top_torque_knm, rms_top_torque_knm,
        rms_speed_error_rpm, sss}}}``, ``sss[i][j]`` at ``wob[i]``, ``rpm[j]``; NaN -> None."""
        return {"rpm": _json_list(self.rpm), "wob": _json_list(self.wob),
                "strategies": {s: {k: _json_list(x) for k, x in b.items()}
                               for s, b in self.scoreboard().items()}}

    def save(self, folder) -> Path:
        """Each map as ``map_NAME.nc`` and the scoreboard as ``compare.json`` in ``folder``
        (created if missing, its parent must exist); every file atomic."""
        from ..files import atomic_write_text

        d = _folder(folder)
        for s, m in self.maps.items():
            m.save(d / map_file(s))
        atomic_write_text(d / JSON_NAME, json.dumps(self.to_json_dict(), allow_nan=False)
                          + "\n", "compare output")
        return d

    @classmethod
    def load(cls, folder) -> "CompareResult":
        """A compare written by :meth:`save` (its JSON names the strategies, in order)."""
        d = Path(folder)
        p = d / JSON_NAME
        if not p.is_file():
            raise v.InputError(f"compare file not found: {p}")
        try:
            names = list(json.loads(p.read_text())["strategies"])
        except (ValueError, KeyError, TypeError):
            raise v.InputError(f"{p} is not a stickslip compare file") from None
        maps = {s: MapResult.load(d / map_file(s)) for s in names}
        for s, m in maps.items():
            missing = [k for k in WINDOW_SCORES if k not in m.dataset]
            if missing:
                raise v.InputError(f"map file {d / map_file(s)} has no {', '.join(missing)} "
                                   "(written before the compare scoreboard); run it again")
        return cls(maps)

    def plot(self, path=None, **kw):
        """Every strategy's map side by side; the figure (matplotlib), also written to
        ``path`` (PNG, PDF or SVG by its extension) if given."""
        from ..plotting import figures as plotting
        return plotting.plot_compare(self, path=path, **kw)

    def __repr__(self):
        return (f"<CompareResult {', '.join(self.maps)}: {self.wob.size} wob x "
                f"{self.rpm.size} rpm>")


def _folder(folder) -> Path:
    if not isinstance(folder, (str, os.PathLike)) or os.fspath(folder) == "":
        # Path("") is the current folder: an empty --out must not write there unasked
        raise v.InputError(f"--out must be a folder path, got {folder!r}")
    d = Path(folder)
    if d.exists() and not d.is_dir():
        raise v.InputError(f"--out must be a folder; {d} is not one")
    if not d.exists():
        if not d.parent.is_dir():
            raise v.InputError(f"--out: the folder {d.parent} does not exist")
        d.mkdir()
    return d


def check_given_gains(gains, names) -> dict:
    """``{strategy: {gain: value}}`` of strategies among ``names`` (not imposed), each
    mapping checked by its strategy (all its free gains, or a field controller's rule
    options); else InputError."""
    if gains is None:
        return {}
    if not isinstance(gains, dict):
        raise v.InputError("gains must be a mapping {strategy: {gain: value}}")
    from ..control.controllers import get_strategy
    out = {}
    for name, g in gains.items():
        if name not in names:
            raise v.InputError(f"{name!r} is not among the strategies compared "
                               f"({', '.join(names)})")
        if name == "imposed":
            raise v.InputError("imposed has no controller (no gains)")
        get_strategy(name).check_gains(g)
        out[name] = dict(g)
    return out


def _kind(name: str, opts: dict) -> str:
    if name == "imposed":
        return "imposed speed"
    if "gains" not in opts:
        return "tuned"
    return "at the given gains" if opts["gains"] else "by its rule"


def _fingerprint(name, rpm, wob, init, params, settings, seed, warm_start, opts) -> str:
    """What determines one strategy's map in a compare (its file is reused when equal)."""
    from .. import __version__
    from .checkpoint import fingerprint
    return fingerprint({"strategy": name, "rpm": rpm, "wob": wob, "init": init,
                        "parameters": (params or Parameters()).to_dict(),
                        "settings": (settings or SimSettings()).to_dict(), "seed": seed,
                        "warm_start": warm_start, "options": opts, "version": __version__})


def _finished(path: Path, fp: str) -> MapResult | None:
    """The map at ``path`` if a compare with fingerprint ``fp`` wrote it, else None."""
    if not path.is_file():
        return None
    try:
        m = MapResult.load(path)
    except Exception:  # noqa: BLE001 - unreadable or foreign: run it again (writes are atomic)
        return None
    return m if m.dataset.attrs.get("compare_fingerprint") == fp else None


def run_compare(strategies, rpm=None, wob=None, *, params: Parameters | None = None,
                settings: SimSettings | None = None, init: str = "rest", out=None,
                workers=None, seed: int = 0, warm_start: bool = False, bounds=None,
                wob_limit_mode: str = "saturate", gains=None, progress=None,
                executor=None) -> CompareResult:
    """Every strategy's map on the same grid (``rpm`` [RPM], ``wob`` [kN]; default the
    study's 10 x 10) and string (``params``): a tuned strategy (s1..s4, pi-tuned) tuned per
    point (``seed``, ``warm_start``, ``bounds`` {gain: (lo, hi)} for the gains a strategy
    has, and ``wob_limit_mode`` as in :func:`stickslip.sweeps.maps.run_map`), a field
    controller by its rule; ``gains`` ``{strategy: {gain: value}}``: those strategies at
    those gains instead (a field controller's also its rule's options).

    ``out``: a folder (created if missing) that receives each map's NetCDF as it finishes
    and the scoreboard's ``compare.json``. It keeps the work: a map runs with run_map's
    checkpoint beside its file (a tuned map's finished points, a batch's finished chunks),
    and a finished map is reused by the next compare with the same request (its file's
    ``compare_fingerprint``), so an interrupted compare resumes where it stopped.
    ``progress``: one line per strategy on stderr (None: when stderr is a terminal; True:
    always; False: never), and the maps' progress bars when stderr is a terminal (not with
    False). ``executor`` (a ``concurrent.futures`` executor or a dask Client) runs the maps'
    cases (:func:`stickslip.sweeps.maps.run_map`).
    """
    names = check_strategies(strategies)
    given = check_given_gains(gains, names)
    if progress not in (None, True, False):
        raise v.InputError(f"progress must be true, false or None, got {progress!r}")
    rpm = v.axis_values("rpm", DEFAULT_RPM if rpm is None else rpm, unit="RPM",
                        strictly_positive=True)
    wob = v.axis_values("wob", DEFAULT_WOB if wob is None else wob, unit="kN")
    folder = _folder(out) if out is not None else None
    say = (progress is True or (progress is None and sys.stderr.isatty()))
    maps = {}
    for k, s in enumerate(names, 1):
        t0 = time.perf_counter()
        opts = _map_options(s, bounds, wob_limit_mode, given.get(s))
        kind = _kind(s, opts)
        warm = warm_start and kind == "tuned"
        fp = _fingerprint(s, rpm, wob, init, params, settings, seed, warm, opts)
        path = None if folder is None else folder / map_file(s)
        kept = None if path is None else _finished(path, fp)
        if kept is not None:
            maps[s] = kept
            if say:
                sys.stderr.write(f"compare: {s} ({k}/{len(names)}) kept from {path}\n")
            continue
        if say:
            sys.stderr.write(f"compare: {s} ({k}/{len(names)}), {kind}, {wob.size} wob x "
                             f"{rpm.size} rpm\n")
        maps[s] = run_map(s, rpm, wob, init=init, params=params, settings=settings,
                          out=path, workers=workers, executor=executor,
                          progress=False if progress is False else None, seed=seed,
                          warm_start=warm,
                          attrs=None if path is None else {"compare_fingerprint": fp}, **opts)
        if say:
            sys.stderr.write(f"compare: {s} done in {time.perf_counter() - t0:.1f} s, stable "
                             f"fraction {maps[s].stable_fraction():.3f}\n")
    result = CompareResult(maps)
    if folder is not None:
        from ..files import atomic_write_text
        atomic_write_text(folder / JSON_NAME, json.dumps(result.to_json_dict(),
                                                         allow_nan=False) + "\n",
                          "compare output")
    return result
