"""The --gui-script file: timed actions for the window (GuiController.apply), each line checked before the
window opens and handed out as it falls due (ScriptPlayer)."""
from __future__ import annotations

import math

from solver.params import METHODS
from solver.schema import PRESSURE_SOLVERS

from .gui_state import CS_RANGE, FIELDS, SPF_RANGE, VISC_RANGE, GuiController, on_off


class ScriptError(ValueError):
    pass


def parse_script(text: str, source: str = "--gui-script") -> list:
    """Timed actions, one a line: WHEN ACTION [VALUE]   (# starts a comment)

    WHEN is a frame number (`30`), wall seconds after the first frame (`2.5s`) or a
    simulated time reached (`t=0.05`). ACTION is one of GuiController.ACTIONS, or
    `key K` (the key K as if pressed). Returns [(kind, when, action, value)] with kind
    'frame' | 'wall' | 'sim', in file order.
    """
    out = []
    for no, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2 or len(parts) > 3:
            raise ScriptError(f"{source} line {no}: {raw.strip()!r}: WHEN ACTION [VALUE], e.g. '2.5s cs 0.2'")
        when, action = parts[0], parts[1]
        value = _script_value(parts[2]) if len(parts) == 3 else None
        try:
            if when.startswith("t="):
                kind, w = "sim", float(when[2:])
            elif when.endswith("s"):
                kind, w = "wall", float(when[:-1])
            else:
                kind, w = "frame", int(when)
        except ValueError:
            w = math.nan
        if not (math.isfinite(w) and w >= 0):
            raise ScriptError(f"{source} line {no}: {when!r}: a frame number (30), seconds (2.5s) "
                              "or a simulated time (t=0.05), each >= 0") from None
        if action not in GuiController.ACTIONS and action != "key":
            raise ScriptError(f"{source} line {no}: {action!r}: one of {', '.join(GuiController.ACTIONS)}, key")
        if action == "key" and value is None:
            raise ScriptError(f"{source} line {no}: 'key' needs a key, e.g. '30 key space'")
        allowed = _value_error(action, value)
        if allowed:
            raise ScriptError(f"{source} line {no}: {raw.strip()!r}: {action} takes {allowed}")
        out.append((kind, w, action, value))
    return out


def _number(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def _value_error(action: str, value):
    """What the action's VALUE may be, where this one is not that (every line is checked before the window
    opens, so that none fails mid-run); None where it is fine."""
    if action == "method":
        ok = value in METHODS or (isinstance(value, int) and 1 <= value <= len(METHODS))
        return None if ok else f"a method: {', '.join(METHODS)} or 1 .. {len(METHODS)}"
    if action == "pressure":
        return None if value in PRESSURE_SOLVERS else f"a pressure solver: one of {', '.join(PRESSURE_SOLVERS)}"
    if action == "cs":
        return None if _number(value) else f"a Smagorinsky constant, a number (set within {CS_RANGE[0]:g} .. " \
                                            f"{CS_RANGE[1]:g})"
    if action == "visc":
        return None if value in (None, "default") or (_number(value) and value > 0) else \
            f"a viscosity multiplier > 0 (set within {VISC_RANGE[0]:g} .. {VISC_RANGE[1]:g}) or default"
    if action == "steps_per_frame":
        return None if value in (None, "auto") or isinstance(value, int) else \
            f"a whole number of steps (set within {SPF_RANGE[0]} .. {SPF_RANGE[1]}) or auto"
    if action == "field":
        return None if value in FIELDS else f"a field: one of {', '.join(FIELDS)}"
    if action in ("auto_range", "restart_on_method"):
        try:
            on_off(value)
        except ValueError:
            return "on or off (or nothing: on)"
        return None
    if action == "key":
        return None
    return None if value is None else "no value"


class ScriptPlayer:
    """Hands out the script's actions as they fall due (each once, in file order)."""

    def __init__(self, items):
        self.items = list(items)

    def due(self, frame: int, wall: float, sim_t: float) -> list:
        ready = []
        while self.items:
            kind, when, action, value = self.items[0]
            now = {"frame": frame, "wall": wall, "sim": sim_t}[kind]
            if now + 1e-12 < when:
                break
            ready.append((action, value))
            self.items.pop(0)
        return ready

    @property
    def done(self) -> bool:
        return not self.items


def _script_value(s: str):
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        return s
