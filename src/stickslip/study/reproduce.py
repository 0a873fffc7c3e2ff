"""``stickslip reproduce``: the whole study end to end (docs/model.md §10).

Stages, each writing a PNG and the NetCDF behind it into the output folder:

 1. the bit-rock torque curve            fig01_bit_rock
 2. bit speed vs time, 60/100/140 RPM   fig02_time_series
 3. imposed-speed map from rest          fig03_imposed
 4. imposed-speed map from steady        fig04_imposed_steady
 5. linearized imposed-speed map         fig05_linear
 6. S1 tuned map, fixed initial guess    fig06a_s1;  and with warm start  fig06b_s1_warm
 7-9. S2, S3, S4 tuned maps              fig07_s2, fig08_s3, fig09_s4
10. S2 and S3 against the kW bound and the reading of the weight-on-bit limit
                                         fig10_sensitivity

then ``summary.json`` (table 10, with each stage's fingerprint), ``report.md`` and a
self-contained ``report.html``. One run at a time per output folder (``.reproduce.lock``).
A stage whose NetCDF is already there with the same fingerprint (same parameters, grid,
settings, seed, version) is reused, so an interrupted run resumes; a map interrupted midway
resumes from its checkpoint. The summary holds no timings, so the same seed gives the same
``summary.json``; timings go to the report's provenance.
"""
from __future__ import annotations

import json
import os
import platform
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from .. import __version__
from .. import validation as v
from ..sweeps.checkpoint import fingerprint
from ..control.controllers import WOB_LIMIT_MODES, check_bounds, get_strategy, parameters
from ..files import atomic_write_text, write_netcdf
from ..sweeps.maps import MapResult, run_map
from ..models.parameters import Parameters
from ..progress import wants_bar
from ..core.simulation import SimSettings, simulate_batch

#: kW upper bounds [kN·s/rad] of the sensitivity stage: 1 ... 1e3, the last the study's
SENSITIVITY_KW = (1.0, 10.0, 100.0, 1000.0)
SENSITIVITY_STRATEGIES = ("s2", "s3")
TIME_SERIES_RPM = (60.0, 100.0, 140.0)
TIME_SERIES_WOB = 245.0
#: the lock file of a running reproduce, in its output folder
LOCK_NAME = ".reproduce.lock"


@dataclass(frozen=True)
class Plan:
    """Grids and tuning effort of a run. ``quick`` coarsens the tuned maps only: the
    imposed-speed and linear maps are cheap and keep the study's grid."""

    quick: bool = False
    seed: int = 0
    rpm: tuple = tuple(np.linspace(40.0, 160.0, 10))
    wob: tuple = tuple(np.linspace(100.0, 300.0, 10))
    tuned_rpm: tuple = tuple(np.linspace(40.0, 160.0, 10))
    tuned_wob: tuple = tuple(np.linspace(100.0, 300.0, 10))
    tune_options: dict = field(default_factory=dict)
    #: the user's tuning bounds {gain: (lo, hi)}, applied to every strategy with that gain
    bounds: dict = field(default_factory=dict)
    wob_limit_mode: str = "saturate"
    #: the sensitivity stage: kW upper bounds [kN·s/rad], and every SENSITIVITY_STEP-th
    #: speed and weight-on-bit of the tuned grid (a subset, so the tuned maps' own points
    #: are reused where the bound and the reading are theirs)
    sensitivity_kw: tuple = SENSITIVITY_KW
    sensitivity_step: int = 2

    @classmethod
    def make(cls, quick: bool, seed: int, bounds=None, wob_limit_mode="saturate") -> "Plan":
        seed = v.integer("seed", seed, minimum=0)
        b = check_plan_bounds(bounds)
        mode = v.choice("wob_limit_mode", wob_limit_mode, WOB_LIMIT_MODES)
        if not quick:
            return cls(seed=seed, bounds=b, wob_limit_mode=mode)
        return cls(quick=True, seed=seed, tuned_rpm=tuple(np.linspace(40.0, 160.0, 4)),
                   tuned_wob=tuple(np.linspace(100.0, 300.0, 4)), tune_options={"starts": 2},
                   bounds=b, wob_limit_mode=mode)

    def strategy_bounds(self, name: str, **extra) -> dict | None:
        """The user's bounds of the gains ``name`` has (and ``extra``), or None if none."""
        gains = get_strategy(name).gains
        b = {g: tuple(x) for g, x in {**self.bounds, **extra}.items() if g in gains}
        return b or None

    def map_extra(self, name: str) -> dict:
        """Tuned-map arguments beyond the study's defaults (none by default, so the stage
        fingerprints of a default run do not change)."""
        d = {}
        b = self.strategy_bounds(name)
        if b:
            d["bounds"] = b
        if self.wob_limit_mode != "saturate":
            d["wob_limit_mode"] = self.wob_limit_mode
        return d


