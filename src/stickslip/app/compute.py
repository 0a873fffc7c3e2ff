"""The page's values -> validated API calls, and what the page shows or downloads.

No web framework here: every value from the page goes through the same validation as the
CLI (``stickslip.validation``, ``SimSettings``, ``Strategy.check_gains``, ``Parameters``),
and an error is a :class:`FieldError` naming the field it belongs to, so the page shows
its one-line message beside that field. The page's limits (horizon, grid size) keep a
request from starting unbounded work.
"""
from __future__ import annotations

import base64
import binascii
import json
import shlex
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import validation as v
from ..control.controllers import STRATEGIES, gain_bounds, get_strategy
from ..core.metrics import verdict  # noqa: F401 (the page's verdict: C.verdict)
from ..core.simulation import SimSettings
from ..models.parameters import DrillString, Parameters

#: the page's horizon limit [s]: a longer run is `stickslip simulate`'s job
MAX_DURATION = 2000.0
#: points of a map computed from the page (a tuned map tunes every point: fewer)
MAX_MAP_POINTS = 400
MAX_TUNED_POINTS = 100
#: samples of a displayed time series (the CSV download uses the CLI's 0.01 s)
DISPLAY_SAMPLES = 2000
CSV_SAMPLE_INTERVAL = 0.01
#: a log uploaded from the page (bytes)
MAX_UPLOAD_BYTES = 50 * 10 ** 6
#: the finest string the page runs (an uploaded 5000-element one held a request for 63 s;
#: 1000 elements run a preview in about a second)
MAX_PAGE_ELEMENTS = 1000

STRATEGY_NAMES = ("imposed", *STRATEGIES)
GAIN_FIELDS = ("kP", "kD", "kW", "kP1", "kP2", "kD1", "kD2")
#: docs/model.md §8's starting guess for every gain family, the page's defaults
DEFAULT_GAINS = {"kP": 1e4, "kD": 100.0, "kW": 10.0, "kP1": 1e4, "kP2": 0.0, "kD1": 100.0,
                 "kD2": 0.0}
FIELDS = ("rpm", "wob", "init", "duration", "window_start", "strategy", "string",
          *GAIN_FIELDS, "map_rpm", "map_wob", "map_method", "map_file", "log_file")
#: the example strings, shipped with the package (the repository's ``examples/`` links here)
EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "examples"


class FieldError(v.InputError):
    """An InputError that belongs to one field of the page (``field``; ``""``: none)."""

    def __init__(self, field: str, message: str):
        super().__init__(message)
        self.field = field


def attribute(e: Exception) -> FieldError:
    """An InputError from any layer as a FieldError: the field is the parameter the message
    starts with (the validation layer names it first), else none."""
    if isinstance(e, FieldError):
        return e
    msg = v.one_line(e)
    first = msg.split(" ", 1)[0].strip(":,'\"").removeprefix("--").replace("-", "_")
    return FieldError(first if first in FIELDS else "", msg)


def _number(name: str, text, unit: str = "") -> float:
    """A number typed into the page (text or number) -> float, validated as the CLI does."""
    if isinstance(text, str):
        s = text.strip()
        try:
            text = float(s)
        except ValueError:
            raise FieldError(name, f"{name} must be a number{' [' + unit + ']' if unit else ''}, "
                                   f"got {s!r}") from None
    if text is None:
        raise FieldError(name, f"{name} is empty: give a number{' [' + unit + ']' if unit else ''}")
    try:
        return v.number(name, text, unit=unit)
    except v.InputError as e:
        raise FieldError(name, str(e)) from None


# --- the string -------------------------------------------------------------------------------
def examples() -> list[Path]:
    return sorted(EXAMPLES.glob("*.toml")) if EXAMPLES.is_dir() else []


def string_options(config=None) -> list[dict]:
    """The string choices: the study's (or the --config file's), each example, an upload."""
    first = ({"label": f"config {Path(config).name}", "value": "config"} if config else
             {"label": "the study's (lumped 2-DOF)", "value": "study"})
    opts = [first] + [{"label": f"example {p.name}", "value": f"example:{p.name}"}
                      for p in examples()]
    return opts + [{"label": "uploaded TOML", "value": "upload"}]


