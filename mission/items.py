"""The mission as the vehicle gets it: MAVLink MISSION_ITEM_INT items for a planned path, built once.

Everything else derives from these items: the upload (mission.vehicle.upload), mission.waypoints
(:func:`to_wpl`), run.json's mission layout (:func:`waypoint_seqs`) and the analysis's measured window.
Plain data and arithmetic: no MAVLink library is imported here, so every layer may use it.

seq 0 is a home placeholder (ArduPilot keeps its own home there and returns that on download),
seq 1 NAV_TAKEOFF to the first planned altitude, seq 2 DO_CHANGE_SPEED, seq 3 a NAV_WAYPOINT at the
start at that altitude held for START_HOLD_S (the plan's first point: ArduCopter 3.5 and 3.6 complete
NAV_TAKEOFF about WPNAV_RADIUS below its altitude and would cut towards the next point while still
climbing), then a NAV_WAYPOINT for each planned point after the start (the goal included), then the
end action: NAV_LAND at the goal, NAV_LOITER_UNLIM at the goal, or NAV_RETURN_TO_LAUNCH. Missions
uploaded before the start item existed (run.json files of older runs, their logs) have no seq-3 start:
:func:`start_seq` and :func:`waypoint_seqs` read either layout. Latitude and longitude are integers in
1e-7 degrees (x, y); z is metres above home in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

# MAV_FRAME
FRAME_GLOBAL, FRAME_MISSION, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT = 0, 2, 3, 5, 6
FRAME_GLOBAL_TERRAIN_ALT, FRAME_GLOBAL_TERRAIN_ALT_INT = 10, 11
# ArduPilot stores the frame as a flag and answers downloads with the plain frame numbers.
# A mission item read from a log that does not record its frame (ArduCopter 3.5's CMD): compare() skips it.
FRAME_NOT_LOGGED = -1
SAME_FRAME = {FRAME_GLOBAL_INT: FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT_INT: FRAME_GLOBAL_RELATIVE_ALT,
              FRAME_GLOBAL_TERRAIN_ALT_INT: FRAME_GLOBAL_TERRAIN_ALT}
# MAV_CMD
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF = 16, 17, 20, 21, 22
DO_CHANGE_SPEED = 178
# An inspection's photo items (build_mission's ``photos``; see PHOTO_ITEMS below).
CONDITION_YAW, DO_SET_ROI, DO_DIGICAM_CONTROL, DO_MOUNT_CONTROL, DO_GIMBAL_MANAGER_PITCHYAW = 115, 201, 203, 205, 1000
DO_SET_ROI_LOCATION, DO_DIGICAM_CONFIGURE = 195, 202  # what other ground stations' missions may hold
MOUNT_MODE_MAVLINK_TARGETING = 2  # DO_MOUNT_CONTROL's param7: angles from this command
GIMBAL_MANAGER_FLAGS_NEUTRAL = 8  # DO_GIMBAL_MANAGER_PITCHYAW's param5 bit: the mount to its neutral angles
SHOOT = 1  # DO_DIGICAM_CONTROL's param5 (shooting command): one photo
FENCE_POLYGON_VERTEX_INCLUSION = 5001
NAV_COMMANDS_WITH_POSITION = {NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LAND}
# The end action each closing command stands for (build_mission's ``end``, read back from a mission).
END_OF = {NAV_LAND: "land", NAV_LOITER_UNLIM: "loiter", NAV_RETURN_TO_LAUNCH: "rtl"}
COMMAND_NAMES = {NAV_WAYPOINT: "NAV_WAYPOINT", NAV_LOITER_UNLIM: "NAV_LOITER_UNLIM", NAV_RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH",
                 NAV_LAND: "NAV_LAND", NAV_TAKEOFF: "NAV_TAKEOFF", DO_CHANGE_SPEED: "DO_CHANGE_SPEED",
                 FENCE_POLYGON_VERTEX_INCLUSION: "NAV_FENCE_POLYGON_VERTEX_INCLUSION", CONDITION_YAW: "CONDITION_YAW",
                 DO_DIGICAM_CONTROL: "DO_DIGICAM_CONTROL", DO_SET_ROI: "DO_SET_ROI", DO_MOUNT_CONTROL: "DO_MOUNT_CONTROL",
                 DO_GIMBAL_MANAGER_PITCHYAW: "DO_GIMBAL_MANAGER_PITCHYAW"}
MISSION_TYPE_MISSION, MISSION_TYPE_FENCE = 0, 1
# ArduCopter's custom modes (a HEARTBEAT's custom_mode, a log's MODE record): the vehicle layer names
# the modes it sees with them, the analysis the modes a log recorded.
COPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 7: "CIRCLE",
                9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE", 18: "THROW",
                19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG",
                25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL", 28: "TURTLE"}
SPEED_TYPE_GROUND = 1
END_ACTIONS = ("land", "loiter", "rtl")
DEFAULT_SPEED_M_S = 5.0
DEFAULT_END = "land"
# The start item's hold (NAV_WAYPOINT param1, whole seconds in ArduCopter): a waypoint with a hold is not a
# "fast" one, so the vehicle must come within WPNAV_RADIUS of the start at altitude and then holds the
# point itself this long before it leaves for the first leg (3.5/3.6: where NAV_TAKEOFF ended 2 m low).
START_HOLD_S = 1.0
# A photo's hold at its point (NAV_WAYPOINT param1, whole seconds): the vehicle turns to the photo's heading
# on its way there or while it holds (CONDITION_YAW at the default 60 deg/s slew: half a turn in 3 s) and settles
# on the point (the hold's timer starts within WPNAV_RADIUS of it). The photo is taken as the hold ends.
PHOTO_HOLD_S = 4.0
# The hold after a target's last photo, during which the mount goes back to level (see PHOTO_ITEMS).
SCAN_END_HOLD_S = 1.0
# An inspection's scans (plan.json's inspection.legs of kind "scan": their photos, layers, corners and detours round
# trees) are flown at this ground speed, the transits at the mission's (build_mission's ``scans``): a DO_CHANGE_SPEED
# as the leg into the scan's first point begins, another with the mission's speed as the transit after the scan
# begins. Issue 31: 4.0.7
# SITL cut the pass-through corners of the detours round trees by 0.8 m at 4.2-4.5 m/s, more than the 0.5 m flight
# allowance (truth 0.66 m from a tree, margin 1 m); V4.7.0-dev stayed within. The same scene's scans at 2 m/s came
# 1.01 m from a tree (a photo's stop overshot 0.4 m), at 1.5 m/s 1.18 m (docs/inspection.md). Every generation flown
# keeps the item (3.5.4 commands_logic.cpp, 3.6.12-4.7 mode_auto.cpp do_change_speed: param2 > 0 m/s is the new
# horizontal speed for param1 0 or 1, 4.0 on also 2 climb / 3 descent; a param2 of 0 or below changes nothing, -1 and
# -2 included, whatever MAVLink says they mean; it holds for the legs after it: 3.5/3.6 write it into WPNAV_SPEED's
# value in memory, 4.0 keeps it until AUTO starts again, 4.7 starts each leg with it: desired_speed_override).
SCAN_SPEED_M_S = 1.5
# The most mission items ArduCopter keeps: MISSION_COUNT's count, seq 0 (home) included, which GCS_Common's
# handle_mission_count (3.5, 3.6) and MissionItemProtocol::handle_mission_count (4.x) refuse with NO_SPACE above
# AP_Mission::num_commands_max(), (mission bytes - 4) // 15 (4 bytes of header, 15 per item). The mission bytes are
# the StorageMission areas of StorageManager's copter layout (Copter's own, 2422 bytes in the first 4 KB; other
# vehicles' 2506), as many as STORAGE_NUM_AREAS (by HAL_STORAGE_SIZE) takes:
#   16 KB, 3.5.4 / 3.6.12 (13 / 14 areas: a Pixhawk 1's FRAM, their SITL):   2422 + 2132 + 6228 = 10782 -> 718
#   16 KB, 4.0 - 4.7 (15 areas: 4.7 SITL's flash storage, H7 boards):       2422 + 2132 + 5204 =  9758 -> 650
#   32 KB, 4.0 - 4.7 (19 areas in 4.0.7, 18 in 4.7: 4.0.7 SITL, F7 boards): 9758 + 9842         = 19600 -> 1306
#   15 KB, 3.6 - 4.7 (11 or 12 areas: F4 boards with their storage in flash): 2422 + 2132          =  4554 -> 303
# So the limit is the vehicle's (its board and generation; 4.x can keep the mission on an SD card, BRD_SD_MISSION,
# and keep more), not the firmware's: above MISSION_ITEMS_MOST no vehicle we know keeps the mission and it is
# refused before anything is sent; above MISSION_ITEMS_WARN a 16 KB board refuses it at upload (mission.vehicle.
# upload's MissionTooLarge says the vehicle's own N), and the planner warns.
MISSION_ITEMS_MOST = 1306
MISSION_ITEMS_WARN = 650  # the 16 KB boards of 4.x (4.7 SITL's own storage); the 15 KB ones' 303 is named, not warned


def mission_size_warning(count: int) -> str | None:
    """The warning for a mission of ``count`` items (seq 0 included) above MISSION_ITEMS_WARN, else None."""
    if count <= MISSION_ITEMS_WARN:
        return None
    return (f"the mission is {count} items: a board with 16 KB of storage keeps 650 on 4.x, 718 on 3.5/3.6, one with "
            f"15 KB 303, one with 32 KB 1306, more with BRD_SD_MISSION (4.1 on): the upload fails where this vehicle keeps "
            "fewer")


def mission_size_refusal(count: int, photos: int) -> str | None:
    """Why a mission of ``count`` items cannot be flown (above MISSION_ITEMS_MOST), else None."""
    if count <= MISSION_ITEMS_MOST:
        return None
    return (f"the mission would be {count} items ({photos} photos), more than any ArduCopter we know keeps "
            f"({MISSION_ITEMS_MOST}: 4.x with 32 KB of storage): plan fewer photos (a coarser --gsd, less --overlap, "
            "fewer targets)")
# Which gimbal item points the camera (build_mission's ``mount``): DO_MOUNT_CONTROL, which every generation has,
# or 4.3's gimbal manager item (see PHOTO_ITEMS).
# A third, "roi", for 4.0.7: its AP_Mission panics in SITL on DO_MOUNT_CONTROL (Mission_Command::type() has no
# name for 205: "Mission command with ID 205 has no string", AP_HAL::panic in SITL builds; a board gets "?").
MOUNTS = ("mount_control", "gimbal_manager", "roi")
# DO_SET_ROI's point: this far along the camera's axis, so that the vehicle's own position error (a few tenths of a
# metre) moves the mount's angle to it by a few tenths of a degree at most (0.3 m / 100 m: 0.17 degrees).
ROI_DISTANCE_M = 100.0
M_PER_DEG_LAT = 111_320.0
DEFAULT_MOUNT = "gimbal_manager"
WPL_HEADER = "QGC WPL 110"


@dataclass(frozen=True)
class Item:
    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0  # latitude, 1e-7 degrees
    y: int = 0  # longitude, 1e-7 degrees
    z: float = 0.0  # metres (above home for the relative frame)
    current: int = 0
    autocontinue: int = 1
    mission_type: int = MISSION_TYPE_MISSION

    @property
    def name(self) -> str:
        return COMMAND_NAMES.get(self.command, str(self.command))

    def to_dict(self) -> dict:
        return {"name": self.name, **asdict(self)}


def e7(deg: float) -> int:
    return int(round(deg * 1e7))


PHOTO_ITEMS = """
An inspection's photo (plan.json's inspection.photos: its ``waypoint``, ``gimbal_pitch_deg``, ``gimbal_yaw_deg``) is

    mount   DO_MOUNT_CONTROL (pitch, roll 0, yaw 0; param7 MAVLINK_TARGETING)  or  DO_GIMBAL_MANAGER_PITCHYAW
            (pitch, yaw 0, rates 0, flags 0, primary gimbal)  or  DO_SET_ROI (a point on the camera's axis);
            only where it differs from the mount item last commanded (none yet, or the scan levelled since)
    yaw     CONDITION_YAW (the photo's gimbal yaw as an absolute heading, default rate, shortest way)
    hold    NAV_WAYPOINT at the photo's waypoint, held PHOTO_HOLD_S: for the first photo there the waypoint's own
            NAV_WAYPOINT (the flight to it), for the next ones the same point again
    shoot   DO_DIGICAM_CONTROL (param5 1: one photo)

and a target's last photo is followed by ``level`` (the mount item at pitch 0, the gimbal manager's NEUTRAL
flag, or ROI none) and a NAV_WAYPOINT at the same point held SCAN_END_HOLD_S. A scan's legs fly at SCAN_SPEED_M_S
(a DO_CHANGE_SPEED after the items of the waypoint before its first, the mission's speed again after its last's). A layer's photos share their pitch,
so on DO_MOUNT_CONTROL and the gimbal manager a layer takes one mount item; an ROI's point moves with the yaw and
the waypoint (it sets the mount's yaw and the vehicle's too), so there only a photo at the same point and angles
as the last skips it. Before 2026-12-25 (issue 31's yard: 127 photos, 710 items, refused by 4.7 SITL) every photo
had its mount item and its waypoint a NAV_WAYPOINT of its own before the hold: 4 or 5 items a photo where now 3
or 4. Why so, from ArduCopter's source (3.5.4, 3.6.12, 4.0.7, 4.7.0-dev: AP_Mission.cpp, ArduCopter/
commands_logic.cpp or mode_auto.cpp), flown in SITL (tests/test_inspection_sitl.py on 4.7.0-dev, 4.0.7 and 3.5.4;
the yard of docs/inspection.md on 4.7.0-dev and 4.0.7):

- AP_Mission runs the DO items after a NAV item once that NAV item completes: advance_current_nav_cmd starts
  the first of them, then the next NAV item in the same pass, and the rest one per update while that NAV item
  runs (a conditional one, CONDITION_YAW, holds back those after it until it is done; the next NAV item's
  completion drops any not yet run). So a photo's mount and yaw items run as the flight to its held waypoint
  begins (the previous photo's shutter first, as its hold ends), and the shutter as the hold ends, before the
  vehicle has moved off the point.
- Copter ignores NAV_WAYPOINT's yaw, and each NAV_WAYPOINT's start (wp_start, auto_wp_start in 3.5) puts the
  yaw back to its default (WP_YAW_BEHAVIOR) unless an ROI is set: the first DO item starts before the NAV item
  that follows it, so a heading set then is lost. CONDITION_YAW's verify_yaw sets the fixed heading's mode
  again on every update until the vehicle is within 2 degrees of it (all four trees), so it wins over the
  hold's start whichever runs first, turns the vehicle during the flight to the point, and the heading stays
  while the hold flies (nothing changes the auto yaw mode within a NAV item) until the next NAV item starts.
  The hold's timer starts within WPNAV_RADIUS of the point, so the photo is taken PHOTO_HOLD_S after arrival,
  settled and turned, as before. The next leg's NAV_WAYPOINT gives the transit its default yaw back.
- The mount item comes first because on a mount without a yaw axis (the Solo's, our SITL gimbal) Copter
  turns the vehicle for it too: 3.6 and 4.0's do_mount_control sets a fixed heading of param3, 4.7's an
  offset of param3 from the yaw demand; CONDITION_YAW after it decides the heading. 3.5's only moves the
  mount. 4.7's gimbal manager item (AP_Mission::start_command_do_gimbal_manager_pitchyaw) moves only the
  mount, so it is what a generation that has it gets (``mount``: firmware feature gimbal_manager).
- 4.0.7 SITL cannot take DO_MOUNT_CONTROL (see MOUNTS) and has no gimbal manager item, so there (``mount``
  "roi") the mount item is DO_SET_ROI at the point ROI_DISTANCE_M along the camera's axis: the mount points at
  it (GPS_POINT), and the ROI's yaw mode lets the hold start without touching the yaw; CONDITION_YAW then sets
  the heading. The scan's end is DO_SET_ROI with no position (ROI none): the mount to its default mode and the
  yaw to its default.
- The level item would set the heading of a whole transit leg if it ran while that leg flew (3.6-4.7's
  do_mount_control above), so it runs during a hold of its own at the last photo's point, and the transit's
  NAV_WAYPOINT that follows gives the default yaw back.
"""


def build_mission(waypoints: list[dict], speed: float | None = None, end: str = DEFAULT_END,
                  start_item: bool = True, photos=(), mount: str = DEFAULT_MOUNT, fewer: bool = True,
                  scans=(), scan_speed: float = SCAN_SPEED_M_S) -> list[Item]:
    """Items for a path given as [{'lat', 'lon', 'alt'}] from the start to the goal (alt above home), at
    ``speed`` m/s (None: DEFAULT_SPEED_M_S). ``start_item`` False: the layout before the start item (what
    older runs uploaded; the analysis of their logs compares against it). ``photos``: an inspection's
    photos (plan.json's inspection.photos), each taken at its ``waypoint`` with the items PHOTO_ITEMS
    describes, the camera pointed with ``mount`` (one of MOUNTS); ``fewer`` False: the photo items as uploaded
    before 2026-12-25 (each photo its own mount item, its waypoint's NAV_WAYPOINT before the first hold), what the
    logs of older runs hold. ``scans``: the waypoint ranges (first, last) flown at ``scan_speed`` where that is
    below ``speed`` (:func:`scan_ranges`; SCAN_SPEED_M_S)."""
    speed = DEFAULT_SPEED_M_S if speed is None else speed
    if len(waypoints) < 2:
        raise ValueError("a mission needs at least the start and the goal")
    if end not in END_ACTIONS:
        raise ValueError(f"end action must be one of {END_ACTIONS}, got {end!r}")
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be a positive number of m/s, got {speed}")
    start, goal = waypoints[0], waypoints[-1]
    rel = FRAME_GLOBAL_RELATIVE_ALT_INT
    # The home placeholder: the start on the ground. current=1 because MAVSDK wants exactly one.
    items = [Item(0, FRAME_GLOBAL_INT, NAV_WAYPOINT, x=e7(start["lat"]), y=e7(start["lon"]), z=0.0, current=1)]
    # Copter takes off straight up where it stands (lat/lon 0: here); the home check makes that the start.
    items.append(Item(1, rel, NAV_TAKEOFF, z=float(start["alt"])))
    _change_speed(items, speed)  # seq 2: the mission's speed
    at = _photos_by_waypoint(photos, len(waypoints), mount)
    speed_after = _scan_speeds(scans, len(waypoints), speed, scan_speed)
    pointed = [None]  # the mount item last commanded (see _add_photo); None: none yet, or levelled since
    if start_item:  # the plan's first point, at altitude: every generation is there before the first leg
        items.append(Item(3, rel, NAV_WAYPOINT, param1=START_HOLD_S, x=e7(start["lat"]), y=e7(start["lon"]),
                          z=float(start["alt"])))
        for p, last in at.get(0, ()):
            _add_photo(items, start, p, last, mount, pointed)
        _change_speed(items, speed_after.get(0))
    for k, w in enumerate(waypoints[1:], start=1):
        photos_here = at.get(k, ())
        if not photos_here or not fewer:
            items.append(Item(len(items), rel, NAV_WAYPOINT, x=e7(w["lat"]), y=e7(w["lon"]), z=float(w["alt"])))
        for p, last in photos_here:  # the first photo's hold is the waypoint's own NAV_WAYPOINT (PHOTO_ITEMS)
            _add_photo(items, w, p, last, mount, pointed if fewer else [None])
        _change_speed(items, speed_after.get(k))
    if end == "land":
        # param4 = 1: ArduPilot stores NAV_LAND's param4 as a direction flag and returns +-1 (it
        # means nothing to a copter); 1 is what comes back for "not counter-clockwise".
        items.append(Item(len(items), rel, NAV_LAND, param4=1.0, x=e7(goal["lat"]), y=e7(goal["lon"]), z=0.0))
    elif end == "loiter":
        items.append(Item(len(items), rel, NAV_LOITER_UNLIM, x=e7(goal["lat"]), y=e7(goal["lon"]), z=float(goal["alt"])))
    else:
        items.append(Item(len(items), FRAME_MISSION, NAV_RETURN_TO_LAUNCH))
    return items


class ScanError(ValueError):
    """A scan of plan.json's inspection.legs that is not a part of the path (build_mission, scan_ranges)."""


def scan_ranges(inspection: dict | None) -> list[tuple[int, int]]:
    """The (first, last) waypoints of each scan of plan.json's ``inspection`` (its legs of kind "scan"); none for a
    plain plan or one planned before the legs were recorded."""
    scans = [leg for leg in (inspection or {}).get("legs", ()) if isinstance(leg, dict) and leg.get("kind") == "scan"]
    out = []
    for n, leg in enumerate(scans):
        w = leg.get("waypoints")
        if not (isinstance(w, list) and len(w) == 2 and all(isinstance(v, int) for v in w)):
            raise ScanError(f"scan {n}: waypoints must be its first and last waypoint, got {w!r}")
        out.append((w[0], w[1]))
    return out


def _scan_speeds(scans, n_waypoints: int, speed: float, scan_speed: float) -> dict[int, float]:
    """{waypoint index: the speed set as the leg after it begins}: ``scan_speed`` from the waypoint before each scan's
    first (its first photo is then not flown into at the transit's speed: 3.5.4 overshot it by 1.3 m), ``speed`` again
    at its last (none at the goal, where the mission ends); nothing where the scans would not fly slower. ValueError
    naming the scan for a range that is not the path's."""
    if not (math.isfinite(scan_speed) and 0 < scan_speed < speed):
        return {}
    out = {}
    for n, (first, last) in enumerate(scans):
        if not 0 <= first < last < n_waypoints:
            raise ScanError(f"scan {n}: waypoints {first}..{last} are not a part of the path's {n_waypoints} points")
        out[max(first - 1, 0)] = scan_speed
        if last < n_waypoints - 1:
            out[last] = speed
    return out


def _change_speed(items: list[Item], speed: float | None) -> None:
    """A DO_CHANGE_SPEED after the items of a waypoint: it runs as the leg from there begins, before the next
    photo's CONDITION_YAW (a conditional item, which would hold it back until the vehicle has turned)."""
    if speed is not None:
        items.append(Item(len(items), FRAME_MISSION, DO_CHANGE_SPEED, param1=SPEED_TYPE_GROUND, param2=float(speed)))


def _photos_by_waypoint(photos, n_waypoints: int, mount: str) -> dict[int, list[tuple[dict, bool]]]:
    """{waypoint index: [(photo, whether it is its target's last)]}; ValueError naming the photo for a bad one."""
    if mount not in MOUNTS:
        raise ValueError(f"mount must be one of {MOUNTS}, got {mount!r}")
    photos = list(photos)
    out: dict[int, list] = {}
    for n, p in enumerate(photos):
        try:
            k, pitch, yaw = int(p["waypoint"]), float(p["gimbal_pitch_deg"]), float(p["gimbal_yaw_deg"])
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"photo {n}: needs waypoint, gimbal_pitch_deg and gimbal_yaw_deg numbers") from None
        if not 0 <= k < n_waypoints - 1 or k != p["waypoint"]:  # the goal is where the end action is
            raise ValueError(f"photo {n}: waypoint {p['waypoint']} is not a point of the path before the goal")
        if not (math.isfinite(pitch) and -90.0 <= pitch <= 90.0 and math.isfinite(yaw)):
            raise ValueError(f"photo {n}: gimbal pitch {pitch:g} (must be within -90..90) or yaw {yaw:g} is not usable")
        last = n + 1 == len(photos) or photos[n + 1].get("target") != p.get("target")
        out.setdefault(k, []).append((p, last))
    return out


def _add_photo(items: list[Item], w: dict, p: dict, last: bool, mount: str, pointed: list) -> None:
    """PHOTO_ITEMS for photo ``p`` at waypoint ``w``: the mount item where it differs from the one last commanded
    (``pointed[0]``, updated here), CONDITION_YAW, the held NAV_WAYPOINT at ``w`` (the flight to ``w`` itself for
    the first photo there, the same point again for the next), DO_DIGICAM_CONTROL; after a target's last photo the
    level item and its own hold."""
    rel = FRAME_GLOBAL_RELATIVE_ALT_INT
    here = dict(x=e7(w["lat"]), y=e7(w["lon"]), z=float(w["alt"]))

    def add(command, frame=FRAME_MISSION, **kw):
        items.append(Item(len(items), frame, command, **kw))

    aim = _mount_item(mount, float(p["gimbal_pitch_deg"]), w, float(p["gimbal_yaw_deg"]))
    if aim != pointed[0]:  # the same item again would change nothing (for an ROI: the same point)
        items.append(replace(aim, seq=len(items)))
        pointed[0] = aim
    add(CONDITION_YAW, param1=float(p["gimbal_yaw_deg"]) % 360.0)
    add(NAV_WAYPOINT, rel, param1=PHOTO_HOLD_S, **here)
    add(DO_DIGICAM_CONTROL, x=SHOOT)
    if last:
        items.append(replace(_mount_item(mount, None, w, 0.0), seq=len(items)))
        pointed[0] = None  # levelled (the gimbal manager's neutral angles, ROI none): the next photo points again
        add(NAV_WAYPOINT, rel, param1=SCAN_END_HOLD_S, **here)


def roi_point(w: dict, pitch: float, yaw: float, distance: float = ROI_DISTANCE_M) -> tuple[float, float, float]:
    """(lat, lon, alt above home) ``distance`` metres from ``w`` along the camera's axis (pitch and yaw in degrees)."""
    horizontal, up = distance * math.cos(math.radians(pitch)), distance * math.sin(math.radians(pitch))
    north, east = horizontal * math.cos(math.radians(yaw)), horizontal * math.sin(math.radians(yaw))
    lat = w["lat"] + north / M_PER_DEG_LAT
    return lat, w["lon"] + east / (M_PER_DEG_LAT * math.cos(math.radians(w["lat"]))), float(w["alt"]) + up


def _mount_item(mount: str, pitch: float | None, w: dict, yaw: float) -> Item:
    """The mount item at ``pitch`` (None: level/neutral, the end of a scan), its seq 0 (the caller's to set)."""
    if mount == "roi":
        if pitch is None:  # ROI none: the mount to its default mode, the yaw to its default (AutoYaw::set_roi)
            return Item(0, FRAME_GLOBAL_RELATIVE_ALT_INT, DO_SET_ROI)
        lat, lon, alt = roi_point(w, pitch, yaw)
        return Item(0, FRAME_GLOBAL_RELATIVE_ALT_INT, DO_SET_ROI, x=e7(lat), y=e7(lon), z=round(alt, 2))
    if mount == "mount_control":
        return Item(0, FRAME_MISSION, DO_MOUNT_CONTROL, param1=0.0 if pitch is None else pitch,
                    z=float(MOUNT_MODE_MAVLINK_TARGETING))
    if pitch is None:
        return Item(0, FRAME_MISSION, DO_GIMBAL_MANAGER_PITCHYAW, x=GIMBAL_MANAGER_FLAGS_NEUTRAL)
    # Rates 0, not the spec's NaN for "none": AP_Mission::sanity_check_params refuses a NaN param of this
    # command (MAV_MISSION_INVALID_PARAM3); a valid pitch is taken as an angle before the rates are read.
    return Item(0, FRAME_MISSION, DO_GIMBAL_MANAGER_PITCHYAW, param1=pitch)


def photo_seqs(items: list[Item]) -> list[int]:
    """The seq of each DO_DIGICAM_CONTROL (one per photo, in the order taken)."""
    return [i.seq for i in items if i.command == DO_DIGICAM_CONTROL and i.mission_type == MISSION_TYPE_MISSION]


def hold_s(items: list[Item]) -> float:
    """The seconds the mission's NAV_WAYPOINT holds add to the flight."""
    return float(sum(i.param1 for i in items if i.command == NAV_WAYPOINT and i.seq > 0))


def plain_frames(items: list[Item]) -> list[Item]:
    """The items with the _INT frames written as their plain numbers (the same frame to ArduPilot):
    what firmware before 4.1 takes, which answers an _INT frame with UNSUPPORTED_FRAME."""
    return [replace(i, frame=SAME_FRAME.get(i.frame, i.frame)) for i in items]


def land_without_direction(items: list[Item]) -> list[Item]:
    """NAV_LAND with param4 0: what firmware before 3.6 keeps (it stores no param4 and answers 0)."""
    return [replace(i, param4=0.0) if i.command == NAV_LAND else i for i in items]


def start_seq(items: list[Item], start: dict | None = None) -> int | None:
    """The seq of the start item (the NAV_WAYPOINT at the plan's first point, at the take-off's altitude,
    right after NAV_TAKEOFF and DO_CHANGE_SPEED), or None for a mission without one (the layout before
    it). ``start``: the plan's first point {'lat', 'lon'}; without it, seq 0's position (the home
    placeholder as uploaded; a vehicle's own home may lie elsewhere, so give ``start`` for a downloaded
    mission)."""
    takeoff = next((i for i in items if i.command == NAV_TAKEOFF and i.mission_type == MISSION_TYPE_MISSION), None)
    if takeoff is None:
        return None
    first = next((i for i in items if i.seq > takeoff.seq and i.mission_type == MISSION_TYPE_MISSION
                  and i.command != DO_CHANGE_SPEED), None)
    if first is None or first.command != NAV_WAYPOINT:
        return None
    home = items[0]
    at = (e7(start["lat"]), e7(start["lon"])) if start is not None else (home.x, home.y)
    same_place = _within_float32(first.x, at[0]) and _within_float32(first.y, at[1])
    return first.seq if same_place and abs(first.z - takeoff.z) <= ALT_TOLERANCE_M + 1e-6 else None


def _within_float32(v: int, target: int) -> bool:
    """Equal to two float32 steps of degrees (a mission read from MISSION_ITEM or 3.5's CMD log carries
    float32 degrees), plus the 1e-7 unit itself."""
    step = math.ulp(_as_float32(abs(target) / 1e7)) * 1e7 * 2 ** 29 if target else 0.0  # float32: 29 bits fewer
    return abs(v - target) <= 2 * step + 1


def _as_float32(v: float) -> float:
    import struct

    return struct.unpack("f", struct.pack("f", v))[0]


def waypoint_seqs(items: list[Item], start: dict | None = None) -> tuple[int, int]:
    """(seq of the first waypoint after the start, seq of the goal) in a mission built by build_mission,
    either layout (:func:`start_seq`; ``start`` as there).

    The planned points after the start are the run of NAV_WAYPOINT items after seq 0 (the home
    placeholder) and after the start item where there is one; the goal is the last of them.
    """
    after = start_seq(items, start) or 0
    seqs = [i.seq for i in items if i.command == NAV_WAYPOINT and i.seq > after and i.mission_type == MISSION_TYPE_MISSION]
    if not seqs:
        raise ValueError("the mission has no waypoint after the home placeholder")
    return seqs[0], seqs[-1]


def items_from_dicts(rows: list[dict]) -> list[Item]:
    """Items back from their to_dict() form (run.json's mission_items)."""
    names = set(Item.__dataclass_fields__)
    return [Item(**{k: v for k, v in r.items() if k in names}) for r in rows]


def fence_items(corners: list[tuple[float, float]]) -> list[Item]:
    """An inclusion polygon (fence mission type): one vertex item per corner, param1 = vertex count."""
    n = len(corners)
    return [Item(i, FRAME_GLOBAL, FENCE_POLYGON_VERTEX_INCLUSION, param1=float(n), x=e7(lat), y=e7(lon),
                 mission_type=MISSION_TYPE_FENCE) for i, (lat, lon) in enumerate(corners)]


def area_corners(scenario) -> list[tuple[float, float]]:
    """The working area's four corners, in order around the rectangle."""
    (a_lat, a_lon, _), (b_lat, b_lon, _) = scenario.corner_a, scenario.corner_b
    return [(a_lat, a_lon), (a_lat, b_lon), (b_lat, b_lon), (b_lat, a_lon)]


# ---------------------------------------------------------------- comparison

ALT_TOLERANCE_M = 0.01  # ArduPilot stores altitudes in centimetres
PARAM_TOLERANCE = 1e-4


def _same_param(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= PARAM_TOLERANCE * max(1.0, abs(a))


def compare(sent: list[Item], got: list[Item], first: int = 1) -> list[str]:
    """Every difference between what was sent and what came back, from seq ``first`` on.

    seq 0 is skipped by default: ArduPilot returns its actual home there. Frames are compared after
    mapping the _INT variants to their plain numbers (the same frame to ArduPilot); the frame of a
    command without a position (DO_CHANGE_SPEED, RTL) means nothing and is not compared, nor one that
    came back FRAME_NOT_LOGGED.
    """
    diffs = []
    if len(got) != len(sent):
        diffs.append(f"{len(got)} items came back, {len(sent)} were sent")
    for s, g in zip(sent[first:], got[first:]):
        where = f"item {s.seq} ({s.name})"
        if g.seq != s.seq:
            diffs.append(f"{where}: came back as seq {g.seq}")
        if g.command != s.command:
            diffs.append(f"{where}: command {g.command}, sent {s.command}")
            continue
        if s.command in NAV_COMMANDS_WITH_POSITION | {NAV_TAKEOFF, FENCE_POLYGON_VERTEX_INCLUSION} and g.frame != FRAME_NOT_LOGGED:
            if SAME_FRAME.get(g.frame, g.frame) != SAME_FRAME.get(s.frame, s.frame):
                diffs.append(f"{where}: frame {g.frame}, sent {s.frame}")
        if (g.x, g.y) != (s.x, s.y):
            diffs.append(f"{where}: position ({g.x}, {g.y}) 1e-7 deg, sent ({s.x}, {s.y})")
        if abs(g.z - s.z) > ALT_TOLERANCE_M + 1e-6 and not (s.command == DO_MOUNT_CONTROL and g.z == 0.0):
            # DO_MOUNT_CONTROL's param7 (the mount mode): 3.5.4-4.0.7's AP_Mission stores none and answers 0,
            # 4.7's answers MAVLINK_TARGETING; either takes the angles as MAVLINK_TARGETING.
            diffs.append(f"{where}: altitude {g.z:.3f} m, sent {s.z:.3f} m")
        for k in ("param1", "param2", "param3", "param4"):
            if not _same_param(getattr(g, k), getattr(s, k)):
                diffs.append(f"{where}: {k} {getattr(g, k)}, sent {getattr(s, k)}")
    return diffs


# ---------------------------------------------------------------- Mission Planner's waypoint file

def to_wpl(items: list[Item]) -> str:
    """The items as Mission Planner's "QGC WPL 110" text: one tab-separated line per item, in the
    plain frame numbers Mission Planner writes (ArduPilot treats the _INT frames as the same)."""
    lines = [WPL_HEADER]
    for i in items:
        frame = SAME_FRAME.get(i.frame, i.frame)
        params = "\t".join(_wpl_number(v) for v in (i.param1, i.param2, i.param3, i.param4))
        lines.append(f"{i.seq}\t{i.current}\t{frame}\t{i.command}\t{params}\t{i.x / 1e7:.8f}\t{i.y / 1e7:.8f}\t"
                     f"{i.z:.3f}\t{i.autocontinue}")
    return "\n".join(lines) + "\n"


def _wpl_number(v: float) -> str:
    return f"{v:.8g}"


def from_wpl(text: str) -> list[Item]:
    """Parse a "QGC WPL 110" file into items; ValueError naming the line for anything malformed."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        raise ValueError(f"not a '{WPL_HEADER}' file: the first line must be '{WPL_HEADER}'")
    items = []
    for no, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        f = line.split("\t")
        if len(f) != 12:
            raise ValueError(f"line {no}: expected 12 tab-separated fields, got {len(f)}")
        try:
            items.append(Item(seq=int(f[0]), current=int(f[1]), frame=int(f[2]), command=int(f[3]),
                              param1=float(f[4]), param2=float(f[5]), param3=float(f[6]), param4=float(f[7]),
                              x=e7(float(f[8])), y=e7(float(f[9])), z=float(f[10]), autocontinue=int(f[11])))
        except ValueError:
            raise ValueError(f"line {no}: a field is not a number") from None
    return items
