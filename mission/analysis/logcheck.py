"""Judging a vehicle's own log (:mod:`mission.analysis.logs`) against a plan, and what only a log can say.

- :func:`analyze_log`: plan.json + a .BIN/.tlog -> the same :class:`~mission.analysis.measure.Analysis` as
  for our own flights (measured on the log's estimate), after checking that the log's mission is the plan's;
  report.json gains a ``log`` section: the mission check, the modes along the way, GPS fix quality and
  satellites, estimate versus GPS versus truth.
- :func:`check_run_log`: after one of our SITL flights, the flight's own .BIN against its flown.csv: where
  they disagree (samples the link lost, a record cut short) and the cross-track each gives.

How the mission is compared: the items the plan's waypoints make (:func:`mission.items.build_mission`) with
the speed and end action the log's own mission has (its DO_CHANGE_SPEED and its last item: they are how it
was flown, not where), against the log's items from seq 1 on (seq 0 is the vehicle's home) with
:func:`mission.items.compare`: the same commands and frames, latitude/longitude to 1e-7 deg (to two float32
steps where the log carries float32 degrees: its own precision), altitude to 1 cm.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from mstlbo.world.export import load_plan

from ..items import (DEFAULT_SPEED_M_S, DO_CHANGE_SPEED, END_OF, FRAME_NOT_LOGGED, MOUNTS, NAV_LAND, build_mission, compare,
                     items_from_dicts, land_without_direction, scan_ranges, start_seq)
from .logs import VehicleLog, VehicleLogError, read_vehicle_log
from .measure import MAX_LISTED_INTERVALS, Analysis, Thresholds, measure, stats

FIX_TYPES = {0: "no GPS", 1: "no fix", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTK float", 6: "RTK fixed", 7: "static", 8: "PPP"}
GAP_FACTOR, GAP_MIN_S = 3.0, 0.3  # a flown.csv gap: this many median intervals and at least this long


@dataclass
class LogAnalysis(Analysis):
    """An Analysis of a log, with the log it came from."""

    vehicle_log: VehicleLog | None = None


def analyze_log(plan_path: str | Path, log_path: str | Path, out_dir: str | Path,
                thresholds: Thresholds | None = None) -> LogAnalysis:
    """Measure a log against a plan; writes nothing. Raises ScenarioError / VehicleLogError (one line)."""
    doc, scenario, planned = load_plan(plan_path)
    vlog = read_vehicle_log(log_path, scenario.frame)
    mission = check_mission(vlog, doc)
    # The layout of the mission the log holds (with the start item, or an older one's without): its seqs say
    # where the start was done with, as run.json's items do for a flight of ours.
    layout = {"mission_items": [i.to_dict() for i in vlog.mission]} if mission.get("checked") else {}
    a = measure(Path(out_dir), doc, scenario, planned, vlog.flight, layout, thresholds)
    r = a.report
    r["plan"], r["flown"] = str(plan_path), str(log_path)
    r["log"] = log_sections(vlog, a, mission)
    r["warnings"] += [f"log: {w}" for w in vlog.warnings + mission.get("warnings", [])]
    return LogAnalysis(**{f.name: getattr(a, f.name) for f in fields(Analysis)}, vehicle_log=vlog)


# ---------------------------------------------------------------- the mission

def check_mission(vlog: VehicleLog, doc: dict) -> dict:
    """The log's mission against the plan's (see the module docstring); VehicleLogError if it is another."""
    items = vlog.mission
    if not items:
        why = "the log holds no mission (no CMD records / no complete mission transfer)"
        return {"checked": False, "why": why, "warnings": [f"{why}: nothing shows this flight flew this plan"]}
    speed = next((i.param2 for i in items if i.seq == 2 and i.command == DO_CHANGE_SPEED and i.param2 > 0), DEFAULT_SPEED_M_S)
    end = END_OF.get(items[-1].command)
    # A log of a mission uploaded before the start item (seq 3, the start at altitude) existed is compared
    # with that layout: the same plan, flown as it was then.
    with_start = start_seq(items, doc["waypoints"][0]) is not None
    diffs = None
    # An inspection's scans flown slower (items.SCAN_SPEED_M_S) from 2026-12-25: the log's own scan speed, or none
    scan_speed = next((i.param2 for i in items if i.seq > 2 and i.command == DO_CHANGE_SPEED and i.param2 > 0), None)
    for kw in _photo_layouts(doc, scan_speed):  # an inspection's photo items, with whichever mount item the log's has
        expected = build_mission(doc["waypoints"], speed, end or "land", start_item=with_start, **kw)
        got = items
        if end is None:  # an end action plan-and-fly does not make: compare up to the goal
            expected, got = expected[:-1], items[:len(expected) - 1]
        if got and got[-1].command == NAV_LAND and got[-1].param4 == 0:  # as plan-and-fly uploads it to 3.5 (upload.py)
            expected = land_without_direction(expected)
        if vlog.mission_float:  # MISSION_ITEM or 3.5's CMD carries float32 degrees: compare both through float32
            expected = [_through_float32(e, g) for e, g in zip(expected, got)] + expected[len(got):]
        found = [_as_log_difference(d) for d in compare(expected, got)]
        if diffs is None or len(found) < len(diffs):
            diffs = found
        if not diffs:
            break
    if diffs:
        more = f" (and {len(diffs) - 1} more difference(s))" if len(diffs) > 1 else ""
        raise VehicleLogError(vlog.path, "mission", f"not this plan's mission: {diffs[0]}{more}")
    return {"checked": True, "matches": True, "items": len(items), "speed_m_s": float(speed), "end": end,
            "compared": "commands, " + ("frames, " if all(i.frame != FRAME_NOT_LOGGED for i in items) else "")
                        + (_float32_tolerance(items) if vlog.mission_float else "lat/lon to 1e-7 deg")
                        + ", altitudes to 1 cm, from seq 1; the speed and the end action are the log's own",
            "warnings": [] if end else [f"the mission ends with command {items[-1].command}, which plan-and-fly does not make: "
                                        "compared up to the goal"]}


def _photo_layouts(doc: dict, scan_speed: float | None = None) -> list[dict]:
    """build_mission's photo arguments for the plan: none for a plain plan; for an inspection's, its photos with each
    mount item mission.items makes (MOUNTS: which one a mission has depends on the generation it was built for),
    its scans at ``scan_speed`` (the log's; None: flown at the mission's speed, as before 2026-12-25), and last the
    path alone (its waypoints flown without the camera's items)."""
    photos = (doc.get("inspection") or {}).get("photos") or []
    if not photos:
        return [{}]
    scans = {"scans": scan_ranges(doc["inspection"]), "scan_speed": scan_speed} if scan_speed is not None else {}
    # fewer False: the layout uploaded before the mount item was sent only where it changes (7c6c68e)
    return [{"photos": photos, "mount": m, "fewer": f, **scans} for f in (True, False) for m in MOUNTS] + [{}]


def _as_log_difference(text: str) -> str:
    """compare() speaks of an upload ("came back", "sent"); here it is the log against the plan."""
    return (text.replace(" items came back, ", " items in the log, ").replace(" were sent", " in the plan's mission")
            .replace("came back as seq", "is in the log as seq").replace(", sent ", ", the plan's: "))


def _through_float32(item, got):
    """``item`` with its lat/lon taken as ``got``'s where they agree to the resolution of float32 degrees (the
    log's own precision: MISSION_ITEM and ArduCopter 3.5's CMD log carry float32 degrees, ArduPilot computing
    them as ``(float)lat * 1.0e-7f``, two roundings; at 35 degrees one float32 step is 3.8e-6 degrees, so the
    same mission reads back up to a step or two away from the 1e-7 integers sent). Beyond that it is another
    mission, and compare() says so."""
    from dataclasses import replace

    def read(v: int, seen: int) -> int:
        return seen if abs(seen - v) <= FLOAT32_STEPS * float32_step_e7(v) else v

    return replace(item, x=read(item.x, got.x), y=read(item.y, got.y))


FLOAT32_STEPS = 2.0  # two roundings (the integer to float32, then the product): within two float32 steps


def _float32_tolerance(items) -> str:
    """What a float32 log mission was compared to, for the report."""
    steps = [FLOAT32_STEPS * float32_step_e7(v) * 1e-7 for v in (max(abs(i.x) for i in items), max(abs(i.y) for i in items))]
    return f"lat/lon to the log's float32 resolution (two steps: {steps[0]:.1e} deg in latitude, {steps[1]:.1e} in longitude here)"


def float32_step_e7(v: int) -> float:
    """One float32 step of ``v`` 1e-7 degrees, in 1e-7 degrees."""
    return float(np.spacing(np.float32(abs(v) / 1e7))) * 1e7


# ---------------------------------------------------------------- what only a log has

def log_sections(vlog: VehicleLog, a: Analysis, mission: dict) -> dict:
    f = vlog.flight
    return {
        "file": vlog.path, "kind": vlog.kind, "vehicle": vlog.vehicle,
        "time_base": {"t0_boot_s": vlog.t0_boot_s, "t0": vlog.t0_source,
                      "clock": "the vehicle's clock (DataFlash TimeUS, tlog time_boot_ms), seconds since t0"},
        "records": vlog.counts, "samples": len(f), "armed": vlog.armed,
        "mission": {k: v for k, v in mission.items() if k != "warnings"},
        "modes": modes_along(vlog),
        "gps": gps_quality(vlog),
        "navigation": navigation_error(vlog, a.scenario),
    }


def modes_along(vlog: VehicleLog) -> dict:
    """Each mode change with where the vehicle was, and the time spent in each mode over the samples kept."""
    f = vlog.flight
    changes = []
    for m in vlog.modes:
        i = int(np.clip(np.searchsorted(f.t, m["t"]), 0, len(f) - 1))
        changes.append({**m, "east": float(f.enu[i, 0]), "north": float(f.enu[i, 1]), "up": float(f.enu[i, 2])})
    mode_at = mode_per_sample(vlog)
    dt = np.diff(f.t, append=f.t[-1])
    time_in = {}
    for name in dict.fromkeys(mode_at):
        time_in[name] = float(dt[mode_at == name].sum())
    return {"changes": changes, "time_in_mode_s": time_in,
            "failsafes": [c for c in changes if c.get("failsafe")]}


def mode_per_sample(vlog: VehicleLog) -> np.ndarray:
    """The mode name at each FlightLog sample ("unknown" before the first mode record)."""
    f = vlog.flight
    names = np.array(["unknown"] + [m["mode"] for m in vlog.modes], dtype=object)
    times = np.array([m["t"] for m in vlog.modes], float)
    return names[np.searchsorted(times, f.t, side="right")]


def gps_quality(vlog: VehicleLog) -> dict | None:
    g = vlog.gps
    if g is None or not len(g["t"]):
        return None
    span = _armed_mask(vlog, g["t"])
    fix, nsats, hdop = g["fix"][span], g["nsats"][span], g["hdop"][span]
    if not fix.size:
        return {"samples": 0, "note": "no GPS record while armed"}
    counts = {FIX_TYPES.get(int(k), str(int(k))): int(v) for k, v in zip(*np.unique(fix, return_counts=True))}
    h = hdop[np.isfinite(hdop)]
    return {"samples": int(fix.size), "while": "armed" if vlog.armed else "the whole log",
            "fix_types": counts, "worst_fix": FIX_TYPES.get(int(fix.min()), str(int(fix.min()))),
            "below_3d": int((fix < 3).sum()),
            "satellites": {"min": int(nsats.min()), "median": float(np.median(nsats)), "max": int(nsats.max())},
            "hdop": None if not h.size else {"min": float(h.min()), "median": float(np.median(h)), "max": float(h.max())}}


def _armed_mask(vlog: VehicleLog, t) -> np.ndarray:
    if not vlog.armed:
        return np.ones(len(t), bool)
    m = np.zeros(len(t), bool)
    for a, b in vlog.armed:
        m |= (t >= a) & (t <= b)
    return m


def navigation_error(vlog: VehicleLog, scenario) -> dict:
    """Estimate versus GPS versus truth, where the log has them: horizontal (and vertical) distances, m."""
    f, g, tr = vlog.flight, vlog.gps, vlog.truth
    out = {"truth": None if tr is None else ("3D (lat, lon, alt)" if "up" in tr else "horizontal only (SIMSTATE: no altitude)")}
    armed = _armed_mask(vlog, f.t)
    est = f.enu[armed]
    te = f.t[armed]
    if tr is not None and len(tr["t"]) > 1 and len(te):
        out["estimate_minus_truth"] = _diff(est, te, tr)
    if g is not None and len(g["t"]) > 1:
        gm = _armed_mask(vlog, g["t"]) & (g["fix"] >= 3)
        ge, gn, gu = scenario.frame.to_enu(g["lat"][gm], g["lon"][gm], g["alt"][gm])
        gx, gt = np.column_stack([ge, gn, gu]), g["t"][gm]
        inside = (gt >= f.t[0]) & (gt <= f.t[-1])
        if inside.any():
            at = np.column_stack([np.interp(gt[inside], f.t, f.enu[:, k]) for k in range(3)])
            out["estimate_minus_gps"] = _components(at - gx[inside])
        if tr is not None and len(tr["t"]) > 1 and gm.any():
            out["gps_minus_truth"] = _diff(gx, gt, tr)
    return out


def _diff(x, t, truth) -> dict:
    """x (on times t) minus the truth interpolated to t, inside the truth's time span."""
    inside = (t >= truth["t"][0]) & (t <= truth["t"][-1])
    keys = ("east", "north", "up") if "up" in truth else ("east", "north")
    at = np.column_stack([np.interp(t[inside], truth["t"], truth[k]) for k in keys])
    return _components(x[inside, :len(keys)] - at)


def _components(d) -> dict:
    out = {"samples": int(len(d)), "horizontal": stats(np.hypot(d[:, 0], d[:, 1])),
           "mean_east": float(d[:, 0].mean()) if len(d) else None, "mean_north": float(d[:, 1].mean()) if len(d) else None}
    if d.shape[1] > 2:
        out["vertical"] = stats(np.abs(d[:, 2]))
        out["mean_up"] = float(d[:, 2].mean()) if len(d) else None
    return out


# ---------------------------------------------------------------- our own flight: flown.csv against its .BIN

def dataflash_of(run_dir: Path, run_info: dict) -> Path | None:
    """The run's own DataFlash log: the one run.json names, else the only .BIN in the run directory."""
    name = ((run_info.get("sitl") or {}).get("files") or {}).get("dataflash_log")
    if isinstance(name, str) and (run_dir / name).is_file():
        return run_dir / name
    bins = sorted(run_dir.glob("*.BIN")) + sorted(run_dir.glob("*.bin"))
    return bins[0] if len(bins) == 1 else None


@dataclass
class RunLog:
    """A run's own DataFlash log, read, with its samples' times on flown.csv's time base."""

    path: Path
    vlog: VehicleLog
    t: np.ndarray  # the log's estimate samples' times, as flown.csv's t
    shift_s: float
    how: str  # how the two clocks were aligned
    partial: dict | None = None  # a partial download's parts (partial_dataflash_of), not the whole log


def read_run_log(run_dir: Path, a: Analysis, run_info: dict) -> RunLog | dict | None:
    """The run's .BIN (mission.analysis.logcheck.dataflash_of), else the parts a paused download holds
    (:func:`partial_dataflash_of`); None without either, {file, error} for one that cannot be read."""
    path, partial = dataflash_of(Path(run_dir), run_info), None
    if path is None:
        try:
            found = partial_dataflash_of(Path(run_dir), run_info)
        except (OSError, ValueError) as exc:
            return {"file": "the partial log download", "error": f"the partial log cannot be read: {exc}"}
        if found is None:
            return None
        path, partial = found
    try:
        vlog = read_vehicle_log(path, a.scenario.frame)
    except VehicleLogError as exc:
        return {"file": path.name, "error": str(exc)}
    shift, how = _clock_shift(vlog, a.log, run_info)
    return RunLog(path, vlog, vlog.flight.t + shift, shift, how, partial)


def partial_dataflash_of(run_dir: Path, run_info: dict) -> tuple[Path, dict] | None:
    """A paused download's log (log<ID>.BIN.part and the byte ranges received, .ranges: mission.vehicle.logdownload)
    made readable: the whole messages of every received range, the head's FMT messages first
    (mission.dataflash.assemble), written to log<ID>.BIN.assembled; (that file, what it holds). None where
    there is no such download, or its head (the FMT messages) is not in: nothing can be read without it."""
    import json

    from ..dataflash import ASSEMBLED_SUFFIX, DataflashLayoutError, assemble

    wanted = (run_info.get("log_download") or {}).get("id")
    parts = sorted(run_dir.glob("log*.BIN.part"))
    if isinstance(wanted, int):
        parts = [p for p in parts if p.name == f"log{wanted}.BIN.part"]
    if len(parts) != 1 or not parts[0].with_suffix(".ranges").exists():
        return None
    part = parts[0]
    try:
        doc = json.loads(part.with_suffix(".ranges").read_text())
        size, spans = int(doc["size"]), [(int(a), int(b)) for a, b in doc["spans"]]
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{part.with_suffix('.ranges').name}: {type(exc).__name__}: {exc}") from None
    data = part.read_bytes()
    try:
        whole = assemble(data, spans)
    except DataflashLayoutError:
        return None
    out = part.with_name(part.name[:-len(".part")] + ASSEMBLED_SUFFIX)
    out.write_bytes(whole)
    received = sum(b - a for a, b in spans)
    return out, {"file": out.name, "from": part.name, "received_bytes": received, "size": size,
                 "fraction": round(received / size, 4) if size else None, "spans": len(spans)}


def check_run_log(run_dir: Path, a: Analysis, run_info: dict, thresholds: Thresholds | None = None,
                  run_log: RunLog | dict | None = None, window: dict | None = None) -> dict | None:
    """Where the run's .BIN and its flown.csv disagree; None when the run has no .BIN. Never raises for a bad
    log: an unreadable one is reported as such (the flight's own analysis stands). ``run_log``: the log
    :func:`read_run_log` read already; ``window``: the measured part both cross-tracks are taken over (the
    report's, where the flight was judged again with the link's gaps filled from the log), else ``a``'s."""
    found = read_run_log(run_dir, a, run_info) if run_log is None else run_log
    if not isinstance(found, RunLog):
        return found
    if found.partial:  # a comparison of the whole flight needs the whole log: parts of it would "differ" by what is missing
        p = found.partial
        return {"file": found.path.name, "skipped": "partial log",
                "error": f"not compared: the log is partial ({p['fraction']:.0%}, {p['received_bytes'] / 1e6:.2f} of "
                         f"{p['size'] / 1e6:.2f} MB of {p['from'][:-len('.part')]} received); `plan-and-fly fetch-log` "
                         "completes it, and the analysis then compares"}
    vlog, path, shift, how = found.vlog, found.path, found.shift_s, found.how
    out = {"file": path.name}
    rows = run_info.get("mission_items")
    if vlog.mission and isinstance(rows, list) and rows:
        sent, got = items_from_dicts(rows), vlog.mission
        if got[-1].command == NAV_LAND and got[-1].param4 == 0:  # as plan-and-fly uploads it to 3.5 (upload.py)
            sent = land_without_direction(sent)
        if vlog.mission_float:  # the log's float32 degrees (3.5 to 4.0's CMD): to that float's own resolution
            sent = [_through_float32(e, g) for e, g in zip(sent, vlog.mission)] + sent[len(vlog.mission):]
            out["mission_compared"] = _float32_tolerance(vlog.mission)
        diffs = compare(sent, vlog.mission)
        out["mission_matches_upload"] = not diffs
        if diffs:
            out["mission_differences"] = diffs[:5]
    out["time_alignment"] = {"shift_s": shift, "how": how}
    bin_t = found.t  # on flown.csv's time base
    flown = _estimate_of(a.log)  # a.log is the truth where flown.csv has one: the log's POS is the estimate
    out["gaps"], every_gap = flown_gaps(flown.t, bin_t)
    out["coverage"] = {"flown_csv_s": [float(flown.t[0]), float(flown.t[-1])],
                       "dataflash_s": [float(bin_t[0]), float(bin_t[-1])],
                       "dataflash_after_flown_csv_s": float(max(0.0, bin_t[-1] - flown.t[-1])),
                       "dataflash_samples": int(len(bin_t)), "flown_csv_samples": int(len(flown.t))}
    lag = _stamp_lag(vlog.flight, flown, shift, every_gap) if how.startswith("run.json") else 0.0
    out["time_alignment"]["telemetry_lag_s"] = round(lag, 4)
    out["position_difference"] = _position_difference(flown, bin_t + lag, vlog.flight.enu, every_gap)
    if lag:
        out["position_difference"]["at_the_clocks"] = _position_difference(flown, bin_t, vlog.flight.enu, every_gap)
    if _truth_of(flown) is not None and _truth_of(vlog.flight) is not None:
        out["truth_difference"] = _truth_difference(flown, bin_t, vlog.flight)
    out["cross_track"] = same_part_cross_track(a, vlog.flight, bin_t + lag, every_gap, window)
    return out


# Where flown.csv's and the log's positions agree within POSITIONS_AGREE_M over the measured part, their
# cross-track tables must agree within TABLES_AGREE_M (issue 29); a larger difference is explained.
POSITIONS_AGREE_M, TABLES_AGREE_M = 0.05, 0.1
STAT_KEYS = ("mean", "rms", "p95", "max")


def same_part_cross_track(a: Analysis, log, bin_t, gaps, window: dict | None = None) -> dict:
    """The cross-track of flown.csv and of the run's DataFlash log over one measured part, on one quantity:
    the window is the flight's own analysis's (report.json ``window``: from leaving the start at altitude to
    reaching the goal, on flown.csv's clock), each source's samples inside it are measured against the plan;
    the estimate against the estimate (flown.csv's east/north/up, the log's POS) always, and the simulator's
    truth against the truth (flown.csv's true_*, the log's SIM) only where both have it. ``verdict`` is one
    line: they agree, or why they do not (samples the link lost inside the part, positions that differ, or
    each sampled at its own times)."""
    from .measure import nearest_on_polyline

    flown, planned = _estimate_of(a.log), a.planned
    win = window or a.report["window"]
    t0, t1 = float(win["t_start"]), float(win["t_end"])
    f_in = (flown.t >= t0) & (flown.t <= t1)
    b_in = (bin_t >= t0) & (bin_t <= t1)

    def ct(x):
        return stats(nearest_on_polyline(x, planned)[0]) if len(x) else stats([])

    est = {"flown_csv": ct(flown.enu[f_in]), "dataflash": ct(log.enu[b_in])}
    est["largest_difference_m"] = _largest_difference(est["flown_csv"], est["dataflash"])
    pos = _position_difference(flown, bin_t[b_in], log.enu[b_in], gaps)
    out = {"window": {"t_start": t0, "t_end": t1,
                      "from": "the measured part the report judged (report.json window, flown.csv's clock)",
                      "flown_csv_samples": int(f_in.sum()), "dataflash_samples": int(b_in.sum())},
           "quantity": "estimate", **est, "positions_max_m": _largest_position(pos)}
    f_truth, b_truth = _truth_of(flown), _truth_of(log)
    if f_truth is not None and b_truth is not None:
        fx, bx = f_truth[f_in], b_truth[b_in]
        fx, bx = fx[np.all(np.isfinite(fx), axis=1)], bx[np.all(np.isfinite(bx), axis=1)]
        tr = {"flown_csv": ct(fx), "dataflash": ct(bx)}
        tr["largest_difference_m"] = _largest_difference(tr["flown_csv"], tr["dataflash"])
        m = (bin_t >= t0) & (bin_t <= t1)
        for a_, b_ in gaps:  # flown.csv has no truth there, only a chord between its samples
            m &= ~((bin_t > a_) & (bin_t < b_))
        tpos = _truth_difference(flown, bin_t[m], _rows(log, m))
        out["truth"] = {**tr, "positions_max_m": _largest_position(tpos)}
    else:
        out["truth"] = None
        if f_truth is None and b_truth is None:
            out["truth_note"] = "no truth in either"
        elif f_truth is None:
            out["truth_note"] = ("only the log has the simulator's truth (SIM): flown.csv has none (no SIM_STATE came over "
                                 "the link: 3.5 and 3.6 send none, nor does SITL over the SoloLink stand-in), so the log's "
                                 "truth is not set beside flown.csv's estimate")
        else:
            out["truth_note"] = "only flown.csv has the simulator's truth: the log has no SIM records"
    out["largest_difference_m"] = est["largest_difference_m"]
    out["agree"], out["verdict"] = _verdict(out, gaps, flown.t, bin_t, t0, t1)
    return out


def _estimate_of(log):
    """The FlightLog with its positions the estimate's (east, north, up), where the analysis measured the truth
    (mission.analysis.measure.truth_log keeps the estimate in its columns)."""
    from dataclasses import replace

    est = np.column_stack([log.columns[k] for k in ("east", "north", "up")]).astype(float)
    return log if np.array_equal(est, log.enu) else replace(log, enu=est)


def _truth_of(log) -> np.ndarray | None:
    """(N, 3) true east/north/up of a FlightLog, or None where it has no truth at all (flown.csv of a firmware
    that sends no SIM_STATE has the columns, empty)."""
    if "true_east" not in log.columns:
        return None
    x = np.column_stack([log.columns[k] for k in ("true_east", "true_north", "true_up")]).astype(float)
    return x if np.isfinite(x).all(axis=1).any() else None


def _rows(log, mask):
    """The FlightLog's columns at ``mask`` (what _truth_difference reads)."""
    return {k: v[mask] for k, v in log.columns.items()}


def _largest_position(d: dict) -> float | None:
    vals = [d.get(k, {}).get("max") for k in ("horizontal", "vertical")]
    vals = [v for v in vals if v is not None]
    return max(vals) if vals else None


def _verdict(ct: dict, gaps, flown_t, bin_t, t0, t1) -> tuple[bool, str]:
    """(agree, one line): both tables within TABLES_AGREE_M, or what makes them differ."""
    rows = [("estimate", ct)] + ([("truth", ct["truth"])] if ct["truth"] else [])
    span = f"t {t0:.1f}-{t1:.1f} s"
    what = "estimate against estimate" + (", truth against truth" if ct["truth"] else "")
    worst = max((r["largest_difference_m"] for _, r in rows if r["largest_difference_m"] is not None), default=None)
    pos = max((r["positions_max_m"] for _, r in rows if r["positions_max_m"] is not None), default=None)
    if worst is None:
        return False, f"flown.csv and the DataFlash log: no samples of both in the measured part ({span})"
    if worst <= TABLES_AGREE_M:
        return True, (f"flown.csv and the DataFlash log agree: cross-track within {worst:.3f} m over the same part ({span}, "
                      f"{what}); positions within {_fmt(pos)} m")
    why = []
    inside = [(a, b) for a, b in gaps if b > t0 and a < t1]
    lost = sum(int(((bin_t > a) & (bin_t < b)).sum()) for a, b in inside)
    if inside and lost:
        why.append(f"flown.csv lacks {sum(b - a for a, b in inside):.1f} s in {len(inside)} gap(s) the link lost, where the log "
                   f"has {lost} samples")
    if pos is not None and pos > POSITIONS_AGREE_M:
        why.append(f"the positions themselves differ by up to {pos:.3f} m")
    if not why:
        rate = lambda t: np.sum((t >= t0) & (t <= t1)) / max(t1 - t0, 1e-9)
        why.append(f"each samples the track at its own times (flown.csv {rate(flown_t):.0f} Hz, the log {rate(bin_t):.0f} Hz)")
    return False, (f"flown.csv and the DataFlash log differ: cross-track by up to {worst:.3f} m over the same part ({span}, "
                   f"{what}), because " + "; ".join(why))


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.3f}"


