"""Imposed top-drive speed (docs/model.md §5, "strategy 0"): node 0 turns at ``w_ref``
exactly; the top torque is the one that holds it."""
from __future__ import annotations

from typing import ClassVar, NamedTuple

from ..strings import hold
from . import TopPart


class Imposed(TopPart):
    """The top-drive speed imposed exactly."""

    name: ClassVar[str] = "imposed"
    held: ClassVar[bool] = True
    inputs: ClassVar[tuple] = ()

    def values(self, cases, **context):
        return {"none": 0.0}

    class Record(NamedTuple):
        none: float

        def close(self, string, z, dz, s):
            return hold(string, dz)

        def linear_gains(self):
            return 0.0, 0.0, 0.0, 0.0
