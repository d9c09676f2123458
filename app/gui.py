"""Interactive GGUI window (issue 5): not built yet."""
import sys


def run_gui(cfg, args) -> int:
    sys.stderr.write("sph-app: error: the interactive window is not available in this version; "
                     "run with --headless --frames DIR\n")
    return 2