def _clock_shift(vlog: VehicleLog, flown, run_info: dict) -> tuple[float, str]:
    """Seconds to add to the log's t to get flown.csv's t: exact from run.json's mission-start vehicle time,
    else fitted (the shift that best lays the log's track on flown.csv's)."""
    t0_ms = (run_info.get("flight") or {}).get("t0_boot_ms")
    if isinstance(t0_ms, (int, float)) and math.isfinite(t0_ms):
        return vlog.t0_boot_s - t0_ms / 1000.0, "run.json flight.t0_boot_ms (exact)"
    return _fit_shift(vlog.flight, flown), "fitted: the shift that lays the log's track best on flown.csv's"


# The exact clocks still leave the telemetry's own stamping: 3.5.4 SITL's GLOBAL_POSITION_INT carried a position
# one 50 Hz tick (20 ms) older than its time_boot_ms in some flights and none in others (the stream's phase), so
# positions at 5 m/s "differed" by 0.1 m. Up to STAMP_LAG_MAX_S is fitted and said; a larger one is a clock fault.
STAMP_LAG_MAX_S = 0.1


def _stamp_lag(log, flown, shift: float, gaps=()) -> float:
    """Seconds to add to the log's (exactly aligned) times so that its positions lie best on flown.csv's: the
    delay between a position and the stamp telemetry gives it, within STAMP_LAG_MAX_S. 0 under 1 ms, and 0 where
    it does not explain the difference (halves its RMS at least): a stretch where the two sources really differ
    must not be fitted away."""
    lag = _fit_shift(log, flown, around=shift, half_width=STAMP_LAG_MAX_S, gaps=gaps) - shift
    if abs(lag) < 0.001 or _track_cost(log, flown, shift + lag, gaps) > 0.25 * _track_cost(log, flown, shift, gaps):
        return 0.0
    return lag


