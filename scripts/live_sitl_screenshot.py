"""Screenshots of the live viewer while a real flight flies: ``plan-and-fly ARGS --live URL`` streaming to the rerun
viewer under a virtual X server (as scripts/live_screenshot.py does for the loopback test vehicle).

    python scripts/live_sitl_screenshot.py OUT.png --at 60,120 -- --sitl --sitl-binary B --speedup 5 \\
        --scenario DIR/mast-in-a-forest/scenario.json --yes --no-progress --out RUN

The viewer (rerun-sdk's, ``rerun --port P``, P claimed from 9870-9899 through sitl.slots) gets --warmup seconds to
draw its first frame; then the command runs, with ``--instance I`` added for ``--sitl`` where ARGS name none (I
claimed through sitl.slots from 1-63: instance 0 is left to whoever flies by hand), and the whole screen is
grabbed --at seconds after the command printed "mission started" (comma-separated: OUT's stem gets -<seconds>s).
--nice N runs the command (and so SITL) at that niceness and leaves the viewer at the script's own: on a loaded
2-core machine a niced software-rendered viewer took in nothing for minutes (its latency grew with the wall clock).
--size sets the screen (smaller draws faster in software). --scroll X,Y,N turns the mouse wheel N clicks towards
the view at X,Y (zooming a 3D view in: N > 0) 5 s before the first screenshot, as a person at the viewer would.
Needs Xvfb, ImageMagick's ``import``, xdotool and a Vulkan driver (Debian: ``apt-get install xvfb imagemagick
mesa-vulkan-drivers xdotool``). Prints the screenshots written and the command's exit status.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from screenshots import live_viewer, missing_tools  # noqa: E402

from sitl.slots import claim_instances, claim_port  # noqa: E402

STARTED = "mission started:"  # the line the command prints as the vehicle takes off (mission.vehicle.fly), not "before the mission started"


def shoot(out: Path, args: list[str], at: list[float], warmup: float, size: str = "1920x1080",
          nice: int = 0, scroll: tuple | None = None) -> tuple[list[Path], int]:
    port_claim = claim_port(range(9870, 9900))
    assert port_claim is not None, "no port free in 9870-9899"
    port = port_claim.values[0]
    instance_claim = None
    if "--sitl" in args and "--instance" not in args:
        instance_claim = claim_instances(1, range(1, 64))
        assert instance_claim is not None, "no SITL instance free"
        args = [*args, "--instance", str(instance_claim.values[0])]
    cli = None
    shots: list[Path] = []
    try:
        with live_viewer(out, port, size) as display:
            try:
                time.sleep(warmup)  # software Vulkan: the first frame takes 10-30 s
                command = [*(["nice", "-n", str(nice)] if nice else []), sys.executable, "-m", "mission.cli", *args,
                           "--live", f"rerun+http://127.0.0.1:{port}/proxy"]
                print(" ".join(command), flush=True)
                cli_env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
                cli = subprocess.Popen(command, cwd=ROOT, env=cli_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                       text=True)
                started = threading.Event()
                grabs = threading.Thread(target=_grab, args=(started, display, out, at, shots, scroll), daemon=True)
                grabs.start()
                with open(out.parent / f"{out.stem}-cli.log", "w") as cli_log:
                    for line in cli.stdout:
                        cli_log.write(line)
                        cli_log.flush()
                        if STARTED in line:
                            started.set()
                code = cli.wait()
                grabs.join(5)
            finally:
                if cli is not None and cli.poll() is None:
                    cli.terminate()
                    cli.wait(30)
    finally:
        port_claim.release()
        if instance_claim is not None:
            instance_claim.release()
    return shots, code


def _grab(started: threading.Event, display: str, out: Path, at: list[float], shots: list, scroll=None) -> None:
    if not started.wait(600):
        return
    t0 = time.monotonic()
    env = {**os.environ, "DISPLAY": display}
    if scroll is not None:
        x, y, n = scroll
        time.sleep(max(0.0, t0 + min(at) - 5.0 - time.monotonic()))
        subprocess.run(["xdotool", "mousemove", str(x), str(y)], env=env, timeout=10, check=False)
        for _ in range(abs(n)):
            subprocess.run(["xdotool", "click", "4" if n > 0 else "5"], env=env, timeout=10, check=False)
            time.sleep(0.2)
    for delay in sorted(at):
        time.sleep(max(0.0, t0 + delay - time.monotonic()))
        subprocess.run(["xdotool", "mousemove", "0", "0"], env=env, timeout=10, check=False)  # no hover tooltip
        shot = out if len(at) == 1 else out.with_name(f"{out.stem}-{delay:g}s{out.suffix}")
        subprocess.run(["import", "-display", display, "-window", "root", str(shot)], check=True, timeout=60)
        shots.append(shot)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    cut = argv.index("--") if "--" in argv else len(argv)
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path)
    p.add_argument("--at", default="60")
    p.add_argument("--warmup", type=float, default=30.0)
    p.add_argument("--size", default="1920x1080")
    p.add_argument("--nice", type=int, default=0)
    p.add_argument("--scroll", default=None, metavar="X,Y,N")
    args = p.parse_args(argv[:cut])
    missing = missing_tools()
    if missing:
        print(f"live_sitl_screenshot: missing {', '.join(missing)}", file=sys.stderr)
        return 2
    scroll = tuple(int(v) for v in args.scroll.split(",")) if args.scroll else None
    shots, code = shoot(args.out, argv[cut + 1:], [float(x) for x in args.at.split(",")], args.warmup, args.size,
                        args.nice, scroll)
    for shot in shots:
        print(shot)
    print(f"plan-and-fly exited {code}")
    return code


if __name__ == "__main__":
    sys.exit(main())
