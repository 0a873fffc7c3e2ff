"""``stickslip explore``: a local web application over the Python API (Dash + Plotly).

``compute`` turns the page's values into validated API calls (no web framework imported,
so it is tested on its own); ``jobs`` runs maps in a separate process, cancellable;
``layout`` and ``callbacks`` are the page; ``server`` starts it. Needs the ``app`` extra.
"""
from __future__ import annotations

from ..validation import InputError

INSTALL_HINT = "stickslip explore needs the app extra: pip install 'stickslip[app]' (Dash)"


def require_framework() -> None:
    """InputError (one line, exit 2 from the CLI) if Dash is not installed."""
    try:
        import dash  # noqa: F401
        import plotly  # noqa: F401
    except ImportError:
        raise InputError(INSTALL_HINT) from None
