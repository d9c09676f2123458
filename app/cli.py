"""sph-app command line.

    sph-app --preset dambreak --headless --frames out/     the main job
    sph-app --preset dambreak                              the interactive window
    sph-app --list-presets | --show-config ... | --resume out/ | --version
    sph-app validate dambreak --out DIR [--dx ...]          dam break against Martin & Moyce (1952)
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")  # keep stdout for our own output
os.environ.setdefault("TI_LOG_LEVEL", "warn")

from solver.errors import ConfigError  # noqa: E402

EXIT_CONFIG = 2


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line, exit status 2."""

    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {message} (see {self.prog} --help)\n")
        sys.exit(EXIT_CONFIG)


def _size(text: str):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--size {text!r}: WIDTHxHEIGHT in pixels, e.g. 1280x720") from None
    if not (64 <= w <= 8192 and 64 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"--size {text!r}: each side from 64 to 8192 px")
    return w, h


def build_parser() -> argparse.ArgumentParser:
    from solver import __version__
    p = _Parser(prog="sph-app", description="Turbulent free-surface SPH in Taichi: sph (WCSPH), xsph and the "
                "paper's sub-particle-stress method ('present') on the dam break and open-channel flow. "
                "Sub-commands: 'sph-app validate dambreak --out DIR' (see sph-app validate --help).")
    p.add_argument("--version", action="version", version=f"sph-app {__version__}")
    src = p.add_argument_group("configuration")
    src.add_argument("--preset", help="a preset name (see --list-presets); default dambreak")
    src.add_argument("--config", help="a YAML file with the preset schema")
    src.add_argument("--set", action="append", default=[], metavar="KEY.SUB=VALUE",
                     help="override any key, e.g. --set physics.cs=0.2 (repeatable)")
    src.add_argument("--method", help="sph | xsph | present (physics.method)")
    src.add_argument("--cs", type=float, help="Smagorinsky constant C_S (physics.cs)")
    src.add_argument("--visc-mult", type=float, help="viscosity multiplier m, mu = rho nu m (physics.visc_mult)")
    src.add_argument("--dx", type=float, help="particle spacing in m (scene.dx)")
    src.add_argument("--t-end", type=float, help="end time in s (time.t_end)")
    src.add_argument("--arch", help="cpu | cuda | vulkan | metal | auto (run.arch)")
    src.add_argument("--threads", type=int, help="CPU threads (run.threads)")
    src.add_argument("--list-presets", action="store_true", help="list the presets and exit")
    src.add_argument("--show-config", action="store_true", help="print the resolved YAML and exit")
    run = p.add_argument_group("running")
    run.add_argument("--headless", action="store_true", help="no window: simulate and write frames")
    run.add_argument("--frames", "--out", dest="frames", metavar="DIR", help="output folder of a headless run")
    run.add_argument("--overwrite", action="store_true", help="replace the output of an earlier run in DIR")
    run.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last snapshot")
    run.add_argument("--size", type=_size, metavar="WxH", help="frame size in pixels (render.width/height)")
    run.add_argument("--vtk", action="store_true", help="also write ParaView .vtk files at the snapshot times")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    def steps_per_frame(text: str):
        if text == "auto":
            return "auto"
        try:
            n = int(text)
        except ValueError:
            n = 0
        if not 1 <= n <= 400:
            raise argparse.ArgumentTypeError(f"--steps-per-frame {text!r}: 'auto' or an integer from 1 to 400")
        return n

    win = p.add_argument_group("window (without --headless)")
    win.add_argument("--steps-per-frame", type=steps_per_frame, metavar="N|auto",
                     help="solver steps per drawn frame; default auto: as many as keep the display >= 20 fps")
    win.add_argument("--gui-out", metavar="DIR", help="folder for saved frames and videos (default: .)")
    win.add_argument("--gui-log", metavar="FILE", help="write the window's events and read-outs as JSON lines")
    win.add_argument("--gui-script", metavar="FILE",
                     help="timed actions, one a line: WHEN ACTION [VALUE], WHEN = frame (30), seconds (2.5s) "
                          "or simulated time (t=0.05); e.g. '2s cs 0.2', 't=0.05 method present', '90 quit'")
    win.add_argument("--gui-frames", type=int, metavar="N", help="close the window after N frames")
    win.add_argument("--gui-offscreen", action="store_true",
                     help="render the window offscreen (no display needed; Vulkan still is)")
    return p



FLAG_KEYS = (("method", "physics.method"), ("cs", "physics.cs"), ("visc_mult", "physics.visc_mult"),
             ("dx", "scene.dx"), ("t_end", "time.t_end"), ("arch", "run.arch"), ("threads", "run.threads"))


def overrides_from(args) -> list:
    from . import config
    out = [config.parse_override(s) for s in args.set]
    for attr, key in FLAG_KEYS:
        val = getattr(args, attr)
        if val is not None:
            out.append((key.split("."), val))
    if args.size is not None:
        out += [(["render", "width"], args.size[0]), (["render", "height"], args.size[1])]
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        return _main(argv)
    except ConfigError as e:
        sys.stderr.write(f"sph-app: error: {e}\n")
        return EXIT_CONFIG


SUBCOMMANDS = {"validate": ("app.validate", "main_validate"), "compare": ("app.compare", "main_compare"),
               "channel-stats": ("app.channel", "main_channel_stats"),
               "bench": ("app.bench", "main_bench")}


def _main(argv) -> int:
    from . import config
    if argv[:1] and argv[0] in SUBCOMMANDS:
        import importlib
        mod, fn = SUBCOMMANDS[argv[0]]
        return getattr(importlib.import_module(mod), fn)(argv[1:])
    args = build_parser().parse_args(argv)
    if args.list_presets:
        for name in config.preset_names():
            desc = config.parse_yaml(config.preset_text(name), name).get("description", "")
            print(f"{name:20s} {desc}")
        return 0
    ov = overrides_from(args)
    if args.resume:
        from . import headless
        if args.preset or args.config:
            raise ConfigError("--resume", args.resume, "a run folder alone (its run.json holds the configuration)")
        return headless.resume(Path(args.resume), overrides=ov, quiet=args.quiet, vtk=args.vtk)
    cfg = config.resolve(args.preset, args.config, ov)
    if args.show_config:
        sys.stdout.write(config.dump(cfg))
        return 0
    if args.headless:
        from . import headless
        if not args.frames:
            raise ConfigError("--frames", None, "an output folder for the headless run, e.g. --frames out/")
        out = Path(args.frames)
        headless.prepare_out_dir(out, args.overwrite)
        return headless.HeadlessRun(cfg, out, quiet=args.quiet, vtk=args.vtk).run()
    from . import gui
    return gui.run_gui(cfg, args)


if __name__ == "__main__":
    sys.exit(main())
