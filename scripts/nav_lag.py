"""How far the autopilot's estimate runs ahead of (+) or behind (-) the simulator's truth, per flight.

    python scripts/nav_lag.py CAMPAIGN_OR_RUN_DIR [...]

For every run directory (a campaign's run-* or a run directory itself) with truth in flown.csv: the
horizontal navigation error (report.json's max and p95), and, over the samples where the vehicle
moves faster than 1 m/s, the error split into along-track and across-track parts, with the
along-track part fitted as a time shift (least squares: along = speed * dt). Where the run kept its
dataflash log (*.BIN), the same time shift from the log's own AHRS position (POS) against the
simulator's (SIM), both stamped by the vehicle clock: if the two agree, the shift is the estimate's
own, not an artefact of pairing SIM_STATE with GLOBAL_POSITION_INT. docs/sitl.md ("GPS lag") has the
figures this measured.
"""
from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np

MOVING_M_S = 1.0


def time_shift(err_en: np.ndarray, vel_en: np.ndarray) -> tuple[float, float, float, float] | None:
    """(dt s, along-track mean m, along |max| m, across |max| m) over the moving samples."""
    sp = np.hypot(vel_en[:, 0], vel_en[:, 1])
    m = sp > MOVING_M_S
    if m.sum() < 10:
        return None
    u = vel_en[m] / sp[m, None]
    along = (err_en[m] * u).sum(1)
    across = err_en[m, 1] * u[:, 0] - err_en[m, 0] * u[:, 1]
    dt = float(np.sum(along * sp[m]) / np.sum(sp[m] ** 2))
    return dt, float(along.mean()), float(np.abs(along).max()), float(np.abs(across).max())


def from_flown(run: Path):
    rows = [r for r in csv.DictReader(open(run / "flown.csv", encoding="utf-8")) if r.get("true_east")]
    if not rows:
        return None
    a = {k: np.array([float(r[k]) for r in rows]) for k in ("east", "north", "true_east", "true_north", "vn", "ve")}
    err = np.c_[a["east"] - a["true_east"], a["north"] - a["true_north"]]
    return time_shift(err, np.c_[a["ve"], a["vn"]])


def from_dataflash(log: Path):
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(log))
    pos, sim = [], []
    while True:
        msg = m.recv_match(type=["POS", "SIM"])
        if msg is None:
            break
        (pos if msg.get_type() == "POS" else sim).append((msg.TimeUS, msg.Lat, msg.Lng))
    if len(pos) < 10 or len(sim) < 10:
        return None
    pos, sim = np.array(pos, float), np.array(sim, float)
    lat0, lon0, k = sim[0, 1], sim[0, 2], 111319.49  # metres per degree; a 100 m flight needs no more

    def en(a):
        return np.c_[(a[:, 2] - lon0) * k * np.cos(np.radians(lat0)), (a[:, 1] - lat0) * k]

    t, ts = pos[:, 0] / 1e6, sim[:, 0] / 1e6
    inside = (t > ts[0]) & (t < ts[-1])
    t, pe = t[inside], en(pos)[inside]
    se = en(sim)
    truth = np.c_[np.interp(t, ts, se[:, 0]), np.interp(t, ts, se[:, 1])]
    return time_shift(pe - truth, np.gradient(truth, t, axis=0))


def runs(paths):
    for p in map(Path, paths):
        if (p / "flown.csv").exists():
            yield p
        else:
            yield from sorted(d for d in p.glob("run-*") if (d / "flown.csv").exists())


def main() -> int:
    if len(sys.argv) < 2 or sys.argv[1] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if len(sys.argv) >= 2 else 2
    for run in runs(sys.argv[1:]):
        rep = json.loads((run / "report.json").read_text()) if (run / "report.json").exists() else {}
        nav = (rep.get("navigation_error") or {}).get("horizontal") or {}
        line = f"{run}: nav error max {nav.get('max', float('nan')):.3f} m, p95 {nav.get('p95', float('nan')):.3f} m"
        f = from_flown(run)
        if f:
            line += (f"; moving: along-track mean {f[1]:+.3f} m (|max| {f[2]:.3f}), across |max| {f[3]:.3f} m, "
                     f"time shift {1000 * f[0]:+.1f} ms")
        logs = sorted(run.glob("*.BIN"))
        d = from_dataflash(logs[-1]) if logs else None
        if d:
            line += f"; dataflash POS-SIM time shift {1000 * d[0]:+.1f} ms"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
