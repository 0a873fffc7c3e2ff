"""The page's callbacks: each a thin layer over :mod:`.compute` and the Python API.

An InputError is shown as its one-line message beside its field; any other exception as
one line under the numbers, never a traceback (the callback returns, the server lives).
"""
from __future__ import annotations

import functools
import math
import re
from pathlib import Path

import numpy as np
import plotly.graph_objects as go
from dash import Input, Output, State, ctx, html, no_update
from plotly.subplots import make_subplots

from .. import validation as v
from ..files import atomic_write_bytes
from ..models.systems import RPM
from . import compute as C
from .layout import MAP_FIELDS, POINT_FIELDS, SPACE_TIME_STYLE

POINT_INPUTS = ("rpm", "wob", "init", "duration", "window_start", "strategy", *C.GAIN_FIELDS)


def _num(x, fmt=".4f", unit=""):
    return "–" if x is None or not math.isfinite(x) else f"{x:{fmt}}{unit}"


def _messages(fields, err: Exception | None):
    """(per-field messages, general message) for an error (None: all clear)."""
    out = {f: "" for f in fields}
    general = ""
    if err is not None:
        e = C.attribute(err) if isinstance(err, v.InputError) else None
        if e is not None and e.field in out:
            out[e.field] = str(e)
        elif e is not None:
            general = str(e)
        else:
            general = f"internal error: {type(err).__name__}: {v.one_line(err)}"
    return [out[f] for f in fields], general


def _values(args) -> dict:
    return dict(zip(POINT_INPUTS, args))


def response_figure(run, title="") -> dict:
    """Speeds, torque on bit and weight-on-bit vs time, one shared time axis. A plain
    figure dict: building it through plotly's validated objects costs ~50 ms a move."""
    s, t = run.series, run.t

    def line(y, name, color, axis, legend=True):
        return {"type": "scatter", "mode": "lines", "x": t, "y": y, "name": name,
                "line": {"color": color}, "yaxis": axis, "showlegend": legend}

    data = [line(s["bit_speed"] / RPM, "bit", "#d62728", "y"),
            line(s["top_speed"] / RPM, "top drive", "#1f77b4", "y"),
            line(s["bit_torque"] / 1e3, "torque on bit", "#2ca02c", "y2", False),
            line(s["wob"], "weight-on-bit", "#9467bd", "y3", False)]
    layout = {"title": {"text": title}, "uirevision": "response",
              "margin": {"l": 60, "r": 10, "t": 40, "b": 40},
              "legend": {"orientation": "h", "y": 1.08},
              "xaxis": {"anchor": "y3", "title": {"text": "time [s]"}},
              "yaxis": {"domain": [0.68, 1.0], "title": {"text": "speed [RPM]"}},
              "yaxis2": {"domain": [0.36, 0.64], "title": {"text": "torque on bit [kN·m]"}},
              "yaxis3": {"domain": [0.0, 0.32], "title": {"text": "WOB [kN]"}}}
    return {"data": data, "layout": layout}


def space_time_figure(run) -> dict:
    """The speed along the string over time: node speed [RPM] against time (x) and depth
    (y, down; the node index where the depth is unknown), a plain figure dict as above.
    Every recorded sample is shown (the run keeps ``DISPLAY_SAMPLES``)."""
    depth = run.node_depth
    known = depth is not None and bool(np.all(np.isfinite(depth)))
    y = depth if known else np.arange(run.node_speed.shape[0], dtype=float)
    data = [{"type": "heatmap", "x": run.t, "y": y, "z": run.node_speed / RPM,
             "colorscale": "Viridis", "colorbar": {"title": {"text": "speed [RPM]"}},
             "hovertemplate": "t %{x:.2f} s<br>" + ("depth %{y:.1f} m" if known else "node %{y}")
                              + "<br>%{z:.1f} RPM<extra></extra>"}]
    layout = {"title": {"text": "speed along the string"}, "uirevision": "space-time",
              "margin": {"l": 60, "r": 10, "t": 40, "b": 40},
              "xaxis": {"title": {"text": "time [s]"}},
              "yaxis": {"title": {"text": "depth [m]" if known else "node (0 = top-drive)"},
                        "autorange": "reversed"}}
    return {"data": data, "layout": layout}


def is_multi_node(run) -> bool:
    """A run on a string of more than one element (more than two nodes)."""
    return getattr(run, "node_speed", None) is not None and run.node_speed.shape[0] > 2


