"""The SITL verification figures of docs/verification.md, measured: campaigns of `plan-and-fly verify` on the built-in plan.

    python scripts/verify_campaigns.py [--which speed,calm,table,auto] [--runs-table 10] [--instance 20]
                                       [--out runs/verify-figures]

- speed: 20 flights, wind 5 m/s with 2 m/s turbulence, --gps standard, 2 at once, --speedup 5: the
  wall time and how many completed (target: at most 8 minutes, 20 of 20).
- calm: 6 flights (2 at once) in calm air with --gps none: truth against estimate (target: within 0.1 m).
- table: --vehicle solo, calm/none, 5 m/s/rtk, 5 m/s/standard, --runs-table flights each: the
  fraction that entered a safe range with its Clopper-Pearson interval, p95 and max truth cross-track.
- auto: the same three with `--flight-allowance auto` (--runs-table flights a round): the allowance
  it chose, round by round.

Every campaign flies the same plan (planned once: built-in scenario, seed 1) and is seeded (--seed 1),
so the whole script can be run again for the same disturbances. It prints each campaign's figures and
the markdown table; the campaign directories stay under --out. Needs an ArduCopter SITL binary
($ARDUCOPTER_SITL or --sitl-binary). A run that a safety check refused before take-off is counted as
"refused", apart from failures (it is the gate working, not the machinery failing).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def plan_and_fly(*argv: str) -> int:
    return subprocess.call([sys.executable, "-m", "mission.cli", *argv], cwd=ROOT)


TABLE = (("calm / none", ["--gps", "none"]),
         ("5 m/s / rtk", ["--wind", "5", "--turbulence", "2", "--gps", "rtk"]),
         ("5 m/s / standard", ["--wind", "5", "--turbulence", "2", "--gps", "standard"]))
INSTANCE = "20"  # default SITL instances 20, 21: clear of the tests' 0-13 on a shared machine (--instance)


def campaign(out: Path, plan: Path, runs: int, jobs: int, extra: list[str], instance: str = INSTANCE) -> dict:
    t0 = time.monotonic()
    code = plan_and_fly("verify", "--plan", str(plan), "--runs", str(runs), "--jobs", str(jobs), "--seed", "1",
                        "--speedup", "5", "--instance", instance, "--out", str(out), *extra)
    doc = json.loads((out / "campaign.json").read_text())
    doc["script_wall_s"] = time.monotonic() - t0
    doc["exit_code"] = code
    return doc


def describe(name: str, doc: dict) -> str:
    s = doc["summary"]
    d = s["distributions"]
    ci = s["entered_ci95"]
    nav = d["navigation_error_p95"]
    refused = [r for r in doc["runs"] if r["status"] == "refused"]
    parts = [f"{name}: {s['completed']}/{s['runs']} completed, {s['failed']} failed, "
             f"{s.get('refused', 0)} refused before take-off (safety check), wall {doc['wall_s']:.0f} s "
             f"({doc['wall_s'] / 60:.1f} min)",
             f"entered a safe range {s['entered']}/{s['analysed']}" + ("" if ci is None else f", 95% CI [{ci[0]:.2f}, {ci[1]:.2f}]")]
    if d["cross_track_p95"]:
        parts.append(f"truth cross-track p95 median {d['cross_track_p95']['median']:.2f} m (max over runs "
                     f"{d['cross_track_p95']['max']:.2f}), max {d['cross_track_max']['max']:.2f} m")
    if nav:
        parts.append(f"navigation error (estimate - truth) horizontal p95 median {nav['median']:.3f} m, "
                     f"max over runs {d['navigation_error_max']['max']:.3f} m")
    if d["min_clearance"]:
        parts.append(f"min clearance min {d['min_clearance']['min']:.2f} m, median {d['min_clearance']['median']:.2f} m")
    parts += [f"run {r['index']:03d} refused: {r['error']}" for r in refused]
    return "; ".join(parts)


def table_row(label: str, doc: dict) -> str:
    s = doc["summary"]
    d = s["distributions"]
    ci = s["entered_ci95"]
    frac = "n/a" if s["entered_fraction"] is None else f"{s['entered']}/{s['analysed']} ({100 * s['entered_fraction']:.0f}%)"
    ci_txt = "n/a" if ci is None else f"[{ci[0]:.2f}, {ci[1]:.2f}]"
    p95 = d["cross_track_p95"]
    mx = d["cross_track_max"]
    nav = d["navigation_error_p95"]
    p95_txt = "n/a" if not p95 else f"{p95['median']:.2f} ({p95['max']:.2f})"
    max_txt = "n/a" if not mx else f"{mx['max']:.2f}"
    nav_txt = "n/a" if not nav else f"{nav['median']:.2f}"
    clear_txt = "n/a" if not d["min_clearance"] else f"{d['min_clearance']['min']:.2f}"
    return f"| {label} | {s['completed']}/{s['runs']} | {frac} | {ci_txt} | {p95_txt} | {max_txt} | {nav_txt} | {clear_txt} |"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--which", default="speed,calm,table,auto")
    p.add_argument("--runs-table", type=int, default=10)
    p.add_argument("--out", default="runs/verify-figures")
    p.add_argument("--instance", default=INSTANCE, help="first SITL instance (two are used); default %(default)s")
    args = p.parse_args()
    if not os.environ.get("ARDUCOPTER_SITL"):
        print("note: $ARDUCOPTER_SITL is not set; plan-and-fly looks on PATH and in its cache", file=sys.stderr)
    out = Path(args.out).absolute()
    plan = out / "plan" / "plan.json"
    if not plan.exists():
        assert plan_and_fly("--plan-only", "--seed", "1", "--out", str(plan.parent), "--no-progress") == 0
    which = set(args.which.split(","))
    lines = []
    if "speed" in which:
        doc = campaign(out / "speed", plan, 20, 2, ["--wind", "5", "--turbulence", "2", "--gps", "standard", "--no-progress"], args.instance)
        lines.append(describe("speed (20 flights, wind 5 m/s + turbulence 2 m/s, gps standard, 2 at once, speedup 5)", doc))
    if "calm" in which:
        doc = campaign(out / "calm", plan, 6, 2, ["--gps", "none", "--no-progress"], args.instance)
        lines.append(describe("calm air, gps none (6 flights, 2 at once)", doc))
    rows = []
    if "table" in which:
        for label, extra in TABLE:
            doc = campaign(out / ("solo-" + label.replace(" / ", "-").replace(" ", "").replace("/", "")), plan,
                           args.runs_table, 2, ["--vehicle", "solo", "--no-progress", *extra], args.instance)
            lines.append(describe(f"solo, {label}", doc))
            rows.append(table_row(label, doc))
    if "auto" in which:
        for label, extra in TABLE:
            name = "auto-" + label.replace(" / ", "-").replace(" ", "").replace("/", "")
            plan_and_fly("verify", "--flight-allowance", "auto", "--runs", str(args.runs_table), "--jobs", "2", "--seed", "1",
                         "--speedup", "5", "--instance", args.instance, "--out", str(out / name), "--vehicle", "solo",
                         "--no-progress", *extra)
            auto = json.loads((out / name / "auto-allowance.json").read_text())
            steps = ", ".join(f"{r['allowance_m']:.2f} m: {r.get('entered', 'n/a')}/{r.get('analysed', 'n/a')} entered"
                              for r in auto["rounds"])
            chosen = auto["chosen_allowance_m"]
            lines.append(f"auto allowance, solo, {label}: {'chose ' + format(chosen, '.2f') + ' m' if chosen is not None else 'none kept every run out'}"
                         f" ({steps})")
    print("\n".join(lines))
    if rows:
        print("\n| wind / GPS (--vehicle solo) | completed | entered a safe range | 95% CI (Clopper-Pearson) | "
              "truth cross-track p95, median (max) m | truth cross-track max m | nav error p95 median m | min clearance m |")
        print("|---|---|---|---|---|---|---|---|")
        print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
