"""The loop's named signals: what the parts read from and give to each other.

The string produces the measurements (its :func:`~stickslip.parts.strings.sense`), the
estimator replaces the bit's feedback by its estimate, the controller turns them into the
top-drive torque, the actuator into the weight-on-bit, the bit law into the bit torque. A
part declares the names it reads in ``inputs`` and the ones it produces in ``outputs``;
:mod:`stickslip.engine.system` checks that every input has a producer.

All SI: angles are deviations from the reference rotation ``w_ref t`` [rad], speeds
[rad/s], torques [N·m], the weight-on-bit [N].
"""
from __future__ import annotations

from typing import NamedTuple

from numba import njit

from .base import HOT


class Signals(NamedTuple):
    """One evaluation's signals (compiled code builds one per right-hand side)."""

    w_ref: float        # the reference speed [rad/s]
    wob_ref: float      # the reference weight-on-bit [N]
    top_angle: float    # the top-drive's deviation angle [rad]
    top_speed: float    # [rad/s]
    bit_angle: float    # the bit's deviation angle [rad]
    bit_speed: float    # [rad/s]
    pipe_torque: float  # the surface pipe torque, the top element's on the top-drive [N·m]
    top_load: float     # everything the string puts on the top-drive: pipe torque + drag
    fb_angle: float     # the bit angle the controllers see (measured or estimated) [rad]
    fb_speed: float     # the bit speed they see [rad/s]


#: every signal a part may read; the outputs of the parts that compute them
MEASURED = ("w_ref", "wob_ref", "top_angle", "top_speed", "bit_angle", "bit_speed",
            "pipe_torque", "top_load")
FEEDBACK = ("fb_angle", "fb_speed")
COMMANDS = ("top_torque", "wob", "bit_torque")
ALL = MEASURED + FEEDBACK + COMMANDS


@njit(**HOT)
def with_feedback(s, angle, speed):
    """``s`` with the feedback angle and speed replaced (an estimator's output)."""
    return Signals(s.w_ref, s.wob_ref, s.top_angle, s.top_speed, s.bit_angle, s.bit_speed,
                   s.pipe_torque, s.top_load, angle, speed)