def empty_figure(text="") -> go.Figure:
    fig = go.Figure()
    fig.update_layout(xaxis={"visible": False}, yaxis={"visible": False},
                      annotations=[{"text": text, "showarrow": False, "xref": "paper",
                                    "yref": "paper", "x": 0.5, "y": 0.5}] if text else [],
                      margin={"l": 10, "r": 10, "t": 10, "b": 10})
    return fig


def map_figure(result) -> go.Figure:
    linear = result.method == "linear"
    z = np.array(result.max_real_eig if linear else result.sss, dtype=float)
    stalled = (np.asarray(result.status) == "stalled") if not linear else np.zeros(z.shape, bool)
    shown = np.where(stalled, np.nan, z)  # a stalled point is never coloured as stable
    fig = go.Figure(go.Heatmap(
        x=result.rpm, y=result.wob, z=shown, text=C.map_hover(result), hoverinfo="text",
        hoverongaps=True, colorscale="RdBu_r" if linear else "Viridis",
        zmid=0 if linear else None,
        colorbar={"title": "max Re(eig) [1/s]" if linear else "SSS"}))
    if stalled.any():
        W, R = np.meshgrid(result.wob, result.rpm, indexing="ij")
        fig.add_trace(go.Scatter(x=R[stalled], y=W[stalled], mode="markers+text", text="stalled",
                                 textposition="top center", marker={"symbol": "x", "size": 10,
                                                                    "color": "black"},
                                 name="stalled", hoverinfo="skip"))
    tol = result.stable_tol
    fig.update_layout(title=f"{result.strategy}, {result.method}, init {result.init}"
                            f"{', tuned' if result.tuned else ''} · stable fraction "
                            f"{result.stable_fraction():.3f}"
                            + ("" if linear else f" (SSS < {tol:g}, not stalled)"),
                      xaxis_title="top-drive speed [RPM]", yaxis_title="weight-on-bit [kN]",
                      title_font_size=12, margin={"l": 60, "r": 10, "t": 50, "b": 50},
                      showlegend=False)
    return fig


def log_figure(res, calib_run=None) -> go.Figure:
    """A log's channels and its severity over time (``every``-second windows)."""
    log = res.log
    rows = ["speed [RPM]"] + [name for ch, name in (("bit_torque", "torque on bit [kN·m]"),
                                                    ("wob", "weight-on-bit [kN]"))
                              if log.has(ch)] + ["SSS per window"]
    fig = make_subplots(rows=len(rows), cols=1, shared_xaxes=True, subplot_titles=rows,
                        vertical_spacing=0.07)
    t = log.t
    fig.add_trace(go.Scatter(x=t, y=res.clean["bit_speed"] / RPM, name="bit (log)",
                             line={"color": "#d62728"}), 1, 1)
    if "top_speed" in res.clean:
        fig.add_trace(go.Scatter(x=t, y=res.clean["top_speed"] / RPM, name="top drive (log)",
                                 line={"color": "#1f77b4"}), 1, 1)
    if calib_run is not None:
        fig.add_trace(go.Scatter(x=calib_run.t + t[0], y=calib_run.series["bit_speed"] / RPM,
                                 name="bit (calibrated model)",
                                 line={"color": "black", "dash": "dot"}), 1, 1)
    r = 2
    if log.has("bit_torque"):
        fig.add_trace(go.Scatter(x=t, y=log.data["bit_torque"] / 1e3, showlegend=False,
                                 line={"color": "#2ca02c"}), r, 1)
        r += 1
    if log.has("wob"):
        fig.add_trace(go.Scatter(x=t, y=log.data["wob"] / 1e3, showlegend=False,
                                 line={"color": "#9467bd"}), r, 1)
        r += 1
    if res.windows:
        mid = [0.5 * (w["t_start"] + w["t_end"]) for w in res.windows if "t_start" in w]
        sss = [w.get("sss") for w in res.windows if "t_start" in w]
        fig.add_trace(go.Scatter(x=mid, y=sss, mode="lines+markers", showlegend=False,
                                 line={"color": "black"}), r, 1)
    fig.update_xaxes(title_text="time [s]", row=len(rows), col=1)
    fig.update_layout(margin={"l": 50, "r": 10, "t": 40, "b": 40},
                      legend={"orientation": "h", "y": 1.1})
    return fig


#: a page session id: the page makes one of these (a uuid's hex or the like); anything
#: else (e.g. "../../tmp/x") is refused before it can name a file
SESSION = r"[A-Za-z0-9_-]{1,64}"


def valid_session(session) -> bool:
    return isinstance(session, str) and re.fullmatch(SESSION, session) is not None