def check_plan_bounds(bounds) -> dict:
    """``{gain: (lo, hi)}`` for a whole study: every name a gain of some strategy, each pair
    valid for every strategy that has it (:func:`stickslip.control.controllers.check_bounds`)."""
    if bounds is None:
        return {}
    if not isinstance(bounds, dict):
        raise v.InputError("bounds must be a mapping {gain: (lo, hi)}")
    declared = parameters()
    known = sorted(declared)
    out = {}
    for name, pair in bounds.items():
        if name not in known:
            raise v.InputError(f"bounds: unknown gain {name!r}; allowed: {', '.join(known)}")
        out[name] = tuple(float(x) for x in declared[name].check_pair(pair))
    return out


@dataclass
class Stage:
    key: str            # summary key (maps) or figure name
    figure: str         # file stem
    title: str
    kind: str           # "bit_rock", "time_series", "map"
    map_args: dict = field(default_factory=dict)


def stages(plan: Plan) -> list[Stage]:
    g = {"rpm": np.array(plan.rpm), "wob": np.array(plan.wob)}
    t = {"rpm": np.array(plan.tuned_rpm), "wob": np.array(plan.tuned_wob),
         "seed": plan.seed, "tune_options": dict(plan.tune_options) or None}
    out = [Stage("bit_rock", "fig01_bit_rock", "Bit-rock torque", "bit_rock"),
           Stage("time_series", "fig02_time_series", "Bit speed vs time", "time_series"),
           Stage("imposed", "fig03_imposed", "Imposed speed, from rest", "map",
                 dict(strategy="imposed", init="rest", **g)),
           Stage("imposed_steady", "fig04_imposed_steady", "Imposed speed, from steady", "map",
                 dict(strategy="imposed", init="steady", **g)),
           Stage("linear", "fig05_linear", "Linearized imposed speed", "map",
                 dict(strategy="imposed", method="linear", **g)),
           Stage("s1", "fig06a_s1", "S1 tuned from the fixed initial guess", "map",
                 dict(strategy="s1", warm_start=False, **t)),
           Stage("s1_warm", "fig06b_s1_warm", "S1 tuned with warm start", "map",
                 dict(strategy="s1", warm_start=True, **t))]
    for st in out:
        if st.kind == "map" and st.map_args["strategy"] != "imposed":
            st.map_args.update(plan.map_extra(st.map_args["strategy"]))
    for i, s in enumerate(("s2", "s3", "s4")):
        out.append(Stage(s, f"fig0{7 + i}_{s}", f"{s.upper()} tuned", "map",
                         dict(strategy=s, warm_start=False, **t, **plan.map_extra(s))))
    out.append(Stage("sensitivity", "fig10_sensitivity",
                     "S2 and S3 against the kW bound and the reading of the limit",
                     "sensitivity", dict(sensitivity_args(plan), seed=plan.seed,
                                         tune_options=t["tune_options"],
                                         tuned_rpm=t["rpm"], tuned_wob=t["wob"])))
    return out


def sensitivity_args(plan: Plan) -> dict:
    """What the sensitivity stage computes: the coarse grid, the kW bounds, the readings."""
    k = plan.sensitivity_step
    return {"rpm": np.array(plan.tuned_rpm)[::k], "wob": np.array(plan.tuned_wob)[::k],
            "kw_bounds": np.array(plan.sensitivity_kw), "modes": list(WOB_LIMIT_MODES),
            "strategies": list(SENSITIVITY_STRATEGIES),
            "bounds": {g: list(x) for g, x in plan.bounds.items()}}


