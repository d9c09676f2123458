"""The argument parser of every sph-app command, the options they share and the checks of plain numbers.

A usage error is one line, `PROG: error: MESSAGE (see PROG --help)`, and exit status 2 (app.exits.run_main),
never argparse's usage block.
"""
from __future__ import annotations

import argparse
import math
import os

from .exits import UsageError


class Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(f"{self.prog}: error: {message} (see {self.prog} --help)")


def _config_error(key, value, allowed):
    from solver.errors import ConfigError
    return ConfigError(key, value, allowed)




def cpu_count() -> int:
    return os.cpu_count() or 1


def check_positive(key: str, value, allowed: str = "a number > 0", top: float | None = None):
    """value as a float: finite, > 0 (and <= top); else ConfigError(key, value, allowed)."""
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise _config_error(key, value, allowed) from None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0 \
            or (top is not None and value > top):
        raise _config_error(key, value, allowed)
    return float(value)


def parse_size(key: str, text: str) -> tuple[int, int]:
    """'1280x720' -> (1280, 720), each side from 64 to 8192 px."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise _config_error(key, text, "WIDTHxHEIGHT in pixels, e.g. 1280x720") from None
    if not (64 <= w <= 8192 and 64 <= h <= 8192):
        raise _config_error(key, text, "each side from 64 to 8192 px")
    return w, h


def _threads_type(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = None
    if n is None or not 1 <= n <= cpu_count():
        raise argparse.ArgumentTypeError(f"{text!r}: a CPU thread count from 1 to {cpu_count()} (the CPU count here)")
    return n


# the options shared by the commands that build a configuration: flag -> (add_argument keywords, config key)
CONFIG_OPTIONS = {
    "--preset": (dict(help="a preset name (see sph-app --list-presets); default dambreak"), None),
    "--config": (dict(help="a YAML file with the preset schema"), None),
    "--set": (dict(action="append", default=[], metavar="KEY.SUB=VALUE",
                   help="override any key, e.g. --set physics.cs=0.2 (repeatable)"), None),
    "--method": (dict(help="sph | xsph | present (physics.method)"), "physics.method"),
    "--cs": (dict(type=float, help="Smagorinsky constant C_S (physics.cs)"), "physics.cs"),
    "--visc-mult": (dict(type=float, help="viscosity multiplier m, mu = rho nu m (physics.visc_mult)"),
                    "physics.visc_mult"),
    "--dx": (dict(type=float, help="particle spacing in m (scene.dx)"), "scene.dx"),
    "--t-end": (dict(type=float, help="end time in s (time.t_end)"), "time.t_end"),
    "--arch": (dict(help="cpu | cuda | vulkan | metal | auto (run.arch)"), "run.arch"),
    "--threads": (dict(type=_threads_type, help="CPU threads, from 1 to the CPU count (run.threads)"),
                  "run.threads"),
}


def add_config_options(group, *flags: str, **help_texts) -> None:
    """Add the named shared options; help_texts={'dx': ...} replaces one help text."""
    for flag in flags:
        kw = dict(CONFIG_OPTIONS[flag][0])
        dest = flag[2:].replace("-", "_")
        if dest in help_texts:
            kw["help"] = help_texts[dest]
        group.add_argument(flag, **kw)


def flag_overrides(args, *flags: str) -> list:
    """The (['section', 'key'], value) overrides of the shared options given on the command line."""
    from . import config
    out = [config.parse_override(s) for s in getattr(args, "set", None) or []]
    for flag in flags:
        key = CONFIG_OPTIONS[flag][1]
        value = getattr(args, flag[2:].replace("-", "_"), None)
        if key is not None and value is not None:
            out.append((key.split("."), value))
    return out
