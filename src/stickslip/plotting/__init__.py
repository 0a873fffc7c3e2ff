"""All figures (matplotlib). Computation never imports this package; results' ``.plot()``
delegate here. :mod:`.figures` draws simulations, maps, tuning and the study's report;
:mod:`.field`, :mod:`.logs`, :mod:`.robust` and :mod:`.sobol` the later commands' figures.

``stickslip.plotting.X`` for a name of :mod:`.figures` (the module ``stickslip.plotting``
was before the package was grouped) still resolves to it."""
from .. import _forward

__getattr__ = _forward(__name__, "figures")