def _stage_fingerprint(stage: Stage, params: Parameters, settings: SimSettings) -> str:
    return fingerprint({"stage": stage.key, "args": stage.map_args, "version": __version__,
                        "parameters": params.to_dict(), "settings": settings.to_dict()})


def _save_dataset(ds: xr.Dataset, path: Path):
    write_netcdf(ds, path)


def _reusable(path: Path, fp: str):
    if not path.is_file():
        return None
    try:
        ds = xr.load_dataset(path, engine="h5netcdf")
    except Exception:  # unreadable or foreign: recompute (the write is atomic, so rare)
        return None
    return ds if ds.attrs.get("reproduce_fingerprint") == fp else None


def _bit_rock_data(params: Parameters) -> xr.Dataset:
    w = np.linspace(0.0, 20.0, 401)
    wobs = np.array([100.0, 200.0, 245.0, 300.0])
    tq = np.array([params.bit_rock.torque(w, W) for W in wobs])
    return xr.Dataset({"bit_torque": (("wob", "bit_speed"), tq, {"units": "N m",
                                                                  "long_name": "bit-rock torque T_bit"})},
                      coords={"wob": ("wob", wobs, {"units": "kN"}),
                              "bit_speed": ("bit_speed", w, {"units": "rad/s"})})


def _time_series_data(params, settings, workers) -> xr.Dataset:
    b = simulate_batch(list(TIME_SERIES_RPM), [TIME_SERIES_WOB] * 3, params=params,
                       settings=settings, record=True, sample_interval=0.02, workers=workers)
    runs = list(b)
    ds = xr.Dataset(coords={"rpm": ("rpm", np.array(TIME_SERIES_RPM), {"units": "RPM"}),
                            "time": ("time", b.t, {"units": "s"})})
    for name, unit in (("bit_speed", "rad/s"), ("top_speed", "rad/s"), ("twist", "rad"),
                       ("top_torque", "N m"), ("bit_torque", "N m")):
        ds[name] = (("rpm", "time"), np.array([r.series[name] for r in runs]), {"units": unit})
    ds["sss"] = ("rpm", np.array([r.sss for r in runs]), {"units": "1"})
    ds["stick_fraction"] = ("rpm", np.array([r.stick_fraction for r in runs]), {"units": "1"})
    ds["period_s"] = ("rpm", np.array([r.period_s for r in runs]), {"units": "s"})
    ds.attrs["wob_kN"] = TIME_SERIES_WOB
    ds.attrs["init"] = "rest"
    return ds


def _runs_from_dataset(ds: xr.Dataset):
    """SimulationResult objects for plotting fig. 2 from its (possibly reloaded) data."""
    from ..core.results import SimulationResult
    runs = []
    for i, rpm in enumerate(ds["rpm"].values):
        series = {k: ds[k].values[i] for k in ("bit_speed", "top_speed", "twist", "top_torque",
                                                "bit_torque")}
        runs.append(SimulationResult(rpm=float(rpm), wob=float(ds.attrs["wob_kN"]),
                                     metrics={"sss": float(ds["sss"].values[i])},
                                     t=ds["time"].values, series=series, init="rest"))
    return runs


def map_summary(m: MapResult) -> dict:
    if m.method == "linear":
        e = m.max_real_eig
        return {"stable_fraction": m.stable_fraction(), "max_real_eig": float(np.nanmax(e)),
                "points": int(e.size)}
    s = m.sss
    d = {"max_sss": float(np.nanmax(s)) if np.isfinite(s).any() else None,
         "stable_fraction": m.stable_fraction(), "points": int(s.size),
         "diverged": int(np.sum(m.status == "diverged")),
         "stalled": int(np.sum(m.status == "stalled"))}
    if m.tuned:
        d["gain_ranges"] = {k: [float(np.nanmin(a)), float(np.nanmax(a))] for k, a in m.gains.items()}
        d["max_cost"] = float(np.nanmax(m["cost"]))
    return d


