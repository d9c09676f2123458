"""The window's read-outs box: its text lines from GuiController.status() (app/gui_state.py)."""
from __future__ import annotations

READOUT_LINES = 10  # the read-outs box: these lines, the stability line and a recording line (one more with probes)


def readout_lines(st: dict, dim: int) -> list:
    """The read-outs' text lines (without the stability line) from GuiController.status(): under DFSPH the
    pressure solver's line has the last step's density-solve iterations and density error (app.progress.solver_text,
    as the progress line)."""
    unit = "J/m" if dim == 2 else "J"  # 2D particles carry mass per metre of depth
    e, de = st["energy"], st["energy_change"]
    e0 = e - de
    rel = f" ({100 * de / abs(e0):+.2g} %)" if e0 else ""
    s, d, n = st["step_time"], st["draw_time"], st["steps_per_frame"]
    if s is not None and d is not None:
        split = (f"frame: {n} steps {1e3 * n * s:.1f} ms ({1e3 * s:.2f} ms each), "
                 f"drawing {1e3 * d:.1f} ms")
    else:
        split = "frame: timing after the first frames"
    return [f"t = {st['t']:.4f} s   step {st['step']}   dt = {st['dt']:.2e} s",
            f"particles: {st['n_fluid']} fluid + {st['n'] - st['n_fluid']} wall = {st['n']}",
            f"E = {e:.4g} {unit}   since t = 0: {de:+.3g} {unit}{rel}",
            f"{st['steps_per_s']:.0f} steps/s   {st['sim_per_wall']:.3g} sim s per wall s   "
            f"stepping {100 * st['step_share']:.0f} %",
            f"display {st['fps']:.1f} fps   {n} steps/frame{' (auto)' if st['auto_steps'] else ''}",
            split,
            f"{st['method']}   C_S = {st['cs']:.3f}   viscosity x{st['visc_mult']:.3g}   {st['density_diffusion']}",
            f"pressure solver: {st['solver_text'] or st['pressure']}"] \
        + ([probe_line(st["probes"])] if st.get("probes") else [])


def probe_line(values) -> str:
    """The probes' read-out: NAME = value unit for each probes.csv column (gui_state.probe_values)."""
    return "probes: " + "   ".join(f"{c} = {v:.4g} {u}" for c, v, u in values)