def decode_upload(contents: str | None, what: str, field_name: str) -> bytes:
    """The bytes of a ``dcc.Upload`` value (``data:...;base64,XXXX``)."""
    if not contents:
        raise FieldError(field_name, f"{what}: no file uploaded yet")
    try:
        data = base64.b64decode(contents.split(",", 1)[1], validate=True)
    except (IndexError, binascii.Error):
        raise FieldError(field_name, f"{what}: the upload is not a file") from None
    if len(data) > MAX_UPLOAD_BYTES:
        raise FieldError(field_name, f"{what}: the file is larger than "
                                     f"{MAX_UPLOAD_BYTES / 1e6:g} MB")
    return data


def load_string(choice: str, *, config=None, upload=None, upload_name=None) -> Parameters:
    """The parameters of a string choice (see :func:`string_options`)."""
    try:
        if choice == "study":
            return Parameters()
        if choice == "config" and config:
            return Parameters.from_toml(config)
        if isinstance(choice, str) and choice.startswith("example:"):
            name = choice.split(":", 1)[1]
            paths = {p.name: p for p in examples()}
            if name not in paths:
                raise v.InputError(f"string: no example named {name!r}")
            return Parameters.from_toml(paths[name])
        if choice == "upload":
            data = decode_upload(upload, "string", "string")
            source = f"uploaded {Path(upload_name or 'file').name}"
            try:
                table = tomllib.loads(data.decode("utf-8"))
            except (UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
                raise v.InputError(f"{source} is not valid TOML: {v.one_line(e)}") from None
            params = Parameters.from_dict(table, source=source)
            elements = params.chain().elements
            if elements > MAX_PAGE_ELEMENTS:
                raise v.InputError(f"{source} has {elements} elements; the page runs strings "
                                   f"of at most {MAX_PAGE_ELEMENTS} (larger max_element_length, "
                                   "or the command line for finer strings)")
            return params
    except v.InputError as e:
        raise FieldError("string", f"string: {v.one_line(e)}") from None
    raise FieldError("string", f"string must be one of the listed choices, got {choice!r}")


# --- the operating point ----------------------------------------------------------------------
@dataclass
class Point:
    """Everything a run needs, validated: interface units (RPM, kN, s)."""

    rpm: float
    wob: float
    init: str = "rest"
    settings: SimSettings = field(default_factory=SimSettings)
    strategy: str = "imposed"
    gains: dict | None = None
    params: Parameters = field(default_factory=Parameters)

    @property
    def control(self):
        return None if self.strategy == "imposed" else get_strategy(self.strategy).law(self.gains)


def read_gains(strategy: str, values: dict) -> dict | None:
    """The strategy's free gains from the page: each a number within its bounds."""
    if strategy == "imposed":
        return None
    out = {}
    for p in get_strategy(strategy).params:
        g, (lo, hi), unit = p.name, p.bounds, p.unit
        x = _number(g, values.get(g), unit)
        try:
            out[g] = v.in_range(g, x, lo, hi, unit=unit)
        except v.InputError as e:
            raise FieldError(g, str(e)) from None
    try:
        get_strategy(strategy).law(out)  # cross-checks (e.g. kW needs a wob source)
    except v.InputError as e:
        raise attribute(e) from None
    return out


def read_point(values: dict, params: Parameters) -> Point:
    """A validated :class:`Point` from the page's raw values (a dict by field name)."""
    try:
        strategy = v.choice("strategy", values.get("strategy"), STRATEGY_NAMES)
        init = v.choice("init", values.get("init"), ("rest", "steady"))
    except v.InputError as e:
        raise attribute(e) from None
    rpm = _number("rpm", values.get("rpm"), "RPM")
    wob = _number("wob", values.get("wob"), "kN")
    duration = _number("duration", values.get("duration"), "s")
    if duration > MAX_DURATION:
        raise FieldError("duration", f"duration must be at most {MAX_DURATION:g} s on this page "
                                     f"(use `stickslip simulate` for longer), got {duration:g} s")
    ws = values.get("window_start")
    ws = None if ws is None or (isinstance(ws, str) and not ws.strip()) else \
        _number("window_start", ws, "s")
    gains = read_gains(strategy, values)
    try:
        settings = SimSettings(duration=duration, window_start=ws)
    except v.InputError as e:
        raise attribute(e) from None
    return Point(rpm=rpm, wob=wob, init=init, settings=settings, strategy=strategy,
                 gains=gains, params=params)


def simulate_point(p: Point, sample_interval: float | None = None):
    """The run of ``p`` (recorded: ``DISPLAY_SAMPLES`` samples over the horizon unless
    ``sample_interval`` [s] is given). The metrics never depend on the sampling."""
    from ..core.simulation import simulate
    si = sample_interval or p.settings.duration / DISPLAY_SAMPLES
    try:
        return simulate(p.rpm, p.wob, control=p.control, params=p.params, init=p.init,
                        settings=p.settings, record=True, sample_interval=si)
    except v.InputError as e:
        if not isinstance(p.params.string, DrillString):
            raise FieldError("string", f"string: {v.one_line(e)}") from None
        raise attribute(e) from None


def numbers(run) -> dict:
    """SSS, stick fraction, period (None where undefined) and how the run ended."""
    d = run.to_dict()
    return {k: d[k] for k in ("sss", "stick_fraction", "period_s", "status", "bit_rpm_min",
                              "bit_rpm_max")}


def modes_lines(params: Parameters, count: int = 5) -> list[str]:
    """The string's first natural frequencies (fixed top), for a string from geometry."""
    from ..models.modes import modes
    chain = params.chain()
    r = modes(chain, "fixed", min(count, chain.elements))
    return [f"mode {j}: {w / (2 * np.pi):.4g} Hz ({w:.4g} rad/s, period {2 * np.pi / w:.4g} s)"
            for j, w in enumerate(r.omega, start=1)]


def cost_note(params: Parameters) -> str:
    """Why a run on a string from geometry takes longer than on the 2-DOF, and what helps."""
    n = params.chain().elements
    return (f"{n} elements ({n + 1} nodes): each run integrates every node, so it takes longer "
            f"than on the study's 2-DOF; a shorter horizon keeps the page quick.")


# --- downloads ---------------------------------------------------------------------------------
def _toml_value(x) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        return repr(float(x))
    if isinstance(x, str):
        return json.dumps(x)
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_toml_value(y) for y in x) + "]"
    raise TypeError(f"cannot write {type(x).__name__} as TOML")


