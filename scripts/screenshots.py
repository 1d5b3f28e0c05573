"""Open the real rerun viewer on a recording under a virtual X server and write screenshots of what a user sees.

    python scripts/screenshots.py RECORDING.rrd [LAYOUT.rbl] [--out DIR] [--size 1920x1080] [--at 20,40]
                                  [--prefix viewer] [--click X,Y@SECONDS]
    python scripts/screenshots.py --demo docs --out /tmp/demo      # the docs' screenshots, from scratch

Needs Xvfb, ImageMagick's ``import`` and a Vulkan driver (Debian: ``apt-get install xvfb imagemagick
mesa-vulkan-drivers``; ``xdotool`` too for ``--click`` and ``--demo``); the viewer is the one rerun-sdk
ships (mission.analysis.viewer.viewer_executable). It starts ``Xvfb :N -extension Composite`` (without Composite every screenshot is black: the viewer asks
for a transparent window), runs the viewer with ``WGPU_BACKEND=vulkan`` (the GL backend exits with
"Adapter does not support drawing to texture format R32Float"), grabs the whole screen after each of the
``--at`` delays (seconds after the start; software Vulkan takes 10-30 s to show the first frame) into
DIR/PREFIX-<seconds>s.png, and stops the viewer and the X server. Prints the files written; exits 2 with
one line when a tool is missing.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from mission.analysis.viewer import viewer_executable  # noqa: E402


def missing_tools() -> list[str]:
    """What is missing to take screenshots here (empty when everything is)."""
    missing = [t for t in ("Xvfb", "import") if shutil.which(t) is None]
    if viewer_executable() is None:
        missing.append("rerun viewer (rerun-sdk's rerun_cli)")
    if not any(Path(d).glob("*.json") for d in ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d")):
        missing.append("a Vulkan driver (mesa-vulkan-drivers)")
    return missing


def _free_display() -> int:
    for n in range(99, 140):
        if not Path(f"/tmp/.X11-unix/X{n}").exists() and not Path(f"/tmp/.X{n}-lock").exists():
            return n
    raise RuntimeError("no free X display number in :99..:139")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


@contextlib.contextmanager
def live_viewer(out: Path, port: int, size: str):
    """A headless X display (Xvfb, ``size``) with a rerun viewer on it listening on ``port`` for a live stream (its
    log beside ``out``, OUT's stem-viewer.log); yields the display's name, both stopped after. For the screenshots of
    a live flight (scripts/live_screenshot.py, scripts/live_sitl_screenshot.py)."""
    n = _free_display()
    display = f":{n}"
    xvfb = subprocess.Popen(["Xvfb", display, "-screen", "0", f"{size}x24", "-extension", "Composite", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    viewer = log = None
    try:
        while not Path(f"/tmp/.X11-unix/X{n}").exists():
            time.sleep(0.1)
        env = {**os.environ, "DISPLAY": display, "WGPU_BACKEND": "vulkan"}
        env.pop("WAYLAND_DISPLAY", None)
        subprocess.run(["xdotool", "mousemove", "0", "0"], env=env, timeout=10, check=False)
        log = open(out.parent / f"{out.stem}-viewer.log", "w")
        viewer = subprocess.Popen([viewer_executable(), "--port", str(port), "--hide-welcome-screen", "--window-size", size],
                                  env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        yield display
    finally:
        if viewer is not None:
            _stop(viewer)
        if log is not None:
            log.close()
        _stop(xvfb)


def press(env: dict, x: int, y: int) -> None:
    """A slow press at x, y with a nudge while held: at the one or two frames a second of software rendering, a
    quick click falls between frames and egui never sees it; the nudge makes it a drag where one is needed
    (the time panel's scrubber)."""
    for step in (["mousemove", str(x), str(y)], ["mousedown", "1"], ["mousemove", str(x + 3), str(y)], ["mouseup", "1"],
                 ["mousemove", "0", "0"]):
        subprocess.run(["xdotool", *step], env=env, timeout=10, check=True)
        time.sleep(1.5)


def take(rrd: Path | list[Path], out: Path, size: str = "1920x1080", at: list[float] = (25.0,), prefix: str = "viewer",
         clicks: dict[float, tuple[int, int]] | None = None) -> list[Path]:
    """Screenshots of the viewer on `rrd`, one per delay in `at` (seconds since the viewer started); `clicks`
    (delay -> screen x, y; needs xdotool) clicks there just before the screenshot of that delay, e.g. on a tab."""
    clicks = clicks or {}
    files = [str(f) for f in (rrd if isinstance(rrd, (list, tuple)) else [rrd])]
    if clicks and shutil.which("xdotool") is None:
        raise RuntimeError("clicking needs xdotool")
    out.mkdir(parents=True, exist_ok=True)
    n = _free_display()
    display = f":{n}"
    xvfb = subprocess.Popen(["Xvfb", display, "-screen", "0", f"{size}x24", "-extension", "Composite", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    shots: list[Path] = []
    viewer = None
    try:
        deadline = time.monotonic() + 10
        while not Path(f"/tmp/.X11-unix/X{n}").exists():
            if xvfb.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"Xvfb {display} did not start")
            time.sleep(0.1)
        env = {**os.environ, "DISPLAY": display, "WGPU_BACKEND": "vulkan"}
        env.pop("WAYLAND_DISPLAY", None)
        if shutil.which("xdotool"):  # the pointer starts mid-screen, where its hover tooltip would cover a view
            subprocess.run(["xdotool", "mousemove", "0", "0"], env=env, timeout=10, check=False)
        log = open(out / f"{prefix}-viewer.log", "w")
        viewer = subprocess.Popen([viewer_executable(), "--hide-welcome-screen", "--window-size", size, *files],
                                  env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        start = time.monotonic()
        for delay in sorted(at):
            time.sleep(max(0.0, start + delay - time.monotonic()))
            if viewer.poll() is not None:
                raise RuntimeError(f"the viewer exited (code {viewer.returncode}); see {log.name}")
            if delay in clicks:
                press(env, *clicks[delay])
                time.sleep(8.0)  # software rendering: a few seconds to draw what changed
            if shutil.which("xdotool"):  # the pointer out of the way, so that no hover tooltip covers a view
                subprocess.run(["xdotool", "mousemove", "0", "0"], env=env, timeout=10, check=False)
                time.sleep(2.0)
            shot = out / f"{prefix}-{delay:g}s.png"
            subprocess.run(["import", "-display", display, "-window", "root", str(shot)], check=True, timeout=60)
            shots.append(shot)
    finally:
        if viewer is not None:
            _stop(viewer)
        _stop(xvfb)
    return shots


DEMO_SCENARIO_SEED = 4  # mstlbo.world.generate.random_scenario(4): a 240 m box, 16 poles, 10 waypoints (a ~200 m route)
DEMO_CAMPAIGN_GUSTS = (0.0, 2.0, 4.0, 7.0, 9.0)  # m/s, one gust each mid-flight


def demo(docs: Path, work: Path) -> list[Path]:
    """The docs' screenshots (docs/judging.md): a planned run of a random scenario flown by scripts/synthetic_flight.py with
    one gust, the viewer on its recording (opening, and with the time cursor moved to mid-flight), a campaign of
    flights with growing gusts, and report.png; each reduced to a small PNG in `docs`."""
    import json

    from mission.analysis.measure import analyze
    from mission.analysis.recording import write_campaign_recording, write_recording
    from mission.analysis.report import write_reports
    from mstlbo.world.generate import random_scenario_dict

    import synthetic_flight

    work.mkdir(parents=True, exist_ok=True)
    scenario = work / "scenario.json"
    scenario.write_text(json.dumps(random_scenario_dict(DEMO_SCENARIO_SEED), indent=1))
    run = work / "run"
    subprocess.run([sys.executable, "-m", "mission.cli", "--plan-only", "--scenario", str(scenario), "--out", str(run),
                    "--no-progress"], check=True, cwd=Path(__file__).resolve().parents[1], stdout=subprocess.DEVNULL)
    synthetic_flight.write_flown(run, seed=2, gust=1.5)
    a = analyze(run)
    write_reports(run, a)
    rrd = write_recording(run, a)
    flights = []
    for k, gust in enumerate(DEMO_CAMPAIGN_GUSTS):
        d = work / f"flight{k}"
        d.mkdir(exist_ok=True)
        (d / "plan.json").write_bytes((run / "plan.json").read_bytes())
        synthetic_flight.write_flown(d, seed=10 + k, gust=gust)
        flights.append(analyze(d))
    campaign = write_campaign_recording(work / "campaign.rrd", flights, [f"gust{g:g}" for g in DEMO_CAMPAIGN_GUSTS])
    # Software rendering plays back slowly: for a shot in mid-flight, where the vehicle and its trail show, the
    # time cursor is dragged to the middle of the time panel's scrubber (the bar along the bottom of the screen).
    shots = take(rrd, work, at=[45.0], prefix="viewer", clicks={45.0: (1000, 1066)})
    shots += take(campaign, work, at=[45.0], prefix="campaign", clicks={45.0: (1000, 1066)})
    out = []
    for src, name in ((shots[0], "viewer-after.png"), (shots[1], "viewer-campaign.png"), (run / "report.png", "report-after.png")):
        out.append(small_png(src, docs / name))
    return out


def small_png(src: Path, dst: Path, width: int = 1024) -> Path:
    """A copy for the docs: 1024 wide, 48 colours without dithering (40-90 KB instead of 400)."""
    subprocess.run(["convert", str(src), "-resize", f"{width}x", "+dither", "-colors", "48", f"PNG8:{dst}"], check=True)
    return dst


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("rrd", type=Path, nargs="*", help="a recording, and optionally a blueprint (.rbl) to open it with")
    p.add_argument("--demo", type=Path, metavar="DOCS",
                   help="instead: make the docs' demo runs (in --out) and write their screenshots into DOCS")
    p.add_argument("--out", type=Path, default=Path("screenshots"))
    p.add_argument("--size", default="1920x1080", help="screen and window size, WIDTHxHEIGHT")
    p.add_argument("--at", default="25", help="comma-separated delays in seconds after the viewer starts")
    p.add_argument("--prefix", default="viewer")
    p.add_argument("--click", action="append", default=[], metavar="X,Y@SECONDS",
                   help="click at screen X,Y before the screenshot at SECONDS (which --at must list); repeatable")
    args = p.parse_args(argv)
    missing = missing_tools()
    if missing:
        print(f"screenshots: missing {', '.join(missing)}", file=sys.stderr)
        return 2
    if args.demo and shutil.which("xdotool") is None:
        print("screenshots: --demo needs xdotool (to move the time cursor)", file=sys.stderr)
        return 2
    if args.demo:
        for shot in demo(args.demo, args.out):
            print(shot)
        return 0
    if not args.rrd:
        p.error("give a recording (or --demo DOCS)")
    for f in args.rrd:
        if not f.is_file():
            print(f"screenshots: {f}: no such file", file=sys.stderr)
            return 2
    clicks = {}
    for c in args.click:
        xy, _, when = c.partition("@")
        x, y = xy.split(",")
        clicks[float(when)] = (int(x), int(y))
    at = sorted({float(x) for x in args.at.split(",")} | set(clicks))
    for shot in take(args.rrd, args.out, args.size, at, args.prefix, clicks):
        print(shot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
