"""The estimator role: where the bit's angle and speed that the controllers see come from
(the signals ``fb_angle``, ``fb_speed``). :mod:`.measured`: the bit's own (the study's
assumption); :mod:`.observer`: an observer on the surface signals, with states.

Interface (compiled): :func:`feedback` gives the signals with the feedback filled in,
:func:`observe` writes the estimator's states' rates once the top torque is known.
"""
from __future__ import annotations

from typing import ClassVar

from ..base import Part, flag, interface


@interface
def feedback(self, z, s):
    """``s`` with the bit feedback (``fb_angle``, ``fb_speed``) this estimator gives."""


@interface
def observe(self, z, dz, s, t_top):
    """The estimator's states' rates into ``dz`` (``t_top`` the motor torque just
    computed: the observer's input)."""


@flag
def feedback_estimated(self):
    """True when the controllers' bit feedback is an estimate with states of its own (the
    implicit step solves them with the string's)."""


class EstimatorPart(Part):
    """Base of the estimator role's parts."""

    role: ClassVar[str] = "estimator"
    outputs: ClassVar[tuple] = ("fb_angle", "fb_speed")
    #: the feedback is an estimate (it, not the bit, decides whether a loop saturates)
    feedback_estimated: ClassVar[bool] = False

    def n_states(self, string_nodes: int = 0) -> int:
        return 0

    def state_guess(self, w_ref, bit_torque):
        """The states' guess at the steady rotation (see the controllers' own)."""
        return 0.0


def estimators() -> dict:
    from .. import registry
    return registry(__name__, EstimatorPart)
