"""A screenshot of the live viewer mid-flight: ``plan-and-fly --live URL`` streaming to the real rerun viewer.

    python scripts/live_screenshot.py OUT.png [--port 9886] [--time-scale 0.5] [--warmup 30] [--at 12]

Under a virtual X server (as scripts/screenshots.py: Xvfb with Composite, the viewer on software Vulkan),
the viewer rerun-sdk ships listens on --port (``rerun --port P``); once it has had --warmup seconds to
draw its first frame, the CLI flies the loopback test vehicle (tests/fakevehicle.py, its clock at
--time-scale times the wall: 0.5 makes its 13 s flight last 26 s) with ``--live rerun+http://127.0.0.1:P/proxy``,
and the whole screen is grabbed --at seconds after the vehicle armed (comma-separated for several:
OUT's stem gets -<seconds>s). Needs Xvfb, ImageMagick's ``import`` and a Vulkan driver (Debian:
``apt-get install xvfb imagemagick mesa-vulkan-drivers xdotool``). ``--click X,Y@SECONDS`` presses there
first (the status tab: 1357,50). Prints the files written.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "scripts"))

from fakevehicle import FakeVehicle  # noqa: E402
from mission_plans import AROUND, HOME, write_plan  # noqa: E402
from rerun_sink import _listening, url  # noqa: E402
from screenshots import live_viewer, missing_tools, press  # noqa: E402

from mission.cli import main as cli  # noqa: E402


def shoot(out: Path, port: int, time_scale: float, warmup: float, at: list[float], clicks: dict | None = None,
          size: str = "1920x1080") -> list[Path]:
    vehicle = None
    shots: list[Path] = []
    with live_viewer(out, port, size) as display:
        try:
            while not _listening(port):
                time.sleep(0.1)
            time.sleep(warmup)  # software Vulkan: the first frame takes 10-30 s
            vehicle = FakeVehicle(home=HOME, time_scale=time_scale).start()
            grabs = threading.Thread(target=_grab, args=(vehicle, display, out, at, shots, clicks or {}), daemon=True)
            grabs.start()
            with tempfile.TemporaryDirectory(prefix="live-shot-") as work:  # the CLI in the main thread: it handles signals
                plan = write_plan(Path(work) / "in", AROUND)
                cli(["--connect", vehicle.url, "--plan", str(plan), "--out", str(Path(work) / "run"), "--no-progress",
                     "--yes", "--live", url(port)])
            grabs.join(60)
        finally:
            if vehicle is not None:
                vehicle.stop()
    return shots


def _grab(vehicle, display: str, out: Path, at: list[float], shots: list, clicks: dict) -> None:
    """The screenshots, ``at`` seconds after the vehicle armed; ``clicks``: delay -> (x, y) pressed just before."""
    deadline = time.monotonic() + 120
    while not vehicle.armed and time.monotonic() < deadline:
        time.sleep(0.05)
    armed = time.monotonic()
    for delay in sorted(at):
        time.sleep(max(0.0, armed + delay - time.monotonic()))
        env = {**os.environ, "DISPLAY": display}
        if delay in clicks:
            press(env, *clicks[delay])
        # The pointer out of the way: its hover tooltip would cover a view.
        subprocess.run(["xdotool", "mousemove", "0", "0"], env=env, timeout=10, check=False)
        shot = out if len(at) == 1 else out.with_name(f"{out.stem}-{delay:g}s{out.suffix}")
        subprocess.run(["import", "-display", display, "-window", "root", str(shot)], check=True, timeout=60)
        shots.append(shot)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path)
    p.add_argument("--port", type=int, default=9886)
    p.add_argument("--time-scale", type=float, default=0.5)
    p.add_argument("--warmup", type=float, default=30.0)
    p.add_argument("--at", default="12")
    p.add_argument("--click", action="append", default=[], metavar="X,Y@SECONDS",
                   help="press at screen X,Y before the screenshot at SECONDS (which --at lists), e.g. on a tab")
    args = p.parse_args(argv)
    clicks = {}
    for c in args.click:
        xy, _, when = c.partition("@")
        x, y = (int(v) for v in xy.split(","))
        clicks[float(when)] = (x, y)
    missing = missing_tools()
    if missing:
        print(f"live_screenshot: missing {', '.join(missing)}", file=sys.stderr)
        return 2
    for shot in shoot(args.out, args.port, args.time_scale, args.warmup, [float(x) for x in args.at.split(",")], clicks):
        print(shot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
