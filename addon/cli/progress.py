"""Progress of long work on a terminal: one line on stderr, rewritten in place, with the stage,
the share done and an estimate of the time left. Shown only when stderr is a terminal (a log
or CI gets nothing) and not with --quiet."""

from __future__ import annotations

import sys
import time

# The clock a run's progress reads (seconds). A test puts a clock of its own here, so that what
# the line says does not depend on how fast the machine happens to be.
CLOCK = time.monotonic


class Progress:
    def __init__(self, label, stream=None, enabled=True, clock=None):
        clock = CLOCK if clock is None else clock
        self.label, self.stream, self.enabled, self.clock = label, stream, enabled, clock
        self.t0 = clock()
        self.shown = False

    @classmethod
    def for_run(cls, quiet, label):
        """Shown on stderr when it is a terminal and the run is not --quiet."""
        stream = sys.stderr
        tty = bool(getattr(stream, "isatty", None)) and stream.isatty()
        return cls(label, stream, enabled=tty and not quiet)

    def update(self, fraction, stage):
        if not self.enabled:
            return
        elapsed = self.clock() - self.t0
        left = ""
        if 0.02 < fraction < 1.0 and elapsed > 0.5:
            left = f", {_duration(elapsed * (1.0 - fraction) / fraction)} left"
        self.stream.write(f"\r\x1b[K{self.label}: {stage} {100 * fraction:.0f} %{left}")
        self.stream.flush()
        self.shown = True

    def clear(self):
        """Take the line away (before a line of output, and at the end)."""
        if self.shown:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self.shown = False


def _duration(seconds) -> str:
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    return f"{seconds // 60} min {seconds % 60:02d} s"
