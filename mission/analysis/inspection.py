"""An inspection judged from the vehicle's DataFlash log (issue 31 items 5-6; docs/inspection.md, "Judging the
photos"): each photo the log records (CAM, else TRIG) with the mount's angles near it, matched in order to the
plan's photos; each photo's footprint on the structures by the camera's rays; the share of every face seen at the
asked GSD; the neighbours' overlap; the parts nobody photographed; pass/fail checks.

What is measured and what is commanded: a photo's time and position are the log's (CAM/TRIG: the vehicle's
estimate when the camera fired; with SITL's SIM records, the simulator's true position at that time is the one
judged, as the rest of the report judges the truth). The camera's yaw is the vehicle's (CAM's yaw) plus the
mount's own yaw where MNT reports one (4.x); 3.x and 4.0 log no angle for a servo mount, and the Solo's gimbal has no
yaw axis, so there the camera looks where the vehicle heads. The camera's pitch is MNT's (4.x: a servo mount has no
feedback, so that is the angle it drove its servo to); without MNT it is the commanded one: the mission's last
DO_MOUNT_CONTROL or DO_GIMBAL_MANAGER_PITCHYAW started before the photo (the log's CMD and MISE), else the matched
planned photo's. Each photo says which (``pointing``). The Solo's MAVLink gimbal (AP_Mount's SoloGimbal, SITL's
``--gimbal``) reports its own joint angles, which the log keeps as GMB1 (jx, jy, jz: roll, elevation, azimuth of the
gimbal in the vehicle's frame, ArduPilot's 312 Euler order); where the log has GMB1, the camera's axis is the
vehicle's attitude (CAM's) turned by them, taken before MNT (V4.7.0-dev's MNT for that mount logs its target as its
actual angle: AP_Mount_SoloGimbal::get_attitude_quaternion).

The geometry (the faces sampled, what hides what, a photo's view, the pixel's size on the surface and the definition
of covered) is mstlbo.inspection.surface, which the planner's coverage measures its plans with too. The camera
model is mstlbo.inspection.camera's pinhole (landscape, level: its width horizontal); the structures
are the plan's targets (prism faces: the footprint's edges extruded to the height; roofs; pole cylinders), and
every obstacle of the scenario (trees, the other targets) hides what lies behind it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mstlbo.inspection.camera import camera_from
from mstlbo.inspection.coverage import asked_parts
# The geometry and the definition of "covered at the asked GSD" are the planner's too (one piece of code)
from mstlbo.inspection.surface import (FLIGHT_POSITION_M, GSD_TOLERANCE, Face, View, angle_between_deg, asked_mask,
                                       axis, covered, footprint_outline, neighbour_pairs, occluders, pair_overlaps,
                                       photo_view, sample_step, target_faces)
from mstlbo.world.errors import ScenarioError

from ..items import DO_GIMBAL_MANAGER_PITCHYAW, DO_MOUNT_CONTROL, DO_SET_ROI, DO_SET_ROI_LOCATION
from .logs import VehicleLog, VehicleLogError, _close_dfreader, _open_dfreader, _records, _text
from .measure import stats

# The judgement's definitions (docs/inspection.md, "Judging the photos").
COVERED_SHARE = 0.95  # the share of the asked faces' area that must be covered (done-when of issue 31)
MAX_POSITION_ERROR_M = 1.0  # every planned photo taken within this of its planned position (3D)
MAX_POINTING_ERROR_DEG = 3.0  # and its camera axis within this of the planned axis
# A neighbour pair's measured overlap may fall this far (a share) below the asked overlap, or as far as one of its
# planned photos moved by the planner's flight allowance (surface.FLIGHT_POSITION_M, along any axis) takes it, where
# more: a pair beside a tree loses many points to an error the position check allows, as a near photo's small
# footprint does (4.0.7 SITL, OSM scene: photos 0.27 and 0.35 m off, one of them half hidden by a tree, took a pair
# from 68.2 % planned to 62.2 %).
OVERLAP_SLACK = 0.05
MATCH_RADIUS_M = 5.0  # a log photo farther than this from a planned photo is not that photo
MOUNT_NEAR_S = 0.5  # an MNT (or GMB1) record this close in time to a photo gives its mount angles
MEASURED_FROM = ("GMB1", "MNT", "servo output")  # the pitch sources that are the log's, not the mission's command
ROW_UNCOVERED = 0.05  # a row of a face's grid with more than this share unseen is part of an unphotographed band
MAX_RUNS = 12  # a band's runs along the face listed at most
MOUNT_COMMANDS = {DO_MOUNT_CONTROL: "DO_MOUNT_CONTROL", DO_GIMBAL_MANAGER_PITCHYAW: "DO_GIMBAL_MANAGER_PITCHYAW",
                  DO_SET_ROI: "DO_SET_ROI", DO_SET_ROI_LOCATION: "DO_SET_ROI_LOCATION"}
ROI_COMMANDS = (DO_SET_ROI, DO_SET_ROI_LOCATION)  # a location to look at: the pitch from the photo's position to it


class InspectionError(ValueError):
    """A plan or log the inspection judgement cannot take: 'FILE: field: why'."""


class PlanInspectionError(InspectionError):
    """plan.json's inspection object itself is unusable (bad input, not a log without photos)."""


# ---------------------------------------------------------------- the log's photos

@dataclass
class LogPhoto:
    """One photo the log records: its time (s since the log's mission start), position (ENU: the log's own, and
    the truth's at that time where SITL logged one), the vehicle's attitude, and the camera's pose with where
    each angle came from."""

    index: int
    message: str  # "CAM" or "TRIG"
    t: float
    image: int | None
    position: np.ndarray
    truth: np.ndarray | None
    vehicle_rpy: tuple[float, float, float]
    yaw: float
    pitch: float
    roll: float
    yaw_from: str
    pitch_from: str
    mount: dict | None = None  # MNT's desired and actual angles near the photo

    @property
    def judged(self) -> np.ndarray:
        return self.truth if self.truth is not None else self.position


