"""A progress bar for rollouts: simulated time, rate and ETA on stderr.

Kept instead of ``tqdm``/``rich`` (no dependency, and two things they do not do out of the box):
the rate and ETA leave out the first chunk, which compiles the rollout, and a stream that is not
a terminal (a log file, a batch job) gets one plain line per update instead of carriage-return
redraws."""

from __future__ import annotations

import sys
import time

__all__ = ["ProgressBar"]


def _fmt_s(x):
    if x != x or x == float("inf"):
        return "?"
    x = int(round(x))
    return f"{x // 3600}:{x // 60 % 60:02d}:{x % 60:02d}" if x >= 3600 else f"{x // 60}:{x % 60:02d}"


class ProgressBar:
    """Call ``bar(t, t0, t_end)`` after each chunk. On a terminal the line is redrawn in place;
    otherwise (a log file, a pipe) one line is written per update, so logs stay readable.

    Rate is simulated seconds per wall second; the ETA uses the rate since the first update after
    the start (so compilation in the first chunk does not distort it)."""

    def __init__(self, stream=None, width=30, label="jaxbeam"):
        self.stream = stream or sys.stderr
        self.width, self.label = width, label
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.start = time.perf_counter()
        self.first = None  # (wall, t) of the second update (after the first chunk: compilation)
        self.calls = 0

    def __call__(self, t, t0, t_end):
        now = time.perf_counter()
        self.calls += 1
        if self.first is None and (self.calls == 2 or t >= t_end):
            self.first = (now, t)
        frac = 0.0 if t_end <= t0 else min(1.0, (t - t0) / (t_end - t0))
        w0, s0 = self.first or (now, t)
        rate = (t - s0) / (now - w0) if now > w0 and t > s0 else float("nan")
        eta = (t_end - t) / rate if rate == rate and rate > 0 else float("nan")
        fill = int(round(frac * self.width))
        bar = "#" * fill + "-" * (self.width - fill)
        speed = f"rate {rate:.3g} sim-s/s" if rate == rate else ("rate ? (measuring)" if self.calls > 1 else "compiling the rollout")
        line = (f"{self.label} [{bar}] {100 * frac:5.1f}%  t = {t:.4g}/{t_end:.4g} s  "
                f"{speed}  elapsed {_fmt_s(now - self.start)}  ETA {_fmt_s(eta)}")
        if self.tty:
            self.stream.write("\r" + line + ("\n" if frac >= 1 else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
