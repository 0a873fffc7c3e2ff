"""Start the page: ``serve(config, host, port, open_browser)`` (``stickslip explore``)."""
from __future__ import annotations

import shutil
import sys
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path

from .. import validation as v
from . import require_framework

LOOPBACK = ("127.0.0.1", "localhost", "::1")
#: the largest request body taken [bytes]: an upload of MAX_UPLOAD_BYTES as the page sends it
#: (base64, 4/3 of it) and its JSON; larger ones are refused (413) before they are read
MAX_REQUEST_BYTES = 70 * 10 ** 6
#: the names a page served on a loopback address may be reached by (a page on another name
#: is a DNS-rebinding attempt: refused)
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]", "::1")
WARNING = ("warning: serving on {host}:{port}: anyone who can reach this port can run "
           "simulations on this machine")


@dataclass
class State:
    """Server-side data of the page sessions (keyed by the page's session id)."""

    config: str | None
    workdir: Path
    jobs: object = None
    warm: threading.Event = field(default_factory=threading.Event)
    maps: dict = field(default_factory=dict)
    logs: dict = field(default_factory=dict)
    calibrations: dict = field(default_factory=dict)


def _warm_up(state: State) -> None:
    """Compile (or load from the cache) the engine before the first slider move."""
    from ..core.simulation import SimSettings, simulate
    try:
        simulate(100.0, 245.0, settings=SimSettings(duration=1.0), sample_interval=0.5)
    finally:
        state.warm.set()


def _guard(server, loopback: bool):
    """The Flask server's boundary: bodies above MAX_REQUEST_BYTES refused before they are
    read, a Host header other than a loopback name refused when serving on loopback, and a
    malformed request to Dash's routes answered 400 (not 500 with a traceback)."""
    from flask import abort, request
    from werkzeug.exceptions import HTTPException

    server.config["MAX_CONTENT_LENGTH"] = MAX_REQUEST_BYTES

    @server.before_request
    def host_is_loopback():
        name = request.host.rsplit(":", 1)[0] if not request.host.endswith("]") \
            else request.host
        if loopback and name not in LOOPBACK_HOSTS:
            abort(400, description="this page answers on its loopback address only")

    @server.errorhandler(Exception)
    def malformed(e):
        if isinstance(e, HTTPException):
            return e
        if request.path.startswith("/_dash-"):
            return "malformed request", 400
        raise e


def create_app(config=None, workdir=None, idle_timeout: float = 90.0, loopback=True):
    """The Dash app and its :class:`State`; ``config``: a ``--config`` TOML, checked here;
    ``loopback``: served on a loopback address (only its names are answered)."""
    require_framework()
    import dash
    from flask import jsonify, request

    from . import callbacks, layout
    from .jobs import Jobs

    if config is not None:
        from ..models.parameters import Parameters
        Parameters.from_toml(config)  # a bad --config is a one-line error before serving
    workdir = Path(workdir or tempfile.mkdtemp(prefix="stickslip_explore_"))
    state = State(config=None if config is None else str(config), workdir=workdir)
    state.jobs = Jobs(workdir, idle_timeout=idle_timeout)
    app = dash.Dash(__name__, title="stickslip explore", update_title=None,
                    assets_folder=str(Path(__file__).with_name("assets")))
    app.layout = lambda: layout.build(state.config)
    callbacks.register(app, state)
    _guard(app.server, loopback)

    @app.server.route("/_stickslip/close", methods=["POST"])
    def close():
        session = request.get_data(as_text=True)[:64]
        if not callbacks.valid_session(session):
            return "", 400
        state.jobs.close(session)
        for kept in (state.maps, state.logs, state.calibrations):
            kept.pop(session, None)
        return "", 204

    @app.server.route("/_stickslip/status")
    def status():
        return jsonify(warm=state.warm.is_set(), running=state.jobs.running(),
                       alive=state.jobs.alive(), states=state.jobs.states())

    threading.Thread(target=_warm_up, args=(state,), daemon=True).start()
    return app, state


def _check_port_free(host: str, port: int):
    """--port in use is one line before "serving on" is printed, not a failure after it."""
    import socket
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((host, port))
        except OSError as e:
            raise v.InputError(f"--port {port}: cannot serve on {host}:{port} "
                               f"({e.strerror}); choose another port") from None


def serve(config=None, host="127.0.0.1", port=8050, open_browser=True) -> int:
    host = str(host)
    port = v.integer("--port", port, minimum=1, maximum=65535)
    _check_port_free(host, port)
    app, state = create_app(config, loopback=host in LOOPBACK)
    if host not in LOOPBACK:
        sys.stderr.write(WARNING.format(host=host, port=port) + "\n")
    url = f"http://{'127.0.0.1' if host in ('0.0.0.0', '::') else host}:{port}/"
    print(f"stickslip explore: serving on {url} (Ctrl-C stops)", flush=True)
    if open_browser:
        import webbrowser
        threading.Timer(1.0, webbrowser.open, args=(url,)).start()
    try:
        app.run(host=host, port=port, debug=False, threaded=True)
    finally:
        state.jobs.shutdown()
        shutil.rmtree(state.workdir, ignore_errors=True)
    return 0