def read_log_photos(path, vlog: VehicleLog, frame) -> tuple[list[LogPhoto], dict]:
    """The photos of a DataFlash log (CAM: the camera's own record, written at the trigger without a feedback pin
    and at the feedback with one; else TRIG) with the mount's angles (MNT within MOUNT_NEAR_S) where the log has
    them; the pitch left ``None`` where nothing measured it (the caller puts in the commanded one). Also what the
    log held: {message, counts, mount}. A .tlog has no CAM records: InspectionError."""
    from pathlib import Path

    path = Path(path)
    source = str(path)
    if vlog.kind != "dataflash":
        raise InspectionError(f"{source}: CAM: a telemetry log holds no camera records; the judgement needs the "
                              "vehicle's DataFlash log")
    try:
        reader = _open_dfreader(path)
        try:
            rec = {n: _records(reader, n) for n in ("CAM", "TRIG", "MNT", "GMB1", "PARM", "RCOU")}
        finally:
            _close_dfreader(reader)
    except VehicleLogError as exc:
        raise InspectionError(str(exc)) from None
    counts = {k: v.n for k, v in rec.items() if v is not None and v.n and k in ("CAM", "TRIG", "MNT", "GMB1")}
    cam = rec["CAM"] if rec["CAM"] is not None and rec["CAM"].n else rec["TRIG"]
    info = {"message": None if cam is None or not cam.n else cam.name, "counts": counts,
            "mount": "GMB1" if "GMB1" in counts else "MNT" if "MNT" in counts else None}
    if cam is None or not cam.n:
        return [], info
    try:
        t = cam.time() - vlog.t0_boot_s
        lat, lon, rel = cam.col("Lat"), cam.col("Lng"), cam.col("RelAlt")
        roll, pitch, yaw = cam.col("R", "Roll"), cam.col("P", "Pitch"), cam.col("Y", "Yaw")
        img = cam.col("Img") if "Img" in cam.chars else None
    except VehicleLogError as exc:
        raise InspectionError(str(exc)) from None
    e, n, _ = frame.to_enu(lat, lon, rel)
    gmb = _joint_series(rec["GMB1"], vlog)
    mnt = _mount_series(rec["MNT"], vlog)
    servo = None if mnt is not None or gmb is not None else _servo_tilt(rec["PARM"], rec["RCOU"], vlog)
    info["servo"] = None if servo is None else servo["what"]
    truth = vlog.truth if vlog.truth is not None and "up" in vlog.truth else None
    photos = []
    for k in range(len(t)):
        pos = np.array([e[k], n[k], rel[k]], float)
        tr = None
        if truth is not None and truth["t"][0] <= t[k] <= truth["t"][-1]:
            tr = np.array([np.interp(t[k], truth["t"], truth[c]) for c in ("east", "north", "up")])
        m = _mount_near(mnt, t[k])
        cam_yaw, yaw_from = float(yaw[k]) % 360.0, "the vehicle's yaw (CAM): no mount yaw in the log"
        cam_pitch, pitch_from, cam_roll = None, None, 0.0
        j = _mount_near(gmb, t[k])
        if j is not None:
            cam_yaw, cam_pitch, cam_roll = gimbal_pose((float(roll[k]), float(pitch[k]), float(yaw[k])),
                                                       (j["jx"], j["jy"], j["jz"]))
            yaw_from = pitch_from = GIMBAL_POSE_FROM
            m = {**(m or {}), **{f"joint_{a}_deg": math.degrees(j[f"j{a}"]) for a in "xyz"}}
        elif m is not None:
            if math.isfinite(m["yaw_earth"]):
                cam_yaw, yaw_from = m["yaw_earth"] % 360.0, "MNT YawE (the mount's earth-frame yaw)"
            elif math.isfinite(m["yaw_body"]):
                cam_yaw, yaw_from = (float(yaw[k]) + m["yaw_body"]) % 360.0, "the vehicle's yaw (CAM) + MNT YawB"
            if math.isfinite(m["pitch"]):
                cam_pitch, pitch_from = m["pitch"], "MNT Pitch (the mount's own report; a servo mount's is the angle it drove its servo to)"
            if math.isfinite(m["roll"]):
                cam_roll = m["roll"]
        elif servo is not None:
            tilt = servo["at"](t[k])
            if tilt is not None:  # a stabilised mount's body-frame tilt plus the vehicle's pitch (CAM's): the earth pitch
                cam_pitch, pitch_from = tilt + float(pitch[k]), f"servo output: {servo['what']} + the vehicle's pitch (CAM)"
        photos.append(LogPhoto(k, cam.name, float(t[k]), None if img is None else int(img[k]), pos, tr,
                               (float(roll[k]), float(pitch[k]), float(yaw[k])), cam_yaw,
                               cam_pitch, cam_roll, yaw_from, pitch_from, m))
    return photos, info


def _mount_series(mnt, vlog) -> dict | None:
    if mnt is None or not mnt.n:
        return None
    keep = mnt.col("I") == 0 if "I" in mnt.chars else np.ones(mnt.n, bool)

    def col(*names):
        for nm in names:
            if nm in mnt.chars:
                return mnt.col(nm)[keep]
        return np.full(int(keep.sum()), np.nan)

    return {"t": mnt.time()[keep] - vlog.t0_boot_s, "pitch": col("Pitch"), "roll": col("Roll"), "yaw_body": col("YawB"),
            "yaw_earth": col("YawE"), "desired_pitch": col("DPitch", "DesPitch"), "desired_yaw_earth": col("DYawE"),
            "desired_yaw_body": col("DYawB")}


GIMBAL_POSE_FROM = "GMB1 (the MAVLink gimbal's own joint angles) turning the vehicle's attitude (CAM)"


def _joint_series(gmb1, vlog) -> dict | None:
    """GMB1's joint angles (radians) by time, or None where the log has none."""
    if gmb1 is None or not gmb1.n or not all(c in gmb1.chars for c in ("jx", "jy", "jz")):
        return None
    return {"t": gmb1.time() - vlog.t0_boot_s, "jx": gmb1.col("jx"), "jy": gmb1.col("jy"), "jz": gmb1.col("jz")}


