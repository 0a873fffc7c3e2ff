"""The page: operating point, response, map, measured data, downloads (Dash components)."""
from __future__ import annotations

import uuid

from dash import dcc, html

from ..control.controllers import gain_bounds
from . import compute as C

#: the fields whose one-line message the response callback shows beside them
POINT_FIELDS = ("string", "rpm", "wob", "init", "duration", "window_start", "strategy",
                *C.GAIN_FIELDS)
MAP_FIELDS = ("map_rpm", "map_wob", "map_method", "map_file")

PANEL = {"border": "1px solid #ccc", "borderRadius": "6px", "padding": "10px",
         "margin": "6px", "background": "#fafafa"}
SPACE_TIME_STYLE = {"height": "420px"}
MSG = {"color": "#b00020", "fontSize": "0.85em", "minHeight": "1em"}
LABEL = {"fontWeight": "bold", "fontSize": "0.9em", "marginTop": "6px"}


def hint(text: str) -> dict:
    """An empty figure saying what will appear there."""
    off = {"visible": False}
    return {"data": [], "layout": {"xaxis": off, "yaxis": off, "margin": {"l": 10, "r": 10, "t": 10, "b": 10},
                                   "annotations": [{"text": text, "showarrow": False, "xref": "paper",
                                                    "yref": "paper", "x": 0.5, "y": 0.5}]}}


def msg(name: str):
    return html.Div(id=f"msg-{name}", className="field-msg", style=MSG)


def labelled(label: str, control, name: str):
    return html.Div([html.Div(label, style=LABEL), control, msg(name)], id=f"row-{name}")


def _gain_row(g: str):
    lo, hi, unit = gain_bounds(g)
    return labelled(f"{g} [{unit}], {lo:g} to {hi:g}",
                    dcc.Input(id=g, type="text", value=C._fmt(C.DEFAULT_GAINS[g]),
                              debounce=True, style={"width": "10em"}), g)


def operating_point(config=None):
    opts = C.string_options(config)
    return html.Div([
        html.H3("Operating point"),
        labelled("string", html.Div([
            dcc.Dropdown(id="string", options=opts, value=opts[0]["value"], clearable=False),
            dcc.Upload(id="string-upload", children=html.A("upload a TOML (for 'uploaded TOML')"),
                       style={"fontSize": "0.85em", "cursor": "pointer"})]), "string"),
        labelled("top-drive speed [RPM]",
                 dcc.Slider(id="rpm", min=10, max=250, step=1, value=100,
                            marks={m: str(m) for m in range(10, 251, 40)},
                            tooltip={"placement": "bottom", "always_visible": True}), "rpm"),
        labelled("weight-on-bit [kN]",
                 dcc.Slider(id="wob", min=0, max=400, step=5, value=245,
                            marks={m: str(m) for m in range(0, 401, 100)},
                            tooltip={"placement": "bottom", "always_visible": True}), "wob"),
        labelled("initial state", dcc.Dropdown(id="init", options=["rest", "steady"],
                                               value="rest", clearable=False), "init"),
        labelled(f"horizon [s] (at most {C.MAX_DURATION:g})",
                 dcc.Input(id="duration", type="text", value="200", debounce=True), "duration"),
        labelled("steady-state window from [s] (empty: half the horizon)",
                 dcc.Input(id="window_start", type="text", value="", debounce=True),
                 "window_start"),
        labelled("strategy", dcc.Dropdown(
            id="strategy", clearable=False, value="imposed",
            options=[{"label": "imposed top-drive speed", "value": "imposed"}] +
                    [{"label": f"{n}: {s.description}", "value": n}
                     for n, s in C.STRATEGIES.items()]), "strategy"),
        html.Div([_gain_row(g) for g in C.GAIN_FIELDS], id="gains"),
    ], style={**PANEL, "flex": "0 0 300px"})


