"""sph-app command line.

    sph-app --preset dambreak --headless --frames out/     the main job
    sph-app --preset dambreak                              the interactive window
    sph-app --list-presets | --show-config ... | --resume out/ | --version
    sph-app validate | compare | bench | channel-stats ...  (SUBCOMMANDS)

Exit statuses: app.exits. Nothing heavy is imported at module level: a Ctrl-C while Taichi loads is one line.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
from pathlib import Path

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")  # keep stdout for our own output
os.environ.setdefault("TI_LOG_LEVEL", "error")  # the compiler's warnings are not the user's business

from . import exits  # noqa: E402
from .argbase import Parser, add_config_options, flag_overrides, parse_size  # noqa: E402

# name: (module, function, one line for --help)
SUBCOMMANDS = {
    "validate": ("app.validate_cli", "main_validate",
                 "the dam break against Martin & Moyce (1952): every method x dx, errors, plots, snapshot panels; "
                 "dambreak_pressure: the far wall's load against Buchner (2002)"),
    "compare": ("app.compare", "main_compare",
                "several methods in lock-step from one initial state: one side-by-side video and compare.json"),
    "bench": ("app.bench", "main_bench", "speed | accuracy | stability sweeps (resumable, CSV and charts) | gui"),
    "channel-stats": ("app.channel", "main_channel_stats",
                      "open-channel statistics of a run: log law, u*, Re, Fr, intensities, free surface"),
}


def _size(text: str):
    try:
        return parse_size("--size", text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _steps_per_frame(text: str):
    if text == "auto":
        return "auto"
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= 400:
        raise argparse.ArgumentTypeError(f"--steps-per-frame {text!r}: 'auto' or an integer from 1 to 400")
    return n


def _gui_frames(text: str):
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"--gui-frames {text!r}: a whole number of frames >= 1")
    return n


def build_parser() -> argparse.ArgumentParser:
    from solver import __version__
    width = max(len(n) for n in SUBCOMMANDS)
    commands = "\n".join(f"  {name:{width}s}  {line}" for name, (_, _, line) in SUBCOMMANDS.items())
    p = Parser(prog="sph-app", formatter_class=argparse.RawDescriptionHelpFormatter,
               description="Turbulent free-surface SPH in Taichi: sph (WCSPH), xsph and the paper's "
               "sub-particle-stress method ('present') on the dam break and open-channel flow.",
               epilog=f"sub-commands (sph-app COMMAND --help):\n{commands}\n\n"
               "exit status: 0 done, 2 bad input or a file-system error, 3 diverged, 130 Ctrl-C, 143 SIGTERM, "
               "129 SIGHUP")
    p.add_argument("--version", action="version", version=f"sph-app {__version__}")
    src = p.add_argument_group("configuration")
    add_config_options(src, "--preset", "--config", "--set", "--method", "--cs", "--visc-mult", "--dx", "--t-end",
                       "--arch", "--threads")
    src.add_argument("--probes", metavar="FILE", help="a YAML file with a list `probes:` (pressure, velocity, level; "
                     "docs/configuration.md) that replaces the configuration's: a headless run samples them into "
                     "probes.csv")
    src.add_argument("--list-presets", action="store_true", help="list the presets and exit")
    src.add_argument("--show-config", action="store_true", help="print the resolved YAML and exit")
    run = p.add_argument_group("running")
    run.add_argument("--headless", action="store_true", help="no window: simulate and write frames")
    run.add_argument("--frames", "--out", dest="frames", metavar="DIR", help="output folder of a headless run")
    run.add_argument("--overwrite", action="store_true",
                     help="replace the output of an earlier run in DIR (only the files a run writes)")
    run.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its latest snapshot")
    run.add_argument("--from-snapshot", metavar="FILE", help="a new headless run (into --frames DIR, under the "
                     "configuration given here) that starts from the state in FILE, another run's snapshot; run.json "
                     "records where it came from")
    run.add_argument("--size", type=_size, metavar="WxH", help="frame size in pixels (render.width/height)")
    run.add_argument("--vtk", action="store_true", help="also write ParaView .vtk files at the snapshot times")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    win = p.add_argument_group("window (without --headless)")
    win.add_argument("--steps-per-frame", type=_steps_per_frame, metavar="N|auto",
                     help="solver steps per drawn frame; default auto: as many as keep the display >= 20 fps")
    win.add_argument("--gui-out", metavar="DIR", help="folder for saved frames and videos (default: .)")
    win.add_argument("--gui-log", metavar="FILE", help="write the window's events and read-outs as JSON lines")
    win.add_argument("--gui-script", metavar="FILE",
                     help="timed actions, one a line: WHEN ACTION [VALUE], WHEN = frame (30), seconds (2.5s) "
                          "or simulated time (t=0.05); e.g. '2s cs 0.2', 't=0.05 method present', '90 quit'")
    win.add_argument("--gui-frames", type=_gui_frames, metavar="N", help="close the window after N frames")
    win.add_argument("--gui-offscreen", action="store_true",
                     help="render the window offscreen (no display needed; Vulkan still is)")
    return p


FLAGS = ("--method", "--cs", "--visc-mult", "--dx", "--t-end", "--arch", "--threads")


def overrides_from(args) -> list:
    out = flag_overrides(args, *FLAGS)
    if args.size is not None:
        out += [(["render", "width"], args.size[0]), (["render", "height"], args.size[1])]
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    sub = argv[0] if argv[:1] and argv[0] in SUBCOMMANDS else None
    with exits.sigterm_raises():
        return exits.run_main(f"sph-app {sub}" if sub else "sph-app", _dispatch, sub, argv)


def _dispatch(sub, argv) -> int:
    with exits.signals_deferred():  # Taichi loads: a Ctrl-C now takes effect once it has
        importlib.import_module("solver")  # Taichi
        module = importlib.import_module(SUBCOMMANDS[sub][0] if sub else "app.config")
    if sub:
        return getattr(module, SUBCOMMANDS[sub][1])(argv[1:])
    return _main(argv)


def _main(argv) -> int:
    from solver.errors import ConfigError

    from . import config
    args = build_parser().parse_args(argv)
    if args.list_presets:
        for name in config.preset_names():
            desc = config.parse_yaml(config.preset_text(name), name).get("description", "")
            print(f"{name:20s} {desc}")
        return 0
    ov = overrides_from(args)
    if args.resume:
        from . import headless
        for flag, given in (("--preset", args.preset), ("--config", args.config), ("--frames", args.frames),
                            ("--overwrite", args.overwrite), ("--show-config", args.show_config),
                            ("--probes", args.probes), ("--from-snapshot", args.from_snapshot)):
            if given not in (None, False):
                raise ConfigError(flag, given, "not with --resume (the run folder's run.json holds the configuration "
                                  "and the run continues in its folder)")
        return headless.resume(Path(args.resume), overrides=ov, quiet=args.quiet, vtk=args.vtk)
    cfg = config.resolve(args.preset, args.config, ov, probes_path=args.probes)
    if args.show_config:
        sys.stdout.write(config.dump(cfg))
        return 0
    if args.headless:
        from . import headless
        if not args.frames:
            raise ConfigError("--frames", None, "an output folder for the headless run, e.g. --frames out/")
        return headless.run(cfg, Path(args.frames), overwrite=args.overwrite, quiet=args.quiet, vtk=args.vtk,
                            from_snapshot=Path(args.from_snapshot) if args.from_snapshot else None)
    if args.from_snapshot:
        raise ConfigError("--from-snapshot", args.from_snapshot, "a headless run (--headless --frames DIR): a run "
                          "from a snapshot writes a run folder of its own")
    from . import gui
    return gui.run_gui(cfg, args)


def entry() -> None:
    """The `sph-app` executable: main(), then exit with its status.

    A Ctrl-C that lands inside an extension module's embedded Python (Taichi's, while it loads) makes the
    interpreter end itself with SIGINT at exit even though main() caught it and said so; after an interrupt the
    process therefore ends at once with 130 or 143 (nothing is open: every file is written whole)."""
    rc = main()
    if rc in (exits.INTERRUPTED, exits.TERMINATED, exits.HUNG_UP):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    sys.exit(rc)


if __name__ == "__main__":
    entry()
