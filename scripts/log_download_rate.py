"""How fast plan-and-fly takes a DataFlash log in, over each backend: the downloader's own ceiling.

    python scripts/log_download_rate.py [--mb 2] [--runs 3]

The loopback test vehicle (tests/logvehicle.py) serves a log of --mb megabytes as fast as its socket
takes it (no link bandwidth of its own), once over TCP with MAVLink 2 (the MAVSDK backend, mavlink_direct)
and once over UDP with MAVLink 1 (the pymavlink backend, as the Solo's link). The rate is what our side
can receive, decode and write: a real link (a Solo's WiFi, a telemetry radio) is usually slower, and
then it sets the rate. Prints the median over --runs downloads per backend.
"""
from __future__ import annotations

import argparse
import asyncio
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from logvehicle import LogVehicle  # noqa: E402
from mission_plans import HOME  # noqa: E402
from sitl_support import free_udp_port  # noqa: E402

from mission.vehicle.connect import open_link  # noqa: E402
from mission.vehicle.logdownload import download_log, list_logs  # noqa: E402


async def one(url: str, dest: Path, mavlink: str) -> tuple[float, int]:
    link = await open_link(url, 30.0, mavlink=mavlink, say=lambda s: None)
    try:
        entry = (await list_logs(link))[-1]
        t = time.monotonic()
        await download_log(link, entry, dest, say=lambda s: None)
        return time.monotonic() - t, entry["size"]
    finally:
        await link.close()


def measure(kind: str, data: bytes, runs: int, chunks_per_s: float) -> list[float]:
    rates = []
    for _ in range(runs):
        port = free_udp_port()
        kw = {"udp_to": ("127.0.0.1", port), "mavlink1": True} if kind == "udp-mavlink1" else {}
        with LogVehicle(home=HOME, time_scale=1.0, logs={1: data}, log_rate=chunks_per_s, **kw) as v, \
                tempfile.TemporaryDirectory() as d:
            url = f"udpin://0.0.0.0:{port}" if kind == "udp-mavlink1" else v.url
            seconds, size = asyncio.run(one(url, Path(d), "1" if kind == "udp-mavlink1" else "auto"))
            assert (Path(d) / "log1.BIN").read_bytes() == data
        rates.append(size / seconds / 1000)
    return rates


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mb", type=float, default=2.0)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--chunks-per-s", type=float, default=1e9,
                   help="the test vehicle's pace of LOG_DATA (default: no pace; ArduPilot paces by its link's rate)")
    args = p.parse_args(argv)
    data = random.Random(1).randbytes(int(args.mb * 1e6))
    for kind in ("tcp-mavlink2", "udp-mavlink1"):
        rates = measure(kind, data, args.runs, args.chunks_per_s)
        print(f"{kind}: {args.mb:g} MB log, served at {args.chunks_per_s:g} chunks/s, median {statistics.median(rates):.0f} kB/s over {args.runs} downloads "
              f"({', '.join(f'{r:.0f}' for r in rates)} kB/s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
