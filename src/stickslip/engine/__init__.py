"""The compiled engine: a batch of cases of one composition of parts, each case integrated
from its initial state to its horizon or an early exit, on all cores.

:mod:`.system` composes the parts into a loop, :mod:`.layout` packs a batch (the only
place that knows how), :mod:`.kernel` is the time loop, :mod:`.steppers` the integrators,
:mod:`.linearize` the equilibrium and Jacobian of any composition, :mod:`.cache` where the
compiled kernels live, :mod:`.run` the batch runner. The rest of the package calls
:func:`stickslip.core.simulation.run_batch` and reads named results.
"""
