"""A minimal progress bar for long maps, on stderr and only on a terminal.

Piped output, log files and ``--json`` runs stay clean: the bar is drawn only when the stream
is a TTY (or when explicitly forced). No dependency; redraws are rate-limited so a bar over
many fast updates costs nothing measurable.
"""
from __future__ import annotations

import sys
import time


def wants_bar(progress, stream=None) -> bool:
    """``progress``: None = automatic (a TTY only), True = always, False = never."""
    if progress is False:
        return False
    if progress is True:
        return True
    stream = stream if stream is not None else sys.stderr
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed or unusual streams
        return False


class ProgressBar:
    """``with ProgressBar(total, "map") as bar: bar.update(n)``; silent unless enabled."""

    def __init__(self, total: int, label: str = "", *, enabled: bool = True, stream=None,
                 width: int = 30, min_interval: float = 0.1, initial: int = 0,
                 unit: str = "points", chunks: int = 0, chunks_done: int = 0):
        self.unit = unit
        self.chunks, self.chunks_done = int(chunks), int(chunks_done)
        self.total = max(int(total), 0)
        self.label = label
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.min_interval = min_interval
        self.count = int(initial)
        self._start_count = self.count
        self._t0 = time.monotonic()
        self._last = -1.0
        self._drawn = -1
        if self.enabled:
            self._draw(force=True)

    def update(self, n: int = 1, chunks: int = 0):
        """``n`` more units done (and ``chunks`` more chunks, when the bar counts them)."""
        self.chunks_done += int(chunks)
        self.count = min(self.count + int(n), self.total) if self.total else self.count + int(n)
        if self.enabled:
            self._draw(force=self.count >= self.total)

    def close(self):
        if self.enabled:
            if self._drawn != self.count:
                self._draw(force=True)
            self.stream.write("\n")
            self.stream.flush()
            self.enabled = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _draw(self, force=False):
        now = time.monotonic()
        if not force and now - self._last < self.min_interval:
            return
        self._last = now
        self._drawn = self.count
        frac = self.count / self.total if self.total else 1.0
        filled = int(round(frac * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        elapsed = now - self._t0
        new = self.count - self._start_count
        eta = ""
        if 0 < new and elapsed > 0:   # the rate of this run (a resumed one's saved work aside)
            eta = f", {new / elapsed:.3g} {self.unit}/s"
        if 0 < new and self.count < self.total:
            eta += f", ~{elapsed / new * (self.total - self.count):.0f} s left"
        label = f"{self.label} " if self.label else ""
        chunks = f" ({self.chunks_done}/{self.chunks} chunks)" if self.chunks else ""
        self.stream.write(f"\r{label}[{bar}] {self.count}/{self.total} {self.unit}{chunks}, "
                          f"{elapsed:.0f} s{eta}  ")
        self.stream.flush()
