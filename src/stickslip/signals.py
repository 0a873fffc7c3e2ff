"""Interrupts: SIGTERM taken as Ctrl-C, and short sections that must not be cut.

The CLI installs :func:`terminate_as_interrupt`, so a ``kill`` (SIGTERM) takes the same clean
path as Ctrl-C: the map's checkpoint is kept, its lock released, a message printed; the exit
status is 128 + the signal number (130 for SIGINT, 143 for SIGTERM), as a shell reports it.
:func:`deferred_interrupts` holds SIGINT/SIGTERM back while a finished result is being made
durable (its file written, then its checkpoint removed), so an interrupt never lands between
the two; the interrupt is raised once the section is done. Signal handlers can only be set
in the main thread: elsewhere both are no-ops.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
from contextlib import contextmanager


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would raise KeyboardInterrupt."""


#: the last interrupting signal received (SIGINT unless a SIGTERM came)
last_signal = signal.SIGINT


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _on_term(signum, frame):
    global last_signal
    last_signal = signal.SIGTERM
    raise Terminated()


@contextmanager
def terminate_as_interrupt():
    """Within the body, SIGTERM raises :class:`Terminated` (a KeyboardInterrupt)."""
    global last_signal
    last_signal = signal.SIGINT
    if not _main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL if old is None else old)


def exit_status() -> int:
    """The shell's status for the interrupt that stopped the run: 128 + signal number."""
    return 128 + int(last_signal)


@contextmanager
def deferred_interrupts():
    """Run the body with SIGINT and SIGTERM held back; one that arrived is raised after it
    (as KeyboardInterrupt, or :class:`Terminated` for SIGTERM)."""
    if not _main_thread():
        yield
        return
    got = []
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in old:
        signal.signal(s, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, signal.SIG_DFL if h is None else h)
    if got:
        global last_signal
        if signal.SIGTERM in got:
            last_signal = signal.SIGTERM
            raise Terminated()
        raise KeyboardInterrupt()


def exit_on_late_interrupt(status: int):
    """Once the command is done (its outputs complete and durable), a SIGINT or SIGTERM
    until the process exits ends it at once with the command's own ``status``, never
    130/143 (nor a KeyboardInterrupt traceback) for a finished run."""
    if not _main_thread():
        return

    def now(signum, frame):
        for f in (sys.stdout, sys.stderr):
            try:
                f.flush()
            except (OSError, ValueError):
                pass
        os._exit(status)

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, now)
