"""The progress bar (app/progress.py): its rate and ETA follow the last RATE_WINDOW_S of the run."""
import io
import re

from app import progress as P


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def _run(monkeypatch, phases, t_end=10.0):
    """phases: (wall seconds, steps/s, simulated s per step); a line every second. Returns the last line."""
    clock = Clock()
    monkeypatch.setattr(P.time, "perf_counter", clock)
    out = io.StringIO()
    bar = P.Progress(t_end, stream=out)
    t, steps = 0.0, 0
    bar.update(t, steps)
    for seconds, rate, dt in phases:
        for _ in range(int(seconds)):
            clock.now += 1.0
            steps += rate
            t += rate * dt
            bar.update(t, steps, force=True)
    return out.getvalue().strip().splitlines()[-1], t


def _numbers(line):
    rate = float(re.search(r"(\d+) steps/s", line).group(1))
    sim_rate = float(re.search(r"([\d.e+-]+) sim s/s", line).group(1))
    eta = float(re.search(r"ETA\s+(\d+) s", line).group(1))
    return rate, sim_rate, eta


def test_steady_run_reports_its_rate_and_eta(monkeypatch):
    line, t = _run(monkeypatch, [(30, 200, 1e-4)])  # 200 steps/s, 0.02 sim s/s, at t = 0.6 s of 10 s
    rate, sim_rate, eta = _numbers(line)
    assert rate == 200 and abs(sim_rate - 0.02) < 1e-9
    assert abs(eta - (10.0 - t) / 0.02) <= 1


def test_rate_and_eta_follow_a_slowdown(monkeypatch):
    """200 steps/s for 60 s, then 20 steps/s for 20 s: the bar shows 20 steps/s and the ETA at the new pace
    (the average since the start, 155 steps/s, would promise a finish about 8 x too early)."""
    line, t = _run(monkeypatch, [(60, 200, 1e-4), (20, 20, 1e-4)])
    rate, sim_rate, eta = _numbers(line)
    assert rate == 20 and abs(sim_rate - 0.002) < 1e-9
    assert abs(eta - (10.0 - t) / 0.002) <= 1


def test_a_short_run_takes_its_rate_from_the_start(monkeypatch):
    line, _ = _run(monkeypatch, [(4, 100, 1e-3), (2, 50, 1e-3)])  # 6 s < RATE_WINDOW_S
    assert _numbers(line)[0] == round((4 * 100 + 2 * 50) / 6)