def response():
    return html.Div([
        html.H3("Response"),
        html.Div(id="warm-status", style={"color": "#8a6d00"}),
        html.Div(id="busy", style={"color": "#666", "minHeight": "1em"}),
        html.Div([html.Span("SSS "), html.B(id="sss"), html.Span(id="sss-value", hidden=True),
                  html.Span(" · stick fraction "),
                  html.B(id="stick"), html.Span(" · period "), html.B(id="period"),
                  html.Span(" · "), html.Span(id="verdict")], id="numbers"),
        msg("general"),
        dcc.Graph(id="response", style={"height": "560px"}, config={"displaylogo": False}),
        # a string of more than one element: the speed along it over time (shown then only)
        dcc.Graph(id="space-time", style={"display": "none"}, config={"displaylogo": False}),
        html.Div(id="modes"),
        html.Div([html.Button("settings (TOML)", id="dl-toml"),
                  html.Button("time series (CSV)", id="dl-csv"),
                  html.Button("figure (PNG)", id="dl-png"),
                  html.Button("command line", id="dl-cmd"),
                  dcc.Download(id="download")], style={"marginTop": "6px"}),
        html.Pre(id="command", style={"whiteSpace": "pre-wrap", "fontSize": "0.8em"}),
    ], style={**PANEL, "flex": "1 1 600px"})


def map_panel():
    return html.Div([
        html.H3("Map"),
        html.Div([
            labelled("rpm START:STOP:N", dcc.Input(id="map_rpm", value="40:160:10",
                                                   type="text"), "map_rpm"),
            labelled("wob START:STOP:N [kN]", dcc.Input(id="map_wob", value="100:300:10",
                                                        type="text"), "map_wob"),
            labelled("method", dcc.Dropdown(id="map_method", options=["nonlinear", "linear"],
                                            value="nonlinear", clearable=False,
                                            style={"width": "10em"}), "map_method"),
            dcc.Checklist(id="map_tuned", options=[{"label": " tune every point (s1..s4)",
                                                    "value": "tuned"}], value=[]),
        ], style={"display": "flex", "gap": "12px", "flexWrap": "wrap"}),
        html.Div([html.Button("compute map", id="map-start"),
                  html.Button("cancel", id="map-cancel"),
                  dcc.Upload(id="map-upload", children=html.Button("load a map (.nc)"),
                             style={"display": "inline-block"}),
                  html.Span(id="map-progress", style={"marginLeft": "10px"})]),
        msg("map_file"),
        dcc.Interval(id="map-poll", interval=500, disabled=True),
        dcc.Graph(id="map", figure=hint("compute a map or load one written by `stickslip map`"),
                  style={"height": "460px"}, config={"displaylogo": False}),
        html.Div(id="cell-numbers"),
        dcc.Graph(id="cell", figure=hint("click a cell of the map: its time series"),
                  style={"height": "360px"}, config={"displaylogo": False}),
    ], style={**PANEL, "flex": "1 1 600px"})


def measured_panel():
    return html.Div([
        html.H3("Measured data"),
        dcc.Upload(id="log-upload", children=html.Button("load a log (CSV, TSV, MAT, NetCDF)")),
        msg("log_file"),
        html.Div(id="log-numbers"),
        html.Button("calibrate the model to it", id="log-calibrate"),
        html.Button("calibrated model (TOML)", id="dl-calib"),
        html.Div(id="calib-numbers"),
        dcc.Graph(id="log", figure=hint("load a log: its channels and severity over time"),
                  style={"height": "520px"}, config={"displaylogo": False}),
    ], style={**PANEL, "flex": "1 1 600px"})


def build(config=None):
    """A fresh page; each page load is its own session (its own background work)."""
    sid = uuid.uuid4().hex
    return html.Div([
        dcc.Store(id="session", data=sid),
        html.Div(id="session-id", **{"data-session": sid}),
        dcc.Interval(id="warm-poll", interval=500),
        html.H2("stickslip explore", style={"margin": "6px"}),
        html.Div([operating_point(config), response()],
                 style={"display": "flex", "flexWrap": "wrap"}),
        html.Div([map_panel(), measured_panel()], style={"display": "flex", "flexWrap": "wrap"}),
    ], style={"fontFamily": "sans-serif"})
