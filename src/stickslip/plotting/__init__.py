"""All figures (matplotlib). Computation never imports this package; results' ``.plot()``
delegate here. :mod:`.figures` draws simulations, maps, tuning and the study's report;
:mod:`.field`, :mod:`.logs`, :mod:`.robust` and :mod:`.sobol` the later commands' figures.

``stickslip.plotting.X`` for a name of :mod:`.figures` (the module ``stickslip.plotting``
was before the package was grouped) still resolves to it."""
import importlib


def __getattr__(name):
    # the flat layout's ``stickslip.plotting.plot_map`` keeps working (PEP 562)
    figures = importlib.import_module(f"{__name__}.figures")
    try:
        return getattr(figures, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