def to_toml(table: dict, prefix: str = "") -> str:
    """A nested mapping (scalars, lists, tables, lists of tables) as TOML text."""
    scalars = {k: x for k, x in table.items()
               if not isinstance(x, dict) and not (isinstance(x, list) and x and
                                                   isinstance(x[0], dict))}
    lines = [f"{k} = {_toml_value(x)}" for k, x in scalars.items() if x is not None]
    for k, x in table.items():
        name = f"{prefix}.{k}" if prefix else k
        if isinstance(x, dict):
            lines += ["", f"[{name}]", to_toml(x, name).strip("\n")]
        elif isinstance(x, list) and x and isinstance(x[0], dict):
            for item in x:
                lines += ["", f"[[{name}]]", to_toml(item, name).strip("\n")]
    return "\n".join(lines).strip("\n") + "\n"


def settings_toml(p: Point) -> str:
    """The current string and bit-rock law as a ``--config`` file; the operating point,
    strategy and gains as comments (the command line carries them)."""
    head = ["# stickslip explore: the settings on screen; run it again with", f"#   {command_line(p)}",
            f"# operating point: {_fmt(p.rpm)} RPM, {_fmt(p.wob)} kN, init {p.init}, "
            f"duration {_fmt(p.settings.duration)} s, strategy {p.strategy}"
            + (f", gains {_gains_text(p.gains)}" if p.gains else ""), ""]
    return "\n".join(head) + to_toml(p.params.to_dict())


def _fmt(x) -> str:
    s = repr(float(x))
    return s[:-2] if s.endswith(".0") else s


def _gains_text(gains: dict) -> str:
    return ",".join(f"{g}={_fmt(x)}" for g, x in gains.items())


