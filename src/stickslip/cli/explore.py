"""``stickslip explore``: the interactive explorer, a local web page over the Python API."""
from __future__ import annotations

from . import common as c


def add(sub):
    e = sub.add_parser("explore", help="interactive explorer in the browser (needs stickslip[app])",
                       description="Start a local web page over the Python API: move the "
                                   "operating point and see the response, compute or load a "
                                   "map and click its cells, load a measured log. " + c.UNITS)
    e.add_argument("--port", type=int, default=8050, help="port (default 8050)")
    e.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1, this machine only; any other "
                        "lets whoever reaches the port run simulations)")
    e.add_argument("--no-browser", action="store_true", help="do not open a browser")
    c.config_option(e)
    e.set_defaults(func=run)


def run(a) -> int:
    from ..app import require_framework
    require_framework()  # without the app extra: how to install it, exit 2
    from ..app.server import serve
    return serve(config=a.config, host=a.host, port=a.port, open_browser=not a.no_browser)