def _track_cost(log, flown, s: float, gaps=()) -> float:
    """Mean squared distance between the log's positions (times + s) and flown.csv's at those times, outside
    flown.csv's ``gaps`` (where it has nothing to compare)."""
    t = log.t + s
    m = (t >= flown.t[0]) & (t <= flown.t[-1])
    for a, b in gaps:
        m &= ~((t > a) & (t < b))
    if m.sum() < 2:
        return math.inf
    at = np.column_stack([np.interp(t[m], flown.t, flown.enu[:, k]) for k in range(3)])
    return float(np.mean(np.sum((at - log.enu[m]) ** 2, axis=1)))


def _fit_shift(log, flown, around: float = 0.0, half_width: float = 3.0, gaps=()) -> float:
    def cost(s):
        return _track_cost(log, flown, s, gaps)

    step = min(0.05, half_width / 10)
    grid = np.arange(around - half_width, around + half_width + 1e-9, step)
    best = float(grid[int(np.argmin([cost(s) for s in grid]))])
    lo, hi = max(best - step, around - half_width), min(best + step, around + half_width)
    for _ in range(40):  # golden section to well under a millisecond
        m1, m2 = hi - 0.618 * (hi - lo), lo + 0.618 * (hi - lo)
        if cost(m1) < cost(m2):
            hi = m2
        else:
            lo = m1
    return (lo + hi) / 2