def _map_numbers(m_sss, m_status, tol) -> tuple[float, float | None]:
    from ..core.metrics import is_stable
    st = is_stable(m_sss, m_status, tol)
    mx = float(np.nanmax(m_sss)) if np.isfinite(m_sss).any() else None
    return float(np.mean(st)), mx


def _sensitivity_data(plan: Plan, params, settings, maps, workers,
                      executor=None) -> xr.Dataset:
    """S2 and S3 tuned on the coarse grid for every kW upper bound under both readings of
    the weight-on-bit limit. Points of a tuned map are tuned independently (cold, no warm
    start), so where the bound and the reading are the tuned map's own, its values at the
    coarse grid's points are exactly what a fresh run would give: they are reused."""
    a = sensitivity_args(plan)
    k = plan.sensitivity_step
    kws, modes, strats = a["kw_bounds"], a["modes"], a["strategies"]
    shape = (len(strats), len(modes), len(kws))
    frac, mx, kw_max = np.full(shape, np.nan), np.full(shape, np.nan), np.full(shape, np.nan)
    reused = np.zeros(shape, dtype=np.int64)
    tol = settings.stable_tol
    for i, name in enumerate(strats):
        strat = get_strategy(name)
        main = maps[name].dataset.isel(rpm=slice(None, None, k), wob=slice(None, None, k))
        main_b = check_bounds(strat, plan.strategy_bounds(name))
        lo = plan.bounds.get("kW", (0.0, None))[0]
        for j, mode in enumerate(modes):
            for q, hi in enumerate(kws):
                b = plan.strategy_bounds(name, kW=(min(lo, float(hi)), float(hi)))
                if mode == plan.wob_limit_mode and check_bounds(strat, b) == main_b:
                    sss, status, kw = (main["sss"].values, main["status"].values,
                                       main["gain_kW"].values)
                    reused[i, j, q] = 1
                else:
                    m = run_map(name, a["rpm"], a["wob"], params=params, settings=settings,
                                seed=plan.seed, tune_options=dict(plan.tune_options) or None,
                                bounds=b, wob_limit_mode=mode, checkpoint=False,
                                progress=False, workers=workers, executor=executor)
                    sss, status, kw = m.sss, m.status, m.gains["kW"]
                f, x = _map_numbers(sss, status, tol)
                frac[i, j, q] = f
                mx[i, j, q] = np.nan if x is None else x
                kw_max[i, j, q] = float(np.max(kw))
    s1 = maps["s1"].dataset.isel(rpm=slice(None, None, k), wob=slice(None, None, k))
    s1_frac, s1_max = _map_numbers(s1["sss"].values, s1["status"].values, tol)
    dims = ("strategy", "wob_limit_mode", "kw_bound")
    return xr.Dataset(
        {"stable_fraction": (dims, frac, {"units": "1", "long_name": "stable fraction of "
                                          "the coarse grid (SSS < stable_tol, not stalled or "
                                          "infeasible)"}),
         "max_sss": (dims, mx, {"units": "1", "long_name": "largest SSS on the coarse grid"}),
         "max_tuned_kw": (dims, kw_max, {"units": "kN·s/rad",
                                         "long_name": "largest tuned kW on the coarse grid"}),
         "reused": (dims, reused, {"long_name": "1: the tuned map's own points, reused"})},
        coords={"strategy": ("strategy", np.array(strats, dtype=object)),
                "wob_limit_mode": ("wob_limit_mode", np.array(modes, dtype=object)),
                "kw_bound": ("kw_bound", np.asarray(kws, float),
                             {"units": "kN·s/rad", "long_name": "upper bound of kW"}),
                "rpm": ("rpm", np.asarray(a["rpm"], float), {"units": "RPM"}),
                "wob": ("wob", np.asarray(a["wob"], float), {"units": "kN"})},
        attrs={"s1_stable_fraction": s1_frac,
               "s1_max_sss": np.nan if s1_max is None else s1_max,
               "wob_limit": 0.2, "main_wob_limit_mode": plan.wob_limit_mode})


