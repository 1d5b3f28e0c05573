"""How fast a campaign can fly on this machine and still fly the same flights: the same campaign (same plan,
seeds and disturbance) at several speed-ups, side by side, each compared run by run with the first.

    python scripts/campaign_speed.py --sitl-binary PATH [--speedups 5,20,40] [--runs 20] [--jobs 2]
                                     [--out runs/speed] [-- any other verify option]

Prints, per speed-up: the wall time, whether the telemetry was faithful (campaign.json 'telemetry'), and the
largest per-run difference from the first speed-up's campaign in cross-track p95 and minimum clearance, and
whether the same runs entered a safe range. A speed-up is usable where it is faithful and its differences are
within the replay's precision (0.02 m; docs/verification.md). A speed-up listed twice (--speedups 5,5,20,20) is
the replay itself: its second campaign is also compared with its first.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

DEFAULT_DISTURBANCE = ["--seed", "1", "--wind", "5", "--turbulence", "2", "--gps", "standard"]


def campaign(binary: str, speedup: float, out: Path, runs: int, jobs: int, instance: int, extra: list[str]) -> tuple[dict, float]:
    argv = [sys.executable, "-m", "mission.cli", "verify", "--sitl-binary", binary, "--speedup", repr(speedup), "--runs", str(runs),
            "--jobs", str(jobs), "--instance", str(instance), "--out", str(out), "--no-progress", *(extra or DEFAULT_DISTURBANCE)]
    t0 = time.monotonic()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    return json.loads((out / "campaign.json").read_text()), time.monotonic() - t0


def differences(a: dict, b: dict) -> tuple[float | None, float | None, bool]:
    p95 = clear = 0.0
    same_entries = True
    for x, y in zip(a["runs"], b["runs"]):
        if not (x["analysed"] and y["analysed"]):
            return None, None, False
        p95 = max(p95, abs(x["cross_track"]["p95"] - y["cross_track"]["p95"]))
        clear = max(clear, abs(x["min_clearance"] - y["min_clearance"]))
        same_entries &= x["entered_safe_range"] == y["entered_safe_range"]
    return p95, clear, same_entries


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sitl-binary", required=True)
    ap.add_argument("--speedups", default="5,20,40")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--instance", type=int, default=40)
    ap.add_argument("--out", default="runs/campaign-speed")
    ap.add_argument("extra", nargs="*", help="other verify options, after --")
    args = ap.parse_args()
    first, firsts = None, {}
    for i, speedup in enumerate(float(s) for s in args.speedups.split(",")):
        doc, wall = campaign(args.sitl_binary, speedup, Path(args.out) / f"{i:02d}-speedup-{speedup:g}", args.runs, args.jobs,
                             args.instance, args.extra)
        s, tel = doc["summary"], doc.get("telemetry") or {}
        line = (f"--speedup {speedup:g}: {s['completed']}/{s['runs']} completed, entered {s['entered']}/{s['analysed']}, "
                f"{wall:.0f} s wall; telemetry {'faithful' if tel.get('faithful') else 'NOT faithful'} "
                f"(at least {tel.get('rate_hz_min', float('nan')):.1f} Hz, longest interval {tel.get('longest_gap_s_max', float('nan')):.2f} s)")
        against = [(f"--speedup {first[0]:g}", first[1])] if first is not None else []
        if speedup in firsts:
            against.append((f"the first at {speedup:g} (replay)", firsts[speedup]))
        for name, other in against:
            p95, clear, same = differences(other, doc)
            line += (f"; against {name}: " + ("some run not analysed" if p95 is None else
                     f"p95 within {p95:.3f} m, min clearance within {clear:.3f} m, "
                     f"{'the same runs entered' if same else 'OTHER runs entered'}"))
        first = first or (speedup, doc)
        firsts.setdefault(speedup, doc)
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
