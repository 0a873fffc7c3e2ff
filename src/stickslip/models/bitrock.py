"""Bit-rock laws: the torque the rock applies to the bit (docs/model.md §3).

Each law is one module of :mod:`stickslip.parts.bitlaws`; this module names them for the
rest of the package: :data:`LAWS` maps a config's ``[bit_rock] law`` to its class.
Sign convention: the torque opposes rotation. Units at the interface: speed in rad/s,
weight-on-bit in kN, torque in N·m.
"""
from __future__ import annotations

from ..parts.bitlaws import BitLaw as BitRockLaw, laws
from ..parts.bitlaws.exponential import ExponentialLaw
from ..parts.bitlaws.none import NoTorqueLaw
from ..parts.bitlaws.tanh_rational import TanhRationalLaw, tanh
from ..parts.bitlaws.viscous import ViscousLaw

#: the laws by name (every module of stickslip.parts.bitlaws)
LAWS: dict = laws()

__all__ = ["BitRockLaw", "LAWS", "TanhRationalLaw", "NoTorqueLaw", "ViscousLaw",
           "ExponentialLaw", "tanh"]