def _dcm(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ArduPilot's Matrix3::from_euler (321, radians): body to NED."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array([[cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
                     [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
                     [-sp, sr * cp, cr * cp]])


def _dcm312(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ArduPilot's Matrix3::from_euler312 (radians): the gimbal's frame in the vehicle's, as SIM_Gimbal reports its
    joints (``rotmat_copter_gimbal.transposed().to_euler312()``)."""
    c3, s3, c2, s2, c1, s1 = math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll), math.cos(yaw), math.sin(yaw)
    return np.array([[c1 * c3 - s1 * s2 * s3, -c2 * s1, s3 * c1 + c3 * s2 * s1],
                     [c3 * s1 + s3 * s2 * c1, c1 * c2, s1 * s3 - s2 * c1 * c3],
                     [-s3 * c2, s2, c3 * c2]])


def gimbal_pose(vehicle_rpy_deg, joints_rad) -> tuple[float, float, float]:
    """(yaw compass degrees, pitch degrees up, roll degrees right) of a MAVLink gimbal's camera (its x axis) from the
    vehicle's roll, pitch, yaw (degrees) and the gimbal's joint angles (GMB1 jx, jy, jz, radians, 312 order)."""
    r = _dcm(*(math.radians(float(a)) for a in vehicle_rpy_deg)) @ _dcm312(*(float(a) for a in joints_rad))
    n, e, d = r[:, 0]
    yaw = math.degrees(math.atan2(e, n)) % 360.0
    pitch = math.degrees(math.atan2(-d, math.hypot(n, e)))
    roll = math.degrees(math.atan2(r[2, 1], r[2, 2]))  # the 321 roll of the camera's frame: about its axis
    return yaw, pitch, roll


def _params(parm) -> dict[str, float]:
    if parm is None or not parm.n:
        return {}
    return {_text(n): float(v) for n, v in zip(parm.col("Name"), parm.col("Value"))}


MOUNT_TILT_FUNCTION = 7  # SERVOn_FUNCTION 7: the mount's tilt (SRV_Channel::k_mount_tilt)


def _servo_tilt(parm, rcou, vlog) -> dict | None:
    """Where the log has no mount record (3.5.4-4.0.7's servo mount) but its parameters name a tilt servo
    (SERVOn_FUNCTION 7, or RCn_FUNCTION) and RCOU logs its output: the body-frame tilt that output stands for,
    SRV_Channels::move_servo's linear map of [MNT_ANGMIN_TIL, MNT_ANGMAX_TIL] (centidegrees) onto
    [SERVOn_MIN, SERVOn_MAX] (reversed with SERVOn_REVERSED) turned back. The angle the servo was driven to:
    commanded by the mount, not measured. None where the log lacks any of it."""
    p = _params(parm)
    if rcou is None or not rcou.n:
        return None
    for prefix in ("SERVO", "RC"):
        chans = [n for n in range(1, 17) if p.get(f"{prefix}{n}_FUNCTION") == MOUNT_TILT_FUNCTION]
        if chans:
            break
    else:
        return None
    n = chans[0]
    lo, hi = p.get("MNT_ANGMIN_TIL"), p.get("MNT_ANGMAX_TIL")
    if lo is None or hi is None or hi <= lo or f"C{n}" not in rcou.chars:
        return None
    smin, smax = p.get(f"{prefix}{n}_MIN", 1100.0), p.get(f"{prefix}{n}_MAX", 1900.0)
    rev = bool(p.get(f"{prefix}{n}_REVERSED", 0.0))
    if smax <= smin:
        return None
    t, pwm = rcou.time() - vlog.t0_boot_s, rcou.col(f"C{n}")

    def at(when: float) -> float | None:
        k = int(np.searchsorted(t, when, side="right")) - 1  # the output last set before the photo
        if k < 0 or when - t[k] > MOUNT_NEAR_S:
            return None
        v = (pwm[k] - smin) / (smax - smin)
        v = 1.0 - v if rev else v
        return (lo + v * (hi - lo)) / 100.0

    return {"at": at, "what": f"the tilt servo's output (RCOU.C{n}, {prefix}{n}_FUNCTION 7) mapped back through "
                              f"MNT_ANGMIN/MAX_TIL {lo / 100:g}/{hi / 100:g} deg onto {prefix}{n}_MIN/MAX {smin:g}/{smax:g}"
                              + (" reversed" if rev else "")}


def _mount_near(mnt: dict | None, t: float) -> dict | None:
    if mnt is None or not len(mnt["t"]):
        return None
    k = int(np.argmin(np.abs(mnt["t"] - t)))
    if abs(mnt["t"][k] - t) > MOUNT_NEAR_S:
        return None
    return {key: float(v[k]) for key, v in mnt.items()}


def commanded_pitch(vlog: VehicleLog, t: float, position=None, frame=None) -> tuple[float, str] | None:
    """The gimbal pitch the log's mission commanded at ``t``: its last DO_MOUNT_CONTROL (param1),
    DO_GIMBAL_MANAGER_PITCHYAW (param1), or DO_SET_ROI / DO_SET_ROI_LOCATION (the pitch from ``position``, ENU, to
    the item's location, its altitude above home) at or before the item current then (the log's MISE)."""
    seq = vlog.flight.seq
    if not vlog.mission or seq is None or not len(seq):
        return None
    k = int(np.searchsorted(vlog.flight.t, t, side="right")) - 1
    if k < 0:
        return None
    current = int(seq[k])
    found = [i for i in vlog.mission if i.command in MOUNT_COMMANDS and i.seq <= current]
    if not found:
        return None
    item = found[-1]
    if item.command in ROI_COMMANDS:
        if position is None or frame is None or (item.x == 0 and item.y == 0):
            return None  # an ROI at 0, 0 cancels it (ArduPilot: the mount back to its default)
        e, n, _ = frame.to_enu(np.array([item.x * 1e-7]), np.array([item.y * 1e-7]), np.array([item.z]))
        d = np.array([e[0], n[0], item.z]) - np.asarray(position, float)
        return (math.degrees(math.atan2(d[2], math.hypot(d[0], d[1]))),
                f"commanded: the mission's {MOUNT_COMMANDS[item.command]} (seq {item.seq}): the pitch from the photo's "
                "position to its location")
    return float(item.param1), f"commanded: the mission's {MOUNT_COMMANDS[item.command]} (seq {item.seq}) pitch"


# ---------------------------------------------------------------- matching

def match_in_order(planned: np.ndarray, taken: np.ndarray, radius: float = MATCH_RADIUS_M) -> list[tuple[int, int]]:
    """Planned and taken photos paired in order (each sequence's order kept), the total distance of the pairs
    plus ``radius`` per photo left unpaired the least (an alignment: dynamic programming over both sequences);
    a pair farther apart than ``radius`` is never made."""
    n, m = len(planned), len(taken)
    if not n or not m:
        return []
    d = np.linalg.norm(planned[:, None, :] - taken[None, :, :], axis=2)
    cost = np.zeros((n + 1, m + 1))
    cost[:, 0] = np.arange(n + 1) * radius
    cost[0, :] = np.arange(m + 1) * radius
    move = np.zeros((n + 1, m + 1), np.int8)  # 0 pair, 1 skip planned, 2 skip taken
    move[1:, 0], move[0, 1:] = 1, 2
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            pair = cost[i - 1, j - 1] + d[i - 1, j - 1] if d[i - 1, j - 1] <= radius else math.inf
            skip_p, skip_t = cost[i - 1, j] + radius, cost[i, j - 1] + radius
            best = min(pair, skip_p, skip_t)
            cost[i, j] = best
            move[i, j] = 0 if best == pair else 1 if best == skip_p else 2
    pairs, i, j = [], n, m
    while i > 0 and j > 0:
        if move[i, j] == 0:
            pairs.append((i - 1, j - 1))
            i, j = i - 1, j - 1
        elif move[i, j] == 1:
            i -= 1
        else:
            j -= 1
    return pairs[::-1]


# ---------------------------------------------------------------- the judgement

@dataclass
class Judgement:
    """The report's ``inspection`` object and what the figures and the recording draw."""

    report: dict
    faces: list[Face] = field(default_factory=list)
    best_gsd: np.ndarray | None = None  # per sample point (all faces concatenated): the finest GSD any photo saw it at
    photos: list[dict] = field(default_factory=list)  # per log photo: position, yaw, pitch, roll, outline, corners, matched
    planned: list[dict] = field(default_factory=list)
    asked_gsd: float = 0.0
    time_shift_s: float = 0.0  # the log's clock + this = the run's flight_time (flown.csv's t; 0 for a log alone)
    asked: np.ndarray | None = None  # per sample point: in the asked part (surface.asked_mask)
    asked_heights: dict = field(default_factory=dict)  # target -> (bottom, top) of its faces asked


def _label(photo: dict) -> str:
    return f"{photo['target']} {photo['face']}" + (f" layer {photo['layer']}" if photo.get("layer", -1) >= 0 else "")


def judge(plan_doc: dict, scenario, vlog: VehicleLog, log_path, match: bool = True, why_unmatched: str | None = None,
          time_shift_s: float = 0.0, plan_source: str = "plan.json") -> Judgement:
    """The inspection judged from the log (module docstring). ``match`` False: the log's photos are not matched
    to the plan's (the mission was another's): coverage and GSD only, ``why_unmatched`` said."""
    insp = plan_doc.get("inspection")
    if not isinstance(insp, dict) or not insp.get("targets"):
        raise PlanInspectionError(f"{plan_source}: inspection: the plan names no structure to judge the photos against")
    try:
        camera = camera_from(insp["camera"], plan_source, "inspection.camera")
        asked = float(insp["gsd_cm_px"])
        front, side = float(insp["overlap_front_percent"]) / 100.0, float(insp["overlap_side_percent"]) / 100.0
    except ScenarioError as exc:
        raise PlanInspectionError(str(exc)) from None
    except (KeyError, TypeError, ValueError) as exc:
        raise PlanInspectionError(f"{plan_source}: inspection: cannot be read ({type(exc).__name__}: {exc})") from None
    planned = list(insp.get("photos") or []) if match else []
    photos, held = read_log_photos(log_path, vlog, scenario.frame)
    z_top = float(scenario.z_max) + 0.5 * float(insp["footprint_m"]["height"])
    step = sample_step(insp, z_top, min(insp["footprint_m"]["width"], insp["footprint_m"]["height"]))
    faces = target_faces(insp, z_top, step)
    asked_of, asked_why = asked_parts(plan_doc, scenario)  # each target's asked heights, the planner's
    in_asked = asked_mask(faces, asked_of)
    pts = np.vstack([f.points for f in faces]) if faces else np.zeros((0, 3))
    corners = np.vstack([pts[:, :2], *([np.array([p.position[:2] for p in photos] + [p.judged[:2] for p in photos])] if photos else []),
                         *([np.array([q["enu"][:2] for q in planned], float)] if planned else [])])
    occ = occluders(scenario, insp, z_top, (corners.min(axis=0) - 1.0, corners.max(axis=0) + 1.0) if len(corners) else None)
    nrm = np.vstack([f.normals for f in faces]) if faces else np.zeros((0, 3))
    face_of = np.concatenate([np.full(len(f.points), k) for k, f in enumerate(faces)]) if faces else np.zeros(0, int)
    measured_on = "truth" if photos and all(p.truth is not None for p in photos) else "estimate"

    pairs = match_in_order(np.array([q["enu"] for q in planned], float).reshape(-1, 3),
                           np.array([p.judged if measured_on == "truth" else p.position for p in photos], float).reshape(-1, 3)) if planned else []
    plan_of = {j: i for i, j in pairs}
    # the pitch nothing measured: the mission's command, else the matched planned photo's
    for p in photos:
        if p.pitch is None:
            got = commanded_pitch(vlog, p.t, p.judged, scenario.frame)
            if got is None and p.index in plan_of:
                q = planned[plan_of[p.index]]
                got = float(q["gimbal_pitch_deg"]), "commanded: the plan's gimbal pitch for this photo (the log holds no mount angle)"
            if got is None:
                got = 0.0, "unknown: the log holds no mount angle and its mission no mount command; taken as level (0)"
            p.pitch, p.pitch_from = got

    views, drawn = [], []
    for p in photos:
        c = p.judged if measured_on == "truth" else p.position
        views.append(photo_view(camera, occ, pts, nrm, c, p.yaw, p.pitch, p.roll))
        drawn.append({"position": c, "yaw": p.yaw, "pitch": p.pitch, "roll": p.roll,
                      **footprint_outline(camera, occ, c, p.yaw, p.pitch, p.roll, far=2.0 * float(insp["standoff_m"])),
                      "planned": plan_of.get(p.index)})
    best = np.min(np.vstack([v.gsd for v in views]), axis=0) if views else np.full(len(pts), np.inf)
    ok = covered(best, asked)

    report = {
        "definitions": {
            "covered": f"a surface sample point counts as covered where at least one photo sees it (inside the frame, "
                       f"the surface facing the camera, nothing in between) at a GSD no coarser than the asked "
                       f"{asked:.3g} cm/px x {GSD_TOLERANCE:g}",
            "gsd": "the longer side of one pixel's footprint on the surface there (the pinhole's exact projection)",
            "overlap": "a neighbour pair's share of the face points the smaller of the two sees that both see, sampled on "
                       "the pair's own grid (the region of the face its photos see, at 1/64 of the planned pair's "
                       "smaller footprint's shorter side, never coarser than the coverage grid); neighbours, from "
                       "where the planned photos' frames fall on their face, whatever order they are flown in: a "
                       "photo's front neighbour is the nearest photo of the same face ahead of it along the face (round "
                       "a pole, along a roof's lanes) more than across, sharing its row (overlapping across by half the "
                       "smaller frame) and overlapping it; its side neighbour the nearest above it (across a roof's "
                       "lanes), in its column, overlapping it; a pair needs "
                       f"the asked overlap, or the plan's own where less, less {100 * OVERLAP_SLACK:g} points or what "
                       f"one of its planned photos moved {FLIGHT_POSITION_M:g} m (the planner's flight allowance, along "
                       "any axis) would lose, where more",
            "samples": f"every face sampled on a grid of {step:.3g} m cells, from the ground to its height",
            "asked": "the part of each face the camera can photograph at the asked GSD from inside the altitude band "
                     "(held the flight allowance inside it), up (and down) to the heights the planner records "
                     "(inspection.targets[].faces_asked_m); roofs whole; the coverage check is on it, the whole "
                     "structure's share is given beside it",
            "position_error": "3D distance from the planned position to where the log says the photo was taken"
                              + (" (the simulator's truth at that time)" if measured_on == "truth" else " (the vehicle's estimate)"),
            "pointing_error": "the angle between the planned camera axis and the one the log gives",
        },
        "log": {"file": str(log_path), "photo_message": held["message"], "records": held["counts"],
                "mount_angles": GIMBAL_POSE_FROM if held["mount"] == "GMB1" else
                                "MNT (the mount's own report)" if held["mount"] else
                                f"no mount record; the pitch from {held['servo']}" if held.get("servo") else
                                "none in the log: the camera's pitch is the commanded one (see each photo's pointing)"},
        "camera": camera.to_dict(), "gsd_cm_px_asked": asked, "gsd_tolerance": GSD_TOLERANCE,
        "overlap_asked_percent": {"front": 100 * front, "side": 100 * side},
        "measured_on": measured_on,
    }

    # the plan's own photos as planned (whatever was matched): what the plan covers by this judgement's definitions,
    # so that a shortfall can be told to be the plan's or the flight's
    plan_photos = list(insp.get("photos") or [])
    cache: dict[int, View] = {}

    def planned_view(i):
        if i not in cache:
            q = plan_photos[i]
            cache[i] = photo_view(camera, occ, pts, nrm, np.asarray(q["enu"], float), q["gimbal_yaw_deg"], q["gimbal_pitch_deg"])
        return cache[i]

    as_planned = (covered(np.min(np.vstack([planned_view(i).gsd for i in range(len(plan_photos))]), axis=0), asked)
                  if plan_photos else np.zeros(len(pts), bool))

    # coverage per face and overall: the check on the asked part (the heights the band lets the camera photograph
    # at the asked GSD: asked_parts, the planner's own figure), the whole structure's share beside it
    cov_faces, unphotographed, unasked = [], [], []
    for k, f in enumerate(faces):
        whole = face_of == k
        sel = whole & in_asked
        g, cov, seen = best[sel], ok[sel], np.isfinite(best[sel])
        entry = {"target": f.target, "face": f.face, "area_m2": round(float(sel.sum() * f.cell_m2), 3),
                 "covered_share": float(cov.mean()) if len(cov) else None,
                 "seen_share": float(seen.mean()) if len(seen) else None,
                 "as_planned_share": float(as_planned[sel].mean()) if sel.any() else None,
                 "whole": {"area_m2": round(float(whole.sum() * f.cell_m2), 3), "covered_share": float(ok[whole].mean()),
                           "as_planned_share": float(as_planned[whole].mean())},
                 "gsd_cm_px": {"best": float(g[seen].min()) if seen.any() else None,
                               "median": float(np.median(g[seen])) if seen.any() else None,
                               "worst_covered": float(g[cov].max()) if cov.any() else None}}
        cov_faces.append(entry)
        if len(cov) and cov.mean() < 1.0:
            unphotographed += _bands(f, ~ok[whole] & in_asked[whole])
        out_of = ~in_asked[whole]
        if out_of.any():
            unasked.append(_unasked(f, out_of, ok[whole], asked_of.get(f.target)))
    asked_faces = [f for f in cov_faces if f["covered_share"] is not None]
    total = sum(f["area_m2"] for f in asked_faces)
    whole_total = sum(f["whole"]["area_m2"] for f in cov_faces)
    report["coverage"] = {
        "overall_share": sum(f["area_m2"] * f["covered_share"] for f in asked_faces) / total if total else 0.0,
        "area_m2": total,
        "as_planned_share": sum(f["area_m2"] * f["as_planned_share"] for f in asked_faces) / total if total else 0.0,
        "whole": {"what": "every face of every target from the ground to its top, the unasked part too: information, "
                          "not a check",
                  "covered_share": sum(f["whole"]["area_m2"] * f["whole"]["covered_share"] for f in cov_faces) / whole_total
                  if whole_total else 0.0,
                  "area_m2": whole_total,
                  "as_planned_share": sum(f["whole"]["area_m2"] * f["whole"]["as_planned_share"] for f in cov_faces) / whole_total
                  if whole_total else 0.0},
        "asked": [{"target": t["name"], "height_m": t.get("height_m"), "faces_asked_m": list(asked_of[t["name"]]),
                   "roof": bool(t.get("roof"))} for t in insp["targets"]],
        "asked_from": asked_why or "plan.json (inspection.targets[].faces_asked_m, the planner's)",
        "faces": cov_faces,
        "targets": [{"target": name, "covered_share": _share(cov_faces, name),
                     "whole_covered_share": _share(cov_faces, name, whole=True)}
                    for name in dict.fromkeys(f.target for f in faces)],
        "unphotographed": unphotographed,
        "unasked": unasked,
    }

    # photos: planned / taken / matched, per photo errors
    matched = []
    rows = []
    for j, p in enumerate(photos):
        i = plan_of.get(j)
        row = {"log_index": j, "message": p.message, "image": p.image, "t_s": p.t,
               "enu": [round(float(x), 4) for x in p.position],
               **({"truth_enu": [round(float(x), 4) for x in p.truth]} if p.truth is not None else {}),
               "vehicle_yaw_deg": p.vehicle_rpy[2], "camera_yaw_deg": p.yaw, "camera_pitch_deg": p.pitch,
               "pointing": {"yaw": p.yaw_from, "pitch": p.pitch_from},
               "footprint": _footprint_entry(drawn[j], views[j], face_of, faces, step)}
        if i is not None:
            q = planned[i]
            judged = p.judged if measured_on == "truth" else p.position
            pos_err = float(np.linalg.norm(judged - np.asarray(q["enu"], float)))
            point_err = angle_between_deg(axis(q["gimbal_yaw_deg"], q["gimbal_pitch_deg"]), axis(p.yaw, p.pitch))
            row.update(planned_index=i, target=q["target"], face=q["face"], layer=q["layer"], position_error_m=pos_err,
                       **({"position_error_estimate_m": float(np.linalg.norm(p.position - np.asarray(q["enu"], float)))}
                          if measured_on == "truth" else {}),
                       pointing_error_deg=point_err, pointing_commanded=not p.pitch_from.startswith(MEASURED_FROM),
                       expected_gsd_cm_px=q["expected_gsd_cm_px"])
            matched.append((i, pos_err, point_err))
        rows.append(row)
    missing = [i for i in range(len(planned)) if i not in {m[0] for m in matched}]
    extra = [j for j in range(len(photos)) if j not in plan_of]
    pos = [m[1] for m in matched]
    ang = [m[2] for m in matched]
    report["photos"] = {
        "planned": len(insp.get("photos") or []), "taken": len(photos), "matched": len(matched),
        "judged_against_plan": bool(match),
        **({} if match else {"not_matched_why": why_unmatched or "not matched"}),
        "missing": [{"planned_index": i, "what": _label(planned[i]), "waypoint": planned[i]["waypoint"]} for i in missing],
        "extra": [{"log_index": j, "t_s": photos[j].t} for j in extra] if planned else [],
        "position_error_m": stats(pos), "pointing_error_deg": stats(ang),
        "list": rows,
    }
    overlap = (_overlaps(planned, plan_of, views, drawn, face_of, faces, planned_view, {"front": front, "side": side},
                         (camera, occ, {t["name"]: t for t in insp["targets"]}, step, z_top)) if planned else None)
    report["overlap"] = overlap
    report["checks"] = _checks(report, planned, matched, overlap, front, side, match)
    report["passed"] = all(c["passed"] for c in report["checks"])
    report["notes"] = _notes(report, photos, held, match, why_unmatched)
    cov = report["coverage"]
    if asked_why:
        report["notes"].append(asked_why)
    if plan_photos and cov["as_planned_share"] < COVERED_SHARE:
        report["notes"].append(f"the plan's own photos, taken exactly as planned, cover {100 * cov['as_planned_share']:.1f} % "
                               f"by these definitions: below {100 * COVERED_SHARE:g} % whatever the flight")
    report["log"]["time"] = ("t_s: the log's clock, seconds since its mission start" +
                             (f"; the run's flight_time is t_s + {time_shift_s:.3f} s" if time_shift_s else ""))
    return Judgement(report, faces, best, drawn, planned, asked, time_shift_s, in_asked, asked_of)


def _share(cov_faces, name, whole: bool = False) -> float | None:
    fs = [f["whole"] if whole else f for f in cov_faces if f["target"] == name]
    fs = [f for f in fs if f["covered_share"] is not None]
    a = sum(f["area_m2"] for f in fs)
    return sum(f["area_m2"] * f["covered_share"] for f in fs) / a if a else None


UNASKED_WHY = "beyond what the camera can photograph at the asked GSD from inside the altitude band"


def _unasked(f: Face, out_of: np.ndarray, ok: np.ndarray, asked) -> dict:
    """The part of a face outside the asked heights: its height ranges (below the bottom, above the top), area and
    the share of it the photos covered anyway (information)."""
    lo, hi = asked if asked is not None else (0.0, f.height_m)
    ranges = ([[0.0, round(lo, 2)]] if lo > 1e-9 else []) + ([[round(hi, 2), round(f.height_m, 2)]] if hi < f.height_m - 1e-9 else [])
    return {"target": f.target, "face": f.face, "height_m": ranges, "area_m2": round(float(out_of.sum() * f.cell_m2), 3),
            "covered_share": float(ok[out_of].mean()), "why": f"{unasked_where(ranges)}: {UNASKED_WHY}"}


def unasked_where(ranges) -> str:
    """An unasked part's height ranges ([[0, bottom]] and/or [[top, height]]) in words: 'below B m and above T m'."""
    return " and ".join(f"below {b:.2f} m" if a == 0.0 else f"above {a:.2f} m" for a, b in ranges)


def _bands(f: Face, uncovered: np.ndarray) -> list[dict]:
    """The parts of a face nobody photographed at the asked GSD: runs of grid rows (heights up a wall or a
    cylinder; across a roof) with more than ROW_UNCOVERED of their points uncovered, each with its extent along."""
    rows, cols = f.shape
    out = []
    counts = np.bincount(f.row, minlength=rows)
    bad = np.bincount(f.row[uncovered], minlength=rows)
    share = np.where(counts > 0, bad / np.maximum(counts, 1), 0.0)
    run = None
    for r in range(rows + 1):
        on = r < rows and share[r] > ROW_UNCOVERED
        if on and run is None:
            run = r
        if not on and run is not None:
            sel = uncovered & (f.row >= run) & (f.row < r)
            vs = f.v[(f.row >= run) & (f.row < r)]
            dv = (vs.max() - vs.min()) / max(1, r - run - 1) if r - run > 1 else 0.0
            half = 0.5 * (f.height_m / rows if f.kind != "roof" else (dv or 0.0))
            cols_bad = np.unique(f.col[sel])
            splits = np.nonzero(np.diff(cols_bad) > 1)[0] + 1
            du = (f.u.max() - f.u.min()) / max(1, cols - 1) if cols > 1 else 0.0
            umin = f.u.min() - 0.5 * du
            runs = [[round(max(0.0, umin + g[0] * du), 2) + 0.0, round(umin + (g[-1] + 1) * du, 2)]
                    for g in np.split(cols_bad, splits)]
            entry = {"target": f.target, "face": f.face,
                     "uncovered_share": float(sel.sum() / max(1, ((f.row >= run) & (f.row < r)).sum())),
                     "along_m": [round(max(0.0, float(f.u[sel].min()) - half), 2) + 0.0, round(float(f.u[sel].max()) + half, 2)],
                     "along_runs_m": runs[:MAX_RUNS], **({"more_runs": len(runs) - MAX_RUNS} if len(runs) > MAX_RUNS else {})}
            if f.kind == "roof":
                entry["across_m"] = [round(float(vs.min()) - half, 2), round(float(vs.max()) + half, 2)]
            else:
                step = f.height_m / rows
                entry["height_m"] = [round(run * step, 2), round(r * step, 2)]
            out.append(entry)
            run = None
    return out


def _footprint_entry(d: dict, view: View, face_of, faces, step) -> dict:
    seen = view.seen
    on = {}
    for k in np.unique(face_of[seen]):
        f = faces[int(k)]
        g = view.gsd[seen & (face_of == k)]
        on[f"{f.target} {f.face}"] = {"area_m2": round(float(len(g) * f.cell_m2), 3), "gsd_cm_px_min": float(g.min()),
                                      "gsd_cm_px_median": float(np.median(g))}
    hit = d["centre_hit"]
    return {"centre_on": None if hit is None else f"{hit[0]} {hit[1]}".strip(), "centre_distance_m": d["centre_distance"],
            "gsd_cm_px_centre": float(np.min(view.gsd[seen])) if seen.any() else None,
            "seen_area_m2": round(sum(v["area_m2"] for v in on.values()), 3), "faces": on}


def _one_moved(a, b, d: float) -> list[tuple]:
    """The pair of poses a, b ((position, yaw, pitch, roll)) with one of them moved ``d`` along an axis (east, north,
    up, either way): the flight errors the planner allows (surface.FLIGHT_POSITION_M), one photo at a time."""
    out = []
    for axis_ in np.vstack([np.eye(3), -np.eye(3)]) * d:
        out.append(((np.asarray(a[0], float) + axis_, *a[1:]), b))
        out.append((a, (np.asarray(b[0], float) + axis_, *b[1:])))
    return out


def _overlaps(planned, plan_of, views, drawn, face_of, faces, planned_view, asked: dict, geometry) -> dict:
    """Front and side overlap of the planned neighbours (surface.neighbour_pairs: by where their frames fall on the
    face, not by the planned order), from the photos taken for them
    (either missing: not measured, and counted), beside the overlap the planned photos themselves give the pair,
    both measured on the pair's own grid (surface.pair_overlaps: the pair's footprints' region of its face, at a
    step from the smaller footprint), as the planner's coverage measures it (mstlbo.inspection.coverage.
    plan_overlaps): a pair must overlap the asked overlap, or the plan's own where that is less (two photos either
    side of a part a tree hides from every position, placed so by the plan), less OVERLAP_SLACK or the most one of
    the planned photos moved FLIGHT_POSITION_M would lose (``flight_allowance_loss``), where more. ``geometry``:
    (camera, occluders, the plan's targets by name, the shared grid's step, z_top)."""
    camera, occ, by_name, step, z_top = geometry
    taken = {i: j for j, i in plan_of.items()}
    index = {(f.target, f.face): k for k, f in enumerate(faces)}

    def pose_taken(j):
        d = drawn[j]
        return d["position"], d["yaw"], d["pitch"], d["roll"]

    def pose_planned(n):
        q = planned[n]
        return np.asarray(q["enu"], float), q["gimbal_yaw_deg"], q["gimbal_pitch_deg"], 0.0

    out = {"front": [], "side": [], "not_measured": 0}
    for kind, i, k in neighbour_pairs(planned, list(by_name.values()), camera, z_top):
        if i not in taken or k not in taken:
            out["not_measured"] += 1
            continue
        fi = index.get((planned[i]["target"], planned[i]["face"]), -1)  # the pair's own face
        if fi < 0:
            share = as_planned = loss = 0.0
            cell = None
        else:
            on = face_of == fi
            f = faces[fi]
            seen = [planned_view(i).seen[on], planned_view(k).seen[on], views[taken[i]].seen[on], views[taken[k]].seen[on]]
            pa, pk = pose_planned(i), pose_planned(k)
            moved = _one_moved(pa, pk, FLIGHT_POSITION_M)
            (as_planned, share, *off), cell = pair_overlaps(
                camera, occ, by_name[f.target], f, step, z_top, seen + seen[:2] * len(moved),
                [(pa, pk), (pose_taken(taken[i]), pose_taken(taken[k])), *moved])
            loss = max(0.0, as_planned - min(off))
        need = max(0.0, min(asked[kind], as_planned) - max(OVERLAP_SLACK, loss))
        out[kind].append({"planned": [i, k], "what": _label(planned[i]), "share": share, "as_planned": as_planned,
                          "flight_allowance_loss": round(loss, 4), "required": need,
                          "grid_m": None if cell is None else round(cell, 4)})
    for kind in ("front", "side"):
        got = out[kind]
        vals = [p["share"] for p in got]
        out[kind] = {"pairs": len(got), "min": min(vals) if vals else None,
                     "median": float(np.median(vals)) if vals else None,
                     "least": min(got, key=lambda p: p["share"]) if got else None,
                     "worst": min((p for p in got if p["required"] > 0), key=lambda p: p["share"] - p["required"], default=None),
                     "below_required": [p for p in got if p["share"] < p["required"]],
                     "planned_below_asked": sum(1 for p in got if p["as_planned"] < asked[kind] - 1e-9),
                     "list": got}
    return out


def _checks(r: dict, planned, matched, overlap, front, side, match) -> list[dict]:
    cov = r["coverage"]
    judged = [f for f in cov["faces"] if f["covered_share"] is not None]
    worst = min(judged, key=lambda f: f["covered_share"]) if judged else None
    checks = [("inspection_coverage", cov["overall_share"] >= COVERED_SHARE, cov["overall_share"], COVERED_SHARE,
               f"share of the asked faces' area covered at the asked GSD (x {GSD_TOLERANCE:g})"
               + (f"; least: {worst['target']} {worst['face']} {100 * worst['covered_share']:.1f} %" if worst else "")
               + (f"; the whole structure {100 * cov['whole']['covered_share']:.1f} % (not asked: "
                  + ", ".join(f"{u['target']} {u['face']} {unasked_where(u['height_m'])}" for u in cov["unasked"]) + ")"
                  if cov["unasked"] else ""))]
    if match and planned:
        ph = r["photos"]
        miss = ph["missing"]
        names = ", ".join(f"photo {m['planned_index']} ({m['what']})" for m in miss[:5])
        more = f" and {len(miss) - 5} more" if len(miss) > 5 else ""
        checks.append(("inspection_photos_taken", not miss, ph["matched"], ph["planned"],
                       "every planned photo taken" + (f"; missing: {names}{more}" if miss else "")))
        if matched:
            i, e, _ = max(matched, key=lambda m: m[1])
            checks.append(("inspection_position", e <= MAX_POSITION_ERROR_M, e, MAX_POSITION_ERROR_M,
                           f"largest photo position error: photo {i} ({_label(planned[i])})"))
            i, _, a = max(matched, key=lambda m: m[2])
            checks.append(("inspection_pointing", a <= MAX_POINTING_ERROR_DEG, a, MAX_POINTING_ERROR_DEG,
                           f"largest camera-axis error (degrees): photo {i} ({_label(planned[i])})"))
        for kind, asked in (("front", front), ("side", side)):
            worst = overlap[kind]["worst"] if overlap else None
            if worst is not None:
                checks.append((f"inspection_{kind}_overlap", worst["share"] >= worst["required"], worst["share"],
                               worst["required"], f"the {kind} neighbours with the least overlap over what they need: photos "
                               f"{worst['planned'][0]} and {worst['planned'][1]} ({worst['what']}); each pair needs the asked "
                               f"{100 * asked:g} % (or the plan's own, where less) less {100 * OVERLAP_SLACK:g} points "
                               f"(or what one photo {FLIGHT_POSITION_M:g} m off costs it, where more)"))
    return [{"name": n, "passed": bool(ok), "value": v, "limit": lim, "what": what} for n, ok, v, lim, what in checks]


def _notes(r, photos, held, match, why) -> list[str]:
    out = []
    if not photos:
        out.append("the log holds no CAM or TRIG record: no photo was recorded")
    if not match:
        out.append(f"the log's photos are not matched to the plan's ({why}): coverage and GSD only")
    if photos and not held["mount"]:
        out.append("the log holds no mount record (MNT): each photo's camera yaw is the vehicle's, its pitch "
                   + ("the tilt servo's output (what the mount drove it to, not measured)" if held.get("servo") else "the commanded one"))
    commanded = sum(1 for p in photos if p.pitch_from and not p.pitch_from.startswith(MEASURED_FROM))
    if held["mount"] and commanded:
        out.append(f"{commanded} photo(s) had no {held['mount']} record within {MOUNT_NEAR_S:g} s: their pitch is the commanded one")
    return out


# ---------------------------------------------------------------- into the report

def attach(analysis, judgement: Judgement) -> None:
    """The judgement into an Analysis: report.json's ``inspection`` object, its checks among the report's (a failed
    one fails the analysis as the others do)."""
    r = analysis.report
    r["inspection"] = judgement.report
    r["checks"] = [c for c in r["checks"] if not c["name"].startswith("inspection_")] + judgement.report["checks"]
    r["failed_checks"] = [c["name"] for c in r["checks"] if not c["passed"]]
    r["passed"] = not r["failed_checks"]
    analysis.inspection = judgement
