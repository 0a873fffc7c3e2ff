"""The string role: the torsional chain of node inertias from the top-drive (node 0) to the
bit (node n - 1), in deviation coordinates (module :mod:`stickslip.engine.system`). Its state
is the nodes' deviation angles, then their speeds.

Interface (compiled, on a string's record): :func:`sense` gives the measured signals,
:func:`rates` the nodes' rates given the bit torque (node 0's speed row left as the sum of
the torques the string puts on it, undivided), :func:`drive` closes node 0 with a motor
torque, :func:`hold` holds it at the reference speed and returns the torque that takes.
"""
from __future__ import annotations

from ..base import interface


@interface
def nodes(self):
    """The number of nodes n (a constant of the record's type where it can be)."""


@interface
def sense(self, z, w_ref, wob_ref):
    """The measured :class:`~stickslip.parts.signals.Signals` at state ``z`` (the bit's
    feedback the measured one)."""


@interface
def rates(self, z, dz, w_ref, t_bit, te):
    """The nodes' rates into ``dz[:2n]``, the bit torque ``t_bit`` on the last node;
    node 0's speed row holds the torques of the string on it, undivided (see
    :func:`drive`, :func:`hold`). ``te``: scratch of n floats (the element torques)."""


@interface
def drive(self, dz, t_top):
    """Node 0 driven by the motor torque ``t_top``: its speed row completed."""


@interface
def hold(self, dz):
    """Node 0 held at the reference speed: its rows zeroed; returns the torque that holds
    it [N·m]."""


def strings() -> dict:
    """The string parts by name."""
    from .. import registry
    from .lumped import StringPart
    return registry(__name__, StringPart)
