"""Progress display for long jobs: a bar that redraws in place on a TTY, silent otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``with Progress(total, "replay") as p: p.update(done)``.

    Draws on ``stream`` (standard error by default) only when it is a terminal, at most ten
    times a second, so piping a command's output to a file stays clean.
    """

    def __init__(self, total: float, label: str, stream: TextIO | None = None,
                 unit: str = "") -> None:
        self.total = max(float(total), 1e-12)
        self.label = label
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = 0.0
        self._start = time.monotonic()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()

    def update(self, done: float, note: str = "") -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < 0.1 and done < self.total:
            return
        self._last = now
        frac = min(max(done / self.total, 0.0), 1.0)
        width = 30
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        elapsed = now - self._start
        self.stream.write(f"\r{self.label} [{bar}] {100 * frac:5.1f}% "
                          f"{elapsed:6.1f} s {note}\x1b[K")
        self.stream.flush()
