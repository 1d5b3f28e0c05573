"""Check that a campaign's per-run numbers equal `plan-and-fly analyze` of each run directory.

    python scripts/check_campaign_analyze.py CAMPAIGN_DIR [CAMPAIGN_DIR ...]

For every analysed run in CAMPAIGN_DIR/campaign.json, the run directory is copied (without its
dataflash log, recording and SITL folder) to a temporary directory, `plan-and-fly analyze COPY --json`
is run there as a separate process, and the figures the campaign copied (cross_track mean/rms/p95/max,
min_clearance, min_safe_range_margin, entered_safe_range, flight_time_s, measured_on and the horizontal
and vertical navigation error) are compared with what analyze printed, exactly. The copy keeps the
campaign's own report.json untouched. Prints one line per run and a total; exit 1 on any difference.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SKIP = {"sitl"}
SKIP_SUFFIXES = {".BIN", ".bin", ".rrd", ".tlog"}


def figures(entry_or_report: dict, from_report: bool) -> dict:
    r = entry_or_report
    nav = r.get("navigation_error")
    out = {"cross_track": {k: r["cross_track"][k] for k in ("mean", "rms", "p95", "max")},
           "min_clearance": r["min_clearance"], "min_safe_range_margin": r["min_safe_range_margin"],
           "entered_safe_range": r["entered_safe_range"], "flight_time_s": r["flight_time_s"],
           "measured_on": r.get("measured_on", "estimate") if from_report else r["measured_on"],
           "navigation_error": None if nav is None else {"horizontal": nav["horizontal"], "vertical": nav["vertical"]}}
    return out


def analyze_copy(run_dir: Path, tmp: Path) -> dict:
    copy = tmp / run_dir.name
    copy.mkdir()
    for f in run_dir.iterdir():
        if f.is_file() and f.suffix not in SKIP_SUFFIXES and f.name not in SKIP:
            shutil.copy2(f, copy / f.name)
    r = subprocess.run([sys.executable, "-m", "mission.cli", "analyze", str(copy), "--json"], cwd=ROOT,
                       capture_output=True, text=True)
    if r.returncode not in (0, 1):
        raise RuntimeError(f"{run_dir}: analyze exited {r.returncode}: {r.stderr.strip()}")
    return json.loads(r.stdout)


def diff(a, b, path="") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += diff(a.get(k), b.get(k), f"{path}.{k}" if path else k)
        return out
    return [] if a == b else [f"{path}: campaign {a!r}, analyze {b!r}"]


def check(campaign_dir: Path) -> tuple[int, int]:
    doc = json.loads((campaign_dir / "campaign.json").read_text(encoding="utf-8"))
    same = differ = 0
    with tempfile.TemporaryDirectory(prefix="campaign-analyze-") as tmp:
        for entry in doc["runs"]:
            if not entry.get("analysed"):
                print(f"{campaign_dir.name} run {entry['index']:03d}: not analysed ({entry['status']}), nothing to compare")
                continue
            rep = analyze_copy(Path(entry["run_dir"]), Path(tmp))
            d = diff(figures(entry, False), figures(rep, True))
            if d:
                differ += 1
                print(f"{campaign_dir.name} run {entry['index']:03d}: DIFFERS: " + "; ".join(d))
            else:
                same += 1
                ct = entry["cross_track"]
                print(f"{campaign_dir.name} run {entry['index']:03d}: equal (cross-track p95 {ct['p95']:.4f} m, "
                      f"max {ct['max']:.4f} m, min clearance {entry['min_clearance']:.4f} m, "
                      f"entered {entry['entered_safe_range']})")
    return same, differ


def main() -> int:
    if len(sys.argv) < 2 or sys.argv[1] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if len(sys.argv) >= 2 else 2
    same = differ = 0
    for d in sys.argv[1:]:
        s, f = check(Path(d))
        same, differ = same + s, differ + f
    print(f"{same} runs equal to plan-and-fly analyze, {differ} differ")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
