"""A one-line progress bar on stderr: simulated time, steps/s, ETA."""
from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, t_end: float, enabled: bool = True, stream=None, min_interval: float = 0.2, label: str = ""):
        self.t_end = t_end
        self.label = f"{label} " if label else ""
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.min_interval = min_interval
        self.t0 = time.perf_counter()
        self._last = 0.0
        self._sim_t0 = None
        self._steps0 = 0
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def update(self, t: float, steps: int, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if self._sim_t0 is None:
            self._sim_t0, self._steps0, self.t0 = t, steps, now
        if not force and now - self._last < (self.min_interval if self.tty else 5.0):
            return
        self._last = now
        el = max(now - self.t0, 1e-9)
        frac = min(max(t / self.t_end, 0.0), 1.0) if self.t_end > 0 else 1.0
        rate = (steps - self._steps0) / el
        done = t - self._sim_t0
        eta = (self.t_end - t) * el / done if done > 0 else float("nan")
        width = 28
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        eta_s = f"{eta:5.0f} s" if eta == eta else "    ? s"
        line = (f"{self.label}[{bar}] t = {t:.3f} / {self.t_end:g} s  step {steps}  {rate:7.0f} steps/s  "
                f"{done / el:.3g} sim s/s  ETA {eta_s}")
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()
