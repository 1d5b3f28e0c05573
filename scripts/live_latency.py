"""Vehicle message to viewer: how long a GLOBAL_POSITION_INT takes to reach a rerun viewer with ``--live``.

    python scripts/live_latency.py [--port 9885] [--time-scale 1] [--poll 0.02] [--flights 1]

A flight of the CLI (``plan-and-fly --connect ... --live URL``) against the loopback test vehicle
(tests/fakevehicle.py, its clock at --time-scale times the wall; 1 = real time), streaming to rerun's
own ``rerun --port P --save FILE`` (tests/rerun_sink.py). Each GLOBAL_POSITION_INT's send time is
taken where the vehicle hands it to its socket; its arrival is the first read of the sink's file
(every --poll seconds) that holds its sample (by flight_time, which run.json's t0_boot_ms ties to the
vehicle's time_boot_ms). The figure is an upper bound: it includes the sink's own write to disk and
up to one poll (plus the read) of waiting. Prints the median, p95 and max over the flight's samples.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))  # the loopback vehicle and the sink the tests use

from fakevehicle import FakeVehicle  # noqa: E402
from mission_plans import AROUND, HOME, write_plan  # noqa: E402
from rerun_sink import flight_times, rerun_sink, url  # noqa: E402

from mission.cli import main as cli  # noqa: E402


class SendTimes:
    """time_boot_ms -> monotonic time the vehicle sent that GLOBAL_POSITION_INT."""

    def __init__(self, vehicle: FakeVehicle):
        self.at: dict[int, float] = {}
        send = vehicle.send

        def timed(msg, delay: float = 0.0, mav=None):
            if msg.get_type() == "GLOBAL_POSITION_INT":
                self.at.setdefault(int(msg.time_boot_ms), time.monotonic() + delay)
            send(msg, delay, mav)

        vehicle.send = timed


class Arrivals(threading.Thread):
    """Reads the sink's file every ``poll`` seconds: flight_time (ms) -> when it was first there."""

    def __init__(self, path: Path, poll: float):
        super().__init__(daemon=True)
        self.path, self.poll, self.seen, self.reads = path, poll, {}, []
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            t = time.monotonic()
            times = flight_times(self.path)
            done = time.monotonic()
            self.reads.append(done - t)
            for ms in np.round(times * 1000).astype(int):
                self.seen.setdefault(int(ms), done)
            time.sleep(max(0.0, self.poll - (done - t)))


def one_flight(work: Path, port: int, time_scale: float, poll: float) -> dict:
    sink_file = work / "sink.rrd"
    plan = write_plan(work / "in", AROUND)
    with rerun_sink(port, sink_file):
        vehicle = FakeVehicle(home=HOME, time_scale=time_scale).start()
        sent = SendTimes(vehicle)
        arrivals = Arrivals(sink_file, poll)
        arrivals.start()
        try:
            code = cli(["--connect", vehicle.url, "--plan", str(plan), "--out", str(work / "run"), "--no-progress", "--yes",
                        "--live", url(port)])
        finally:
            time.sleep(0.5)
            arrivals.stop.set()
            arrivals.join()
            vehicle.stop()
    run = json.loads((work / "run" / "run.json").read_text())
    t0 = run["flight"]["t0_boot_ms"]
    end = t0 + 1000 * run["flight"]["vehicle_s"]  # the flight's samples: from the mission start to flown.csv's last
    lat = [arrivals.seen[ms - t0] - sent.at[ms] for ms in sorted(sent.at)
           if t0 < ms <= end and ms - t0 in arrivals.seen]
    return {"exit": code, "latency_s": np.array(lat), "samples": run["flight"]["samples"], "live": run["live"],
            "read_s": float(np.median(arrivals.reads)) if arrivals.reads else None}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, default=9885, help="the sink's port (9870-9899)")
    p.add_argument("--time-scale", type=float, default=1.0, help="the vehicle's clock against the wall (1: real time)")
    p.add_argument("--poll", type=float, default=0.02, help="seconds between reads of the sink's file")
    p.add_argument("--flights", type=int, default=1)
    args = p.parse_args(argv)
    all_lat = []
    for i in range(args.flights):
        with tempfile.TemporaryDirectory(prefix="live-latency-") as d:
            r = one_flight(Path(d), args.port, args.time_scale, args.poll)
        lat = r["latency_s"]
        all_lat.append(lat)
        print(f"flight {i + 1}: exit {r['exit']}, {r['samples']} samples in flown.csv, {len(lat)} timed at the viewer; "
              f"latency median {np.median(lat):.3f} s, p95 {np.percentile(lat, 95):.3f} s, max {lat.max():.3f} s; "
              f"stream {r['live']}; one read of the sink's file {r['read_s']:.3f} s (median)")
    lat = np.concatenate(all_lat)
    print(f"vehicle message to viewer over {len(lat)} samples: median {np.median(lat):.3f} s, p95 {np.percentile(lat, 95):.3f} s, "
          f"max {lat.max():.3f} s (poll {args.poll:g} s; time scale {args.time_scale:g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
