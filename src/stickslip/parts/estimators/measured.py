"""The bit's own angle and speed as the controllers' feedback (the study's assumption)."""
from __future__ import annotations

from typing import ClassVar, NamedTuple

from . import EstimatorPart


class Measured(EstimatorPart):
    """No estimator: the feedback is the measured bit."""

    name: ClassVar[str] = "measured"
    inputs: ClassVar[tuple] = ("bit_angle", "bit_speed")

    def values(self, cases, **context):
        return {"none": 0.0}

    class Record(NamedTuple):
        none: float

        def feedback(self, z, s):
            return s

        def observe(self, z, dz, s, t_top):
            pass
