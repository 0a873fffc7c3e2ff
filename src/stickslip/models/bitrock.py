"""Bit-rock laws: the torque the rock applies to the bit (docs/model.md §3).

Each law is one module of :mod:`stickslip.parts.bitlaws`; this module names them for the
rest of the package: :data:`LAWS` maps a config's ``[bit_rock] law`` to its class, and each
law's class is found here by its class name (``bitrock.TanhRationalLaw``). Sign
convention: the torque opposes rotation. Units at the interface: speed in rad/s,
weight-on-bit in kN, torque in N·m.
"""
from __future__ import annotations

from ..parts.bitlaws import BitLaw as BitRockLaw, laws

#: the laws by name (every module of stickslip.parts.bitlaws)
LAWS: dict = laws()


def __getattr__(name):
    """A law's class by its class name (PEP 562): ``from stickslip.models.bitrock import
    ViscousLaw``."""
    for cls in LAWS.values():
        if cls.__name__ == name:
            return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["BitRockLaw", "LAWS", *(cls.__name__ for cls in LAWS.values())]
