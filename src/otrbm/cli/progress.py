"""Progress and status output for the CLI: shown on a terminal, silent with --quiet or when piped."""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager


class Reporter:
    """Prints step messages and a progress line to stderr when enabled.

    ``enabled`` defaults to "stderr is a terminal"; ``--quiet`` forces it off.
    Results go to stdout; everything from here goes to stderr.
    """

    def __init__(self, quiet: bool = False, stream=None) -> None:
        self.stream = stream or sys.stderr
        self.enabled = (not quiet) and bool(getattr(self.stream, "isatty", lambda: False)())
        self.quiet = quiet

    def info(self, msg: str) -> None:
        """A status line (only on a terminal, not with --quiet)."""
        if self.enabled:
            print(msg, file=self.stream, flush=True)

    def warn(self, msg: str) -> None:
        """A warning: always printed unless --quiet."""
        if not self.quiet:
            print(f"otrbm: warning: {msg}", file=self.stream, flush=True)

    @contextmanager
    def step(self, label: str):
        """Time a step: prints ``label ...`` then ``done (1.2 s)``."""
        t0 = time.perf_counter()
        if self.enabled:
            print(f"{label} ...", end="", file=self.stream, flush=True)
        try:
            yield
        except BaseException:
            if self.enabled:
                print(" failed", file=self.stream, flush=True)
            raise
        if self.enabled:
            print(f" done ({time.perf_counter() - t0:.1f} s)", file=self.stream, flush=True)

    def progress(self, label: str, fraction: float, extra: str = "") -> None:
        """Redraw a one-line progress bar (fraction in [0, 1])."""
        if not self.enabled:
            return
        width = 30
        k = int(round(max(0.0, min(1.0, fraction)) * width))
        end = "\n" if fraction >= 1.0 else ""
        print(f"\r{label} [{'#' * k}{'.' * (width - k)}] {100 * fraction:5.1f}% {extra}", end=end,
              file=self.stream, flush=True)