def sensitivity_summary(ds: xr.Dataset) -> dict:
    """The summary's ``sensitivity`` block from the stage's dataset."""
    num = lambda x: None if not np.isfinite(x) else float(x)  # noqa: E731
    out = {"kw_bounds": [float(x) for x in ds["kw_bound"].values],
           "grid": {"rpm": [float(x) for x in ds["rpm"].values],
                    "wob": [float(x) for x in ds["wob"].values]},
           "s1": {"stable_fraction": num(ds.attrs["s1_stable_fraction"]),
                  "max_sss": num(ds.attrs["s1_max_sss"])}}
    for si, name in enumerate(ds["strategy"].values):
        out[str(name)] = {
            str(mode): {key: [num(x) for x in ds[var].values[si, mi]]
                        for key, var in (("stable_fraction", "stable_fraction"),
                                         ("max_sss", "max_sss"),
                                         ("max_tuned_kw", "max_tuned_kw"))}
            for mi, mode in enumerate(ds["wob_limit_mode"].values)}
    return out


@dataclass
class ReproduceResult:
    out: Path
    summary: dict
    timings: dict
    reused: list
    figures: dict


def run_reproduce(out="results", *, quick=False, seed=0, params: Parameters | None = None,
                  workers=None, progress=None, bounds: dict | None = None,
                  wob_limit_mode: str = "saturate", executor=None) -> ReproduceResult:
    """Run every stage into ``out`` and write summary.json, report.md and report.html.
    The folder is locked for the whole run (a second run into it is refused), and the
    summary and report are written only if every stage's file holds this run's data.
    ``bounds`` ``{gain: (lo, hi)}`` apply to every tuned strategy with that gain;
    ``wob_limit_mode`` is the reading of the weight-on-bit limit of the tuned maps;
    ``executor`` (a ``concurrent.futures`` executor or a dask Client) runs the maps' cases."""
    params = params or Parameters()
    settings = SimSettings()
    plan = Plan.make(bool(quick), seed, bounds, wob_limit_mode)
    if not isinstance(out, (str, os.PathLike)) or os.fspath(out) == "":
        # Path("") is the current folder: an empty --out must not write there unasked
        raise v.InputError(f"--out must be a folder path, got {out!r}")
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise v.InputError(f"--out: cannot create folder {out}: {e.strerror}") from None
    from ..files import check_writable
    check_writable(out / "summary.json", "--out")
    with _folder_lock(out):
        return _run_all(out, params, settings, plan, workers, progress, executor)


