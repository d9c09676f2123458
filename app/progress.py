"""A one-line progress bar on stderr: simulated time, steps/s, ETA."""
from __future__ import annotations

import sys
import time
from collections import deque

# steps/s, sim s/s and the ETA come from the last RATE_WINDOW_S of wall time (from the start before that), so
# that they follow a run that slows down or speeds up (a splash, a busy machine) instead of its average
RATE_WINDOW_S = 10.0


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
        self._samples = deque()  # (wall time, simulated time, steps) at each line written, oldest first
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def update(self, t: float, steps: int, force: bool = False, extra: str = "") -> None:
        """extra: text after the ETA (DFSPH's iterations and density error)."""
        if not self.enabled:
            return
        now = time.perf_counter()
        if self._sim_t0 is None:
            self._sim_t0, self.t0 = t, now
            self._samples.append((now, t, steps))
        if not force and now - self._last < (self.min_interval if self.tty else 5.0):
            return
        self._last = now
        self._samples.append((now, t, steps))
        while len(self._samples) > 2 and now - self._samples[1][0] >= RATE_WINDOW_S:
            self._samples.popleft()  # the oldest sample left still opens a window of at least RATE_WINDOW_S
        w0, t_w0, steps_w0 = self._samples[0]
        el = max(now - w0, 1e-9)
        frac = min(max(t / self.t_end, 0.0), 1.0) if self.t_end > 0 else 1.0
        rate, sim_rate = (steps - steps_w0) / el, (t - t_w0) / el
        eta = (self.t_end - t) / sim_rate if sim_rate > 0 else float("nan")
        width = 28
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        eta_s = f"{eta:5.0f} s" if eta == eta else "    ? s"
        line = (f"{self.label}[{bar}] t = {t:.3f} / {self.t_end:g} s  step {steps}  {rate:7.0f} steps/s  "
                f"{sim_rate:.3g} sim s/s  ETA {eta_s}{extra}")
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        """A line of its own on the stream (a warning), the bar going on below it."""
        if self.enabled and self.tty:
            self.stream.write("\n")
        self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def solver_text(sim) -> str:
    """The progress line's DFSPH part (physics.md 3.10): the last step's density-solve iterations and the
    compression left; empty under WCSPH."""
    if sim.params.pressure != "dfsph":
        return ""
    st = sim.solver_stats
    return f"  dfsph {st['iterations_density']} it, {st['density_error']:.3f} %"
