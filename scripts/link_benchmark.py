"""A Solo at range, measured: the built-in plan flown through a lossy, latent link at several losses, side by side.

    python scripts/link_benchmark.py --sitl-binary B [--losses 0,0.1,0.3,0.5] [--delay 0.1] [--rate 150000] [--runs 1]
    python scripts/link_benchmark.py                  # no SITL: the loopback test vehicle (a protocol double)

Each run is one `plan-and-fly --udp` flight, in process, through sitl.linkloss.LossyRelay: SITL (SERIAL0
MAVLink 1 behind the SoloLink stand-in, tests/sololink.py) at speed-up --speedup, or the loopback test
vehicle serving a 1 MB log. Each way: Gilbert-Elliott burst loss (mean burst 3 frames), --delay seconds
+- 20 % of vehicle time, and the link's rate (--rate bytes per vehicle second, vehicle to ground). The
losses are flown in turn within each repetition (side by side on one machine), and the table gives the
medians over --runs: the mission upload and verification, the DataFlash log's throughput (the whole log,
--log-budget 600 so that it completes), the whole run's wall time, each against the clean link's (loss 0).
Every channel is seeded (--seed); the same seed drops the same frames.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def one_flight(args, loss: float, seed: int, work: Path) -> dict:
    from mission.cli import main
    from sitl.linkloss import Channel, LossyRelay
    from sitl_support import free_udp_port

    down = Channel(loss=loss, burst=3, delay=args.delay, jitter=0.2 * args.delay, seed=seed, rate=args.rate)
    up = Channel(loss=loss, burst=3, delay=args.delay, jitter=0.2 * args.delay, seed=seed + 1)
    port, out = free_udp_port(), work / "run"
    argv = ["--udp", f"127.0.0.1:{port}", "--plan", str(args.plan), "--out", str(out), "--no-progress", "--yes",
            "--log-budget", "600", "--no-viewer"]
    quiet = io.StringIO()
    if args.sitl_binary:
        from mstlbo.scenario import load_scenario
        from sololink import solo_stand_in

        with solo_stand_in(args.sitl_binary, work / "solo", args.instance, load_scenario(None).start_geo, dest_port=port,
                           speedup=args.speedup, down=down, up=up) as relay, \
                contextlib.redirect_stdout(quiet), contextlib.redirect_stderr(quiet):
            code = main(argv)
            stats = relay.stats()
    else:
        import random

        from logvehicle import LogVehicle
        from mission_plans import HOME

        with LossyRelay(port, down, up, udp=True, time_scale=args.speedup, mavlink1_only=True) as relay, \
                LogVehicle(home=HOME, time_scale=args.speedup, udp_to=("127.0.0.1", relay.vehicle_port), mavlink1=True,
                           logs={1: random.Random(1).randbytes(1_000_000)}, log_rate=5000.0), \
                contextlib.redirect_stdout(quiet), contextlib.redirect_stderr(quiet):
            code = main(argv)
            stats = relay.stats()
    run = json.loads((out / "run.json").read_text())
    log = run.get("log_download") or {}
    return {"loss": loss, "code": code, "status": run.get("status"), "error": run.get("error"),
            "upload_s": (run.get("phases") or {}).get("upload_verify"), "log_kB_s": log.get("rate_kB_s") if log.get("complete") else None,
            "log_complete": bool(log.get("complete")), "wall_s": run.get("wall_s"),
            "passed": (run.get("analysis") or {}).get("passed"), "seen_loss": (run.get("link_health") or {}).get("downlink_loss"),
            "lost_down": stats["vehicle_to_gcs"]["lost"], "lost_up": stats["gcs_to_vehicle"]["lost"]}


def plan_file(work: Path) -> Path:
    from mission_plans import AROUND, write_plan

    if args_global.sitl_binary:
        import subprocess

        out = work / "plan"
        subprocess.run([sys.executable, "-m", "mission.cli", "--plan-only", "--max-fes", "20000", "--out", str(out),
                        "--no-progress"], check=True, capture_output=True, timeout=300)
        return out / "plan.json"
    return write_plan(work / "plan", AROUND)


def med(rows, key):
    vals = [r[key] for r in rows if r[key] is not None]
    return statistics.median(vals) if vals else None


def main(argv=None) -> int:
    global args_global
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sitl-binary", help="ArduCopter SITL (else the loopback test vehicle)")
    p.add_argument("--losses", default="0,0.1,0.3,0.5", help="loss each way, comma-separated (default 0,0.1,0.3,0.5)")
    p.add_argument("--delay", type=float, default=0.1, help="one-way delay, vehicle seconds (default 0.1)")
    p.add_argument("--rate", type=float, default=150_000.0, help="the link's rate vehicle to ground, bytes per vehicle second")
    p.add_argument("--speedup", type=float, default=5.0)
    p.add_argument("--runs", type=int, default=1)
    p.add_argument("--seed", type=int, default=11)
    p.add_argument("--instance", type=int, default=14, help="SITL instance (TCP 5760+10*I; default 14)")
    args = args_global = p.parse_args(argv)
    losses = [float(x) for x in args.losses.split(",")]
    rows: dict[float, list[dict]] = {loss: [] for loss in losses}
    with tempfile.TemporaryDirectory(prefix="link-bench-") as d:
        args.plan = plan_file(Path(d))
        for rep in range(args.runs):
            for loss in losses:
                work = Path(d) / f"r{rep}-{loss}"
                work.mkdir()
                r = one_flight(args, loss, args.seed + 10 * rep, work)
                rows[loss].append(r)
                print(f"run {rep + 1}/{args.runs}, loss {loss:.0%}: exit {r['code']} ({r['status']}), upload {r['upload_s']} s, "
                      f"log {r['log_kB_s']} kB/s, wall {r['wall_s']} s, analysis passed {r['passed']}"
                      + (f"; {r['error']}" if r["error"] else ""), flush=True)
    vehicle = f"SITL {args.sitl_binary}" if args.sitl_binary else "the loopback test vehicle (1 MB log)"
    print(f"\n{vehicle}, speed-up {args.speedup:g}, delay {args.delay * 1000:.0f} ms +- 20 % each way (vehicle time), "
          f"link rate {args.rate / 1000:.0f} kB/s, bursts of 3 frames; medians over {args.runs} run(s)")
    print("| loss each way | flown and passed | upload+verify s | log kB/s | log vs clean | run wall s | wall vs clean |")
    print("|---|---|---|---|---|---|---|")
    clean = rows.get(0.0) or rows[losses[0]]
    c_log, c_wall = med(clean, "log_kB_s"), med(clean, "wall_s")
    for loss in losses:
        rs = rows[loss]
        ok = sum(1 for r in rs if r["code"] == 0 and r["passed"])
        lg, wall = med(rs, "log_kB_s"), med(rs, "wall_s")
        refused = [r for r in rs if r["status"] == "refused"]
        print(f"| {loss:.0%} | {ok}/{len(rs)}" + (f" ({len(refused)} refused before take-off)" if refused else "")
              + f" | {med(rs, 'upload_s')} | {lg} | {'' if not (lg and c_log) else f'{lg / c_log:.2f}'} | {wall} | "
              f"{'' if not (wall and c_wall) else f'{wall / c_wall:.2f}'} |")
    return 0


args_global = None

if __name__ == "__main__":
    sys.exit(main())