@contextmanager
def _folder_lock(out: Path):
    """One run per output folder: a second ``reproduce`` into the same folder is refused at
    once (it would overwrite the first one's stages under its summary). The lock is an
    advisory ``flock`` on ``.reproduce.lock``, released (and the file removed) at the end."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock; the fingerprint check below still holds
        yield
        return
    path = out / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise v.InputError(f"--out: folder {out} is in use by another running stickslip "
                           f"reproduce; wait for it to finish or choose another --out") from None
    try:
        yield
    finally:
        try:
            os.unlink(path)
        except FileNotFoundError:
            pass
        os.close(fd)


def _check_stage_files(all_stages, fingerprints: dict, out: Path):
    """Every stage's NetCDF in ``out`` still holds the data this run describes (its
    fingerprint), checked just before the summary and the report are written."""
    for st in all_stages:
        nc = out / f"{st.figure}.nc"
        try:
            with xr.open_dataset(nc, engine="h5netcdf") as ds:
                got = ds.attrs.get("reproduce_fingerprint")
        except Exception:  # missing or unreadable
            got = None
        if got != fingerprints[st.key]:
            raise v.InputError(f"--out: {nc} no longer holds the data of this run (another "
                               f"run wrote it?); the summary and report were not written; "
                               f"run again")


def _run_all(out: Path, params, settings, plan: Plan, workers, progress,
             executor=None) -> ReproduceResult:
    from ..plotting import figures as plotting
    from .narrative import build_report
    from .report import to_html, to_markdown

    timings, reused, figures, maps = {}, [], {}, {}
    all_stages = stages(plan)
    show = wants_bar(progress)
    data = {}
    for i, st in enumerate(all_stages, 1):
        if show:  # one line per stage; a map draws its own point bar beneath it
            sys.stderr.write(f"[{i}/{len(all_stages)}] {st.figure}: {st.title}\n")
        ds, seconds, was_reused = _run_stage(st, params, settings, out, workers, progress,
                                             plan, maps, executor)
        data[st.key] = ds
        if st.kind == "map":
            maps[st.key] = MapResult(ds)
        figures[st.key] = f"{st.figure}.png"
        timings[st.key] = seconds
        if was_reused:
            reused.append(st.key)
        if show:
            sys.stderr.write(f"      {'reused' if was_reused else f'{seconds:.1f} s'}\n")
    # every SSS map on one colour scale, so the strategies compare at a glance
    top = max((float(np.nanmax(m.sss)) for m in maps.values()
               if m.method != "linear" and np.isfinite(m.sss).any()), default=None)
    for st in all_stages:
        png = out / f"{st.figure}.png"
        if st.kind == "map":
            maps[st.key].plot(png, title=st.title, sss_max=top)
        elif st.kind == "bit_rock":
            plotting.plot_bit_rock(params.bit_rock, path=png)
        elif st.kind == "sensitivity":
            plotting.plot_sensitivity(data[st.key], path=png)
        else:
            plotting.plot_runs(_runs_from_dataset(data[st.key]), path=png,
                               title=f"Bit speed vs time, imposed top-drive speed, "
                                     f"{TIME_SERIES_WOB:g} kN, from rest")

    fingerprints = {st.key: _stage_fingerprint(st, params, settings) for st in all_stages}
    _check_stage_files(all_stages, fingerprints, out)
    summary = {"strategies": {k: map_summary(m) for k, m in maps.items()},
               "stable_tol": settings.stable_tol, "seed": plan.seed, "quick": plan.quick,
               "version": __version__, "fingerprints": fingerprints,
               "sensitivity": sensitivity_summary(data["sensitivity"])}
    if plan.bounds or plan.wob_limit_mode != "saturate":  # recorded only when not the study's
        summary["bounds"] = {g: list(x) for g, x in plan.bounds.items()}
        summary["wob_limit_mode"] = plan.wob_limit_mode
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, sort_keys=True) + "\n")
    prov = {"version": __version__, "seed": plan.seed, "quick": plan.quick,
            "python": platform.python_version(), "machine": platform.machine(),
            "timings_s": timings, "reused": reused, "fingerprints": fingerprints}
    atomic_write_text(out / "provenance.json", json.dumps(prov, indent=2) + "\n")
    report = build_report(params, settings, plan, data, maps, summary, figures, prov)
    atomic_write_text(out / "report.md", to_markdown(report))
    atomic_write_text(out / "report.html", to_html(report, out))
    return ReproduceResult(out=out, summary=summary, timings=timings, reused=reused,
                           figures=figures)


def _run_stage(st: Stage, params, settings, out: Path, workers, progress, plan, maps,
               executor=None):
    """The stage's dataset, its compute time [s] and whether it was reused from ``out``.
    A reused stage reports the time it took when it was computed."""
    t0 = time.perf_counter()
    nc = out / f"{st.figure}.nc"
    fp = _stage_fingerprint(st, params, settings)
    ds = _reusable(nc, fp)
    if ds is not None:
        return ds, float(ds.attrs.get("compute_seconds", 0.0)), True

    def provenance():
        return {"reproduce_fingerprint": fp, "compute_seconds": time.perf_counter() - t0}

    if st.kind == "map":
        # run_map writes the NetCDF (with the fingerprint) before it removes the checkpoint
        m = run_map(params=params, settings=settings, checkpoint=out / f"{st.figure}.nc.ckpt",
                    out=nc, attrs=provenance, progress=progress, workers=workers,
                    executor=executor, **st.map_args)
        ds = m.dataset
    else:
        ds = (_bit_rock_data(params) if st.kind == "bit_rock"
              else _sensitivity_data(plan, params, settings, maps, workers, executor)
              if st.kind == "sensitivity"
              else _time_series_data(params, settings, workers))
        ds.attrs.update(provenance())
        _save_dataset(ds, nc)
    return ds, ds.attrs["compute_seconds"], False

