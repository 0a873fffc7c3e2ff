"""The steppers: one step of the loop's ODE from ``z`` (with ``d = f(z)``) to ``y`` over
``h``, giving ``nd = f(y)``, the step's integral of ``(w_ref - th0')^2`` (the tuning
cost's quadrature) and the loop's outputs (T_top, W, T_bit) at ``y``.

Each stepper is a part (role ``stepper``) whose record's ``step`` is compiled for the loop
it serves: :mod:`.rk4` (classical RK4), :mod:`.rodas3` (linearly implicit, for long
chains), :mod:`.ars343` (IMEX, for a stiff speed loop). ``workspace`` allocates the work
arrays a case needs (allocated in Python, reused case after case).
"""
from __future__ import annotations

from typing import ClassVar

from ...parts.base import Part, default, flag, interface

#: SimSettings.integrator / the CLI's --integrator
INTEGRATORS = ("auto", "rk4", "implicit", "imex")
#: RK4-type substeps of a step in which the weight-on-bit clip switches (its kink would
#: drop the step to first order)
N_SUB = 32


@interface
def step(self, lp, z, d, h, y, nd, wp):
    """One step (module docstring) of the loop ``lp`` (by reference), its work arrays
    ``wp`` (by reference); returns (e2 increment, T_top, W, T_bit)."""


@flag
def adaptive(self):
    """Whether the stepper chooses its own step (error control; at most the ``h`` it is
    given): then :func:`taken` is the step it took, and the kernel interpolates the bit's
    speed within a step for the window's extremes and stick time."""


@interface
def taken(self, h, wp):
    """The length of the step just taken, asked for ``h`` [s]."""


@default(taken)
def _as_asked(self, h, wp):
    return h


@interface
def begin(self, wp):
    """Reset what a stepper keeps in its work arrays from one case to the next."""


@default(begin)
def _nothing_kept(self, wp):
    pass


class StepperPart(Part):
    """Base of the steppers."""

    role: ClassVar[str] = "stepper"
    #: its name for ``SimSettings.integrator``
    method: ClassVar[str] = ""
    #: it chooses its own step (:func:`adaptive`)
    adaptive: ClassVar[bool] = False