def checked_session(session) -> str:
    """``session`` if it is a token (:data:`SESSION`); else the callback does nothing."""
    if not valid_session(session):
        from dash.exceptions import PreventUpdate
        raise PreventUpdate
    return session


def register(app, state) -> None:
    """Attach every callback to ``app``; ``state`` holds the server-side session data."""

    def guarded(n_out, fields=()):
        """Return the callback's outputs, or on an exception: no update but the message."""
        def deco(fn):
            @functools.wraps(fn)
            def wrapper(*args):
                try:
                    return fn(*args)
                except Exception as e:  # noqa: BLE001 — the page shows one line, the server lives
                    msgs, general = _messages(fields, e)
                    if general:  # no field of its own: beside the first one
                        msgs[0] = general
                    return [no_update] * n_out + msgs
            return wrapper
        return deco

    def params_for(choice, upload, upload_name):
        return C.load_string(choice, config=state.config, upload=upload, upload_name=upload_name)

    def point_for(args, choice, upload, upload_name):
        return C.read_point(_values(args), params_for(choice, upload, upload_name))

    # the gains of the chosen strategy only
    @app.callback([Output(f"row-{g}", "style") for g in C.GAIN_FIELDS], Input("strategy", "value"))
    def show_gains(strategy):
        names = C.STRATEGIES[strategy].gains if strategy in C.STRATEGIES else ()
        return [{} if g in names else {"display": "none"} for g in C.GAIN_FIELDS]

    # an uploaded TOML is the string from then on
    @app.callback(Output("string", "value"), Input("string-upload", "contents"),
                  prevent_initial_call=True)
    def use_upload(contents):
        return "upload" if contents else no_update

    @app.callback(Output("warm-status", "children"), Output("warm-poll", "disabled"),
                  Input("warm-poll", "n_intervals"))
    def warm(_):
        if state.warm.is_set():
            return "", True
        return "compiling… (first use of the engine: up to a minute)", False

    point_inputs = [Input(f, "value") for f in POINT_INPUTS]
    string_inputs = [Input("string", "value"), Input("string-upload", "contents"),
                     State("string-upload", "filename")]
    fields = (*POINT_FIELDS, "general")

    @app.callback(
        Output("response", "figure"), Output("sss", "children"), Output("sss-value", "children"),
        Output("stick", "children"), Output("period", "children"), Output("verdict", "children"),
        Output("modes", "children"), Output("space-time", "figure"),
        Output("space-time", "style"), Output("command", "children"),
        *[Output(f"msg-{f}", "children") for f in fields],
        *point_inputs, *string_inputs,
        running=[(Output("busy", "children"), "computing…", "")])
    def update_response(*args):
        *pargs, choice, upload, upload_name = args
        hidden = {"display": "none"}
        modes = html.Div()
        try:
            params = params_for(choice, upload, upload_name)
            if not isinstance(params.string, C.DrillString):  # extra information, cheap
                modes = html.Div([html.B("natural frequencies of this string (fixed top):"),
                                  html.Ul([html.Li(s) for s in C.modes_lines(params)]),
                                  html.Div(C.cost_note(params), id="cost-note")])
            p = C.read_point(_values(pargs), params)
            run = C.simulate_point(p)
        except Exception as e:  # noqa: BLE001
            msgs, general = _messages(fields[:-1], e)
            figure = empty_figure("no run: see the message beside the field")
            return (figure, "–", None, "–", "–", "", modes, no_update, hidden, "", *msgs,
                    general)
        n = C.numbers(run)
        verdict = C.verdict(n["sss"], n["status"], p.settings.stable_tol)
        chain = is_multi_node(run)
        return (response_figure(run), _num(n["sss"]), repr(n["sss"]), _num(n["stick_fraction"], ".3f"),
                _num(n["period_s"], ".2f", " s"), f"{verdict} (run {n['status']})", modes,
                space_time_figure(run) if chain else no_update,
                SPACE_TIME_STYLE if chain else hidden, C.command_line(p), *[""] * len(fields))

    @app.callback(Output("download", "data"), Output("msg-general", "children", allow_duplicate=True),
                  Input("dl-toml", "n_clicks"), Input("dl-csv", "n_clicks"),
                  Input("dl-cmd", "n_clicks"), *[State(f, "value") for f in POINT_INPUTS],
                  State("string", "value"), State("string-upload", "contents"),
                  State("string-upload", "filename"), prevent_initial_call=True)
    def download(_t, _c, _m, *args):
        *pargs, choice, upload, upload_name = args
        try:
            p = point_for(pargs, choice, upload, upload_name)
            which = ctx.triggered_id
            if which == "dl-toml":
                return dict(content=C.settings_toml(p), filename="stickslip_settings.toml"), ""
            if which == "dl-csv":
                return dict(content=C.csv_text(p), filename="stickslip_run.csv"), ""
            return dict(content=C.command_line(p) + "\n", filename="stickslip_command.txt"), ""
        except Exception as e:  # noqa: BLE001
            return no_update, _messages((), e)[1] or str(e)

    # the figure as PNG, drawn by the browser from what is on screen
    app.clientside_callback(
        """function(n) {
            var el = document.querySelector('#response .js-plotly-plot');
            if (n && el) { Plotly.downloadImage(el, {format: 'png', filename: 'stickslip_response',
                                                     width: 1200, height: 800}); }
            return '';
        }""", Output("dl-png", "title"), Input("dl-png", "n_clicks"), prevent_initial_call=True)

    # --- map ---------------------------------------------------------------------------------
    map_msgs = [Output(f"msg-{f}", "children", allow_duplicate=True) for f in MAP_FIELDS]

    @app.callback(Output("map-poll", "disabled", allow_duplicate=True),
                  Output("map-progress", "children", allow_duplicate=True), *map_msgs,
                  Input("map-start", "n_clicks"), State("session", "data"),
                  State("map_rpm", "value"), State("map_wob", "value"),
                  State("map_method", "value"), State("map_tuned", "value"),
                  *[State(f, "value") for f in POINT_INPUTS], State("string", "value"),
                  State("string-upload", "contents"), State("string-upload", "filename"),
                  prevent_initial_call=True)
    @guarded(2, MAP_FIELDS)
    def start_map(_n, session, rpm_text, wob_text, method, tuned, *args):
        *pargs, choice, upload, upload_name = args
        p = point_for(pargs, choice, upload, upload_name)
        kwargs = C.map_request(p, rpm_text, wob_text, method, "tuned" in (tuned or []))
        job = state.jobs.start(session, kwargs)
        return False, f"computing: 0 of {job.total} points", *[""] * len(MAP_FIELDS)

    @app.callback(Output("map-progress", "children", allow_duplicate=True),
                  Input("map-cancel", "n_clicks"), State("session", "data"),
                  prevent_initial_call=True)
    def cancel_map(_n, session):
        job = state.jobs.cancel(session)
        return "nothing to cancel" if job is None else job.message or f"map {job.state}"

    @app.callback(Output("map", "figure", allow_duplicate=True),
                  Output("map-progress", "children", allow_duplicate=True),
                  Output("map-poll", "disabled", allow_duplicate=True),
                  Input("map-poll", "n_intervals"), State("session", "data"),
                  prevent_initial_call=True)
    def poll_map(_n, session):
        job = state.jobs.get(session)
        if job is None:
            return no_update, "", True
        if job.state == "running":
            return no_update, f"computing: {job.done} of {job.total} points", False
        if job.state == "done":
            from ..sweeps.maps import MapResult
            try:
                result = MapResult.load(job.out)
            except v.InputError as e:
                return no_update, f"map failed: {e}", True
            finally:
                Path(job.out).unlink(missing_ok=True)
            state.maps[session] = result
            return map_figure(result), f"map done: {job.total} points", True
        return no_update, job.message or f"map {job.state}", True

    @app.callback(Output("map", "figure", allow_duplicate=True),
                  Output("map-progress", "children", allow_duplicate=True), *map_msgs,
                  Input("map-upload", "contents"), State("map-upload", "filename"),
                  State("session", "data"), prevent_initial_call=True)
    @guarded(2, MAP_FIELDS)
    def load_map(contents, filename, session):
        from ..sweeps.maps import MapResult
        data = C.decode_upload(contents, "map_file", "map_file")
        tmp = state.workdir / f"upload_{checked_session(session)}.nc"
        atomic_write_bytes(tmp, data, name="upload")  # the page's upload, in its own work folder
        try:
            result = MapResult.load(tmp)
        except v.InputError as e:
            raise C.FieldError("map_file", f"map_file {filename}: {v.one_line(e)}".replace(
                str(tmp), str(filename))) from None
        finally:
            tmp.unlink(missing_ok=True)
        state.maps[session] = result
        return map_figure(result), f"loaded {filename}: {result.wob.size} wob x " \
                                   f"{result.rpm.size} rpm", *[""] * len(MAP_FIELDS)

    @app.callback(Output("cell", "figure"), Output("cell-numbers", "children"),
                  Input("map", "clickData"), State("session", "data"), prevent_initial_call=True)
    def click_cell(click, session):
        result = state.maps.get(session)
        if result is None or not click or not click.get("points"):
            return no_update, ""
        pt = click["points"][0]
        try:
            p = C.point_from_map(result, float(pt["x"]), float(pt["y"]))
            run = C.simulate_point(p)
        except Exception as e:  # noqa: BLE001
            return empty_figure(), _messages((), e)[1] or str(e)
        i = int(np.argmin(np.abs(result.wob - p.wob)))
        j = int(np.argmin(np.abs(result.rpm - p.rpm)))
        n = C.numbers(run)
        text = [html.Span(f"cell {C._fmt(p.rpm)} RPM, {C._fmt(p.wob)} kN: SSS "),
                html.B(_num(n["sss"]), id="cell-sss"),
                html.Span(repr(n["sss"]), id="cell-sss-value", hidden=True),
                html.Span(f" (run {n['status']}, {C.verdict(n['sss'], n['status'], p.settings.stable_tol)})")]
        if result.method == "nonlinear":
            text.append(html.Span(f"; the map has {_num(float(result.sss[i, j]))}"))
        if p.gains:
            text.append(html.Span("; gains " + C._gains_text(p.gains)))
        fig = response_figure(run, title=f"cell {C._fmt(p.rpm)} RPM, {C._fmt(p.wob)} kN")
        return fig, text

    # --- measured data --------------------------------------------------------------------
    @app.callback(Output("log", "figure", allow_duplicate=True), Output("log-numbers", "children"),
                  Output("msg-log_file", "children"),
                  Input("log-upload", "contents"), State("log-upload", "filename"),
                  State("session", "data"), prevent_initial_call=True)
    @guarded(2, ("log_file",))
    def load_log(contents, filename, session):
        from ..analysis import Log, analyze
        data = C.decode_upload(contents, "log_file", "log_file")
        suffix = Path(filename or "log.csv").suffix
        tmp = state.workdir / f"log_{checked_session(session)}{suffix}"
        atomic_write_bytes(tmp, data, name="upload")  # the page's upload, in its own work folder
        try:
            log = Log.load(tmp)
            every = max(5.0, float(log.t[-1] - log.t[0]) / 30)
            res = analyze(log, every=every)
        except v.InputError as e:
            raise C.FieldError("log_file", f"log_file {filename}: "
                                           f"{v.one_line(e).replace(str(tmp), str(filename))}") from None
        finally:
            tmp.unlink(missing_ok=True)
        state.logs[session] = (res, log, filename)
        s = res.summary
        text = (f"{filename}: {len(log)} samples; channels "
                + ", ".join(f"{k} ← {c}" for k, c in log.channels_dict().items())
                + f". SSS {_num(s.get('sss'))}, stick fraction {_num(s.get('stick_fraction'), '.3f')}"
                  f", period {_num(s.get('period_s'), '.2f', ' s')} (windows of {every:.3g} s below)")
        return log_figure(res), text, ""

    @app.callback(Output("log", "figure", allow_duplicate=True), Output("calib-numbers", "children"),
                  Input("log-calibrate", "n_clicks"), State("session", "data"),
                  prevent_initial_call=True, running=[(Output("busy", "children"),
                                                       "calibrating…", "")])
    def calibrate_log(_n, session):
        from ..analysis import calibrate
        if session not in state.logs:
            return no_update, "load a log first"
        res, log, filename = state.logs[session]
        try:
            cal = calibrate(log)
            d = cal.to_dict()
            duration = min(C.MAX_DURATION, float(log.t[-1] - log.t[0]))
            p = C.Point(rpm=cal.rpm, wob=cal.wob_kn, settings=C.SimSettings(duration=duration),
                        params=cal.params)
            run = C.simulate_point(p)
        except Exception as e:  # noqa: BLE001
            return no_update, _messages((), e)[1] or str(e)
        state.calibrations[session] = cal
        m = d["match"]
        text = (f"calibrated at {cal.rpm:.4g} RPM, {cal.wob_kn:.4g} kN: law "
                + ", ".join(f"{k} = {x['value']:.4g}" for k, x in d["bit_rock"].items()
                            if isinstance(x, dict))
                + f"; SSS measured {_num(m.get('sss_measured'))}, model {_num(m.get('sss_model'))}")
        return log_figure(res, run), text

    @app.callback(Output("download", "data", allow_duplicate=True),
                  Input("dl-calib", "n_clicks"), State("session", "data"),
                  prevent_initial_call=True)
    def download_calibration(_n, session):
        cal = state.calibrations.get(session)
        if cal is None:
            return no_update
        return dict(content=cal.to_toml(), filename="stickslip_calibrated.toml")
