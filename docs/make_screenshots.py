"""Produce docs/screenshots/*.png of the main window in its key states.

Each state is a settings file (mesh, layout, directions, visible tab) plus a run of
``ttbtf-gui --screenshot OUT.png --window-size WxH [--compress ...]`` at 1600 x 1000
(the ``min-*`` states: at the window's minimum size); without a display the runs go
through ``xvfb-run -a``.

    python docs/make_screenshots.py [--size 32] [--only NAME ...]
"""

from __future__ import annotations

import argparse
import configparser
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "screenshots"

# name: (settings, --compress, description)
State = tuple[dict[str, object], str | None, str]


def _scene(mesh: str, azimuth: int, elevation: int, what: str, **more: object) -> State:
    """A scene-mode state (per-texel view and light) after every method's job."""
    return ({"view/mesh": mesh, "scene/on": "true", "scene/azimuth": azimuth,
             "scene/elevation": elevation, **{k.replace("_", "/"): v for k, v in more.items()}},
            "all", what)


STATES: dict[str, State] = {
    "01-default-material": ({"view/layout": "original", "view/light": 30, "view/view": 0},
                            None, "the built-in material opened, original only"),
    "02-tt-vs-tucker": ({"view/layout": "compare", "view/light": 30, "view/view": 7},
                        "all", "one job per method done: side by side with the error maps"),
    "03-sphere-grazing-light": ({"view/mesh": "sphere", "view/layout": "compare",
                                 "view/light": 62, "view/view": 0}, "all",
                                "the same results on a sphere under a grazing light"),
    "04-cloth-error-maps": ({"view/mesh": "cloth", "view/layout": "compare", "view/light": 12,
                             "view/view": 3, "view/tab": 1}, "all",
                            "draped cloth, and the spatial/angular error maps"),
    "05-charts": ({"view/layout": "tt", "view/tab": 2, "view/light": 40}, "all",
                  "rank profile and PSNR against size"),
    "06-scene-sphere-light-left": _scene("sphere", 200, 35, "scene mode: per-texel view and "
                                         "light on a sphere"),
    "07-scene-sphere-light-grazing": _scene("sphere", 330, 10, "scene mode: the light moved to "
                                            "a grazing angle"),
    "08-scene-cloth-light-high": _scene("cloth", 250, 60, "scene mode: draped cloth under a "
                                        "high light"),
    "09-scene-cloth-light-low": _scene("cloth", 20, 20, "scene mode: draped cloth, light low "
                                       "from the other side"),
    "10-min-compare": ({"view/layout": "compare", "view/light": 30, "view/view": 7}, "all",
                       "the minimum window size: every method side by side, all controls"),
    "11-min-scene-charts": _scene("sphere", 200, 35, "the minimum window size in scene mode, "
                                  "with the charts tab", view_tab=2),
}
#: The window size of a state: 1600 x 1000, or the minimum for the ``NN-min-*`` states.
WINDOW, MIN_WINDOW = "1600x1000", "min"


def write_settings(path: Path, values: dict[str, object]) -> None:
    cfg = configparser.ConfigParser()
    cfg.optionxform = str  # keep key case
    for key, value in values.items():
        group, name = key.split("/", 1)
        if not cfg.has_section(group):
            cfg.add_section(group)
        cfg.set(group, name, str(value))
    with open(path, "w") as f:
        cfg.write(f)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", type=int, default=32, help="texels per side (default 32)")
    p.add_argument("--only", nargs="*", help="state names to produce (default: all)")
    args = p.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    prefix: list[str] = []
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        if shutil.which("xvfb-run") is None:
            print("no display and no xvfb-run: install xvfb", file=sys.stderr)
            return 1
        prefix = ["xvfb-run", "-a", "-s", "-screen 0 1920x1200x24"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    failed = 0
    for name, (values, compress, what) in STATES.items():
        if args.only and name not in args.only:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            ini = Path(tmp) / "settings.ini"
            write_settings(ini, values)
            out = OUT / f"{name}.png"
            cmd = [*prefix, sys.executable, "-m", "ttbtf_app.gui", "--screenshot", str(out),
                   "--size", str(args.size), "--settings", str(ini), "--window-size",
                   MIN_WINDOW if "-min-" in f"-{name}" else WINDOW]
            if compress:
                cmd += ["--compress", compress]
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
            status = "ok" if proc.returncode == 0 else f"FAILED ({proc.returncode})"
            print(f"{out.relative_to(ROOT)}: {what} [{status}, {time.perf_counter() - t0:.0f} s]")
            if proc.returncode != 0:
                failed += 1
                print(proc.stderr[-3000:], file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