def flown_gaps(t, bin_t) -> tuple[dict, list]:
    """Intervals where flown.csv has no sample for much longer than usual, and the log samples inside them:
    report.json's entry (the first MAX_LISTED_INTERVALS listed) and every interval."""
    dt = np.diff(t)
    if not dt.size:
        return {"median_interval_s": None, "intervals": [], "count": 0, "dataflash_samples_inside": 0, "longest_s": 0.0}, []
    med = float(np.median(dt))
    limit = max(GAP_FACTOR * med, GAP_MIN_S)
    idx = np.nonzero(dt > limit)[0]
    intervals = [[float(t[i]), float(t[i + 1])] for i in idx]
    inside = sum(int(((bin_t > a) & (bin_t < b)).sum()) for a, b in intervals)
    return {"median_interval_s": med, "limit_s": limit, "count": len(intervals), "intervals": intervals[:MAX_LISTED_INTERVALS],
            "longest_s": float(dt[idx].max()) if idx.size else 0.0, "dataflash_samples_inside": inside}, intervals


def _position_difference(flown, bin_t, bin_enu, gaps) -> dict:
    """flown.csv interpolated to the log's sample times (outside its gaps) minus the log's estimate."""
    m = (bin_t >= flown.t[0]) & (bin_t <= flown.t[-1])
    for a, b in gaps:
        m &= ~((bin_t > a) & (bin_t < b))
    if m.sum() == 0:
        return {"samples": 0}
    at = np.column_stack([np.interp(bin_t[m], flown.t, flown.enu[:, k]) for k in range(3)])
    d = at - bin_enu[m]
    return {"samples": int(m.sum()), "horizontal": stats(np.hypot(d[:, 0], d[:, 1])), "vertical": stats(np.abs(d[:, 2]))}


def _truth_difference(flown, bin_t, log) -> dict:
    m = (bin_t >= flown.t[0]) & (bin_t <= flown.t[-1]) & np.isfinite(log["true_east"])
    keys = ("true_east", "true_north", "true_up")
    at = np.column_stack([np.interp(bin_t[m], flown.t, flown[k]) for k in keys])
    d = at - np.column_stack([log[k][m] for k in keys])
    ok = np.all(np.isfinite(d), axis=1)
    return {"samples": int(ok.sum()), "horizontal": stats(np.hypot(d[ok, 0], d[ok, 1])), "vertical": stats(np.abs(d[ok, 2]))}


def _largest_difference(a: dict, b: dict) -> float | None:
    vals = [abs(a[k] - b[k]) for k in ("mean", "rms", "p95", "max") if a[k] is not None and b[k] is not None]
    return max(vals) if vals else None