def command_line(p: Point, config: str = "stickslip_settings.toml",
                 csv: str = "stickslip_run.csv") -> str:
    """The ``stickslip simulate`` command that runs ``p`` (with the downloaded TOML)."""
    args = ["stickslip", "simulate", "--config", config, "--rpm", _fmt(p.rpm),
            "--wob", _fmt(p.wob), "--init", p.init, "--duration", _fmt(p.settings.duration)]
    if p.settings.window_start is not None:
        args += ["--window-start", _fmt(p.settings.window_start)]
    if p.strategy != "imposed":
        args += ["--strategy", p.strategy, "--gains", _gains_text(p.gains)]
    return shlex.join(args + ["--csv", csv])


def csv_text(p: Point) -> str:
    """The time series of ``p`` as ``stickslip simulate --csv`` writes it (0.01 s)."""
    from ..core.results import runs_csv_text
    return runs_csv_text([simulate_point(p, CSV_SAMPLE_INTERVAL)])


# --- maps --------------------------------------------------------------------------------------
def map_request(p: Point, rpm_text: str, wob_text: str, method: str, tuned: bool) -> dict:
    """Keyword arguments of :func:`stickslip.sweeps.maps.run_map` for the page's map settings,
    validated (same grid syntax as ``stickslip map``) and within the page's limits."""
    from ..sweeps.maps import _request
    try:
        method = v.choice("map_method", method, ("nonlinear", "linear"))
    except v.InputError as e:
        raise attribute(e) from None
    try:
        rpm = v.grid_range("map_rpm", rpm_text, unit="RPM", strictly_positive=True)
    except v.InputError as e:
        raise FieldError("map_rpm", str(e)) from None
    try:
        wob = v.grid_range("map_wob", wob_text, unit="kN", minimum=0.0)
    except v.InputError as e:
        raise FieldError("map_wob", str(e)) from None
    tuned = bool(tuned) and p.strategy != "imposed" and method == "nonlinear"
    cap = MAX_TUNED_POINTS if tuned else MAX_MAP_POINTS
    if rpm.size * wob.size > cap:
        raise FieldError("map_rpm", f"map: at most {cap} points from this page"
                                    f"{' (tuned)' if tuned else ''}, got {wob.size} wob x "
                                    f"{rpm.size} rpm = {rpm.size * wob.size}; use "
                                    f"`stickslip map` for larger grids")
    kwargs = dict(strategy=p.strategy, rpm=rpm, wob=wob, init=p.init, method=method,
                  params=p.params, settings=p.settings, gains=None if tuned else p.gains)
    try:
        _request(kwargs["strategy"], rpm, wob, p.init, method, p.params, p.settings,
                 kwargs["gains"], None, False, 0)
    except v.InputError as e:
        raise attribute(e) from None
    return kwargs


def point_from_map(result, rpm: float, wob: float) -> Point:
    """The point of a map's cell, as the map computed it (its string, settings, gains)."""
    j = int(np.argmin(np.abs(result.rpm - rpm)))
    i = int(np.argmin(np.abs(result.wob - wob)))
    gains = json.loads(result.dataset.attrs.get("gains", "null"))
    if result.tuned:
        gains = {g: float(a[i, j]) for g, a in result.gains.items()}
    return Point(rpm=float(result.rpm[j]), wob=float(result.wob[i]), init=result.init,
                 settings=result.settings, strategy=result.strategy,
                 gains=gains if result.strategy != "imposed" else None, params=result.params)


def map_hover(result) -> list[list[str]]:
    """Per-cell hover text: the point, its severity and status, a tuned map's gains."""
    linear = result.method == "linear"
    z = result.max_real_eig if linear else result.sss
    gains = result.gains if result.tuned else {}
    text = []
    for i, w in enumerate(result.wob):
        row = []
        for j, r in enumerate(result.rpm):
            s = f"{_fmt(r)} RPM, {_fmt(w)} kN<br>"
            zz = z[i, j]
            s += (f"max Re(eig) {zz:.4g} 1/s" if linear else
                  f"SSS {zz:.4f}" if np.isfinite(zz) else "SSS undefined")
            s += f"<br>status {result.status[i, j]}"
            for g, a in gains.items():
                s += f"<br>{g} = {a[i, j]:.5g} {gain_bounds(g)[2]}"
            row.append(s)
        text.append(row)
    return text
