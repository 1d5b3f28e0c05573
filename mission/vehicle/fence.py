"""The working area as an ArduPilot inclusion geofence, with the altitude band's top as FENCE_ALT_MAX.

Before anything is changed the vehicle's own fence polygon is downloaded, and it is put back with the
fence parameters once the vehicle has landed and disarmed. A fence that only reports (FENCE_ACTION 0,
a Solo's default) protects nothing, so FENCE_ACTION 0 is set to 2 (always land) for the flight: a
breach means the vehicle is already outside what was planned, and landing there flies it across
nothing, where RTL's straight line home might cross the very trees the plan avoids. A non-zero
FENCE_ACTION is the owner's choice and is kept (the straight returns it may fly are checked:
:mod:`.safety`).

Two ways up: the fence as a mission type (ArduCopter 4.0 on, MAVLink 2), or FENCE_POINTs with
FENCE_TOTAL (older firmware, and every MAVLink 1 link: MAVLink 1 has no mission_type). Current
ArduPilot compiles FENCE_POINT out (AC_POLYFENCE_FENCE_POINT_PROTOCOL_SUPPORT 0 in the 4.7 source), so
a new firmware behind a MAVLink 1 link can take no polygon at all: then the fence is the altitude
ceiling and a circle about the start that holds the whole area (FENCE_RADIUS), said so. A vehicle
that refuses any of it still flies (the plan itself stays inside the area), but the run says exactly
what was and was not installed, and the terminal says so too.
"""
from __future__ import annotations

import math

from ..items import MISSION_TYPE_FENCE, area_corners, fence_items
from .link import MISSION_RESULTS, Link, LinkError, TransferError
from .upload import UploadError, upload_verified

FENCE_TYPE_ALT_MAX, FENCE_TYPE_CIRCLE, FENCE_TYPE_POLYGON = 1, 2, 4
CIRCLE_MARGIN_M = 10.0  # the circle fallback: the farthest corner from the start, plus the home distance allowed
FENCE_ACTION_LAND = 2
FENCE_TOTAL_PROBE_S = 5.0  # the default of --fence-probe-wait: a firmware without FENCE_POINT never answers it
POINT_ROUNDS = 3  # FENCE_POINT sends (and read-backs) of a point before its fence counts as not verified
POINT_TOLERANCE_DEG = 1e-5  # FENCE_POINT carries float32 degrees


def flight_fence_action(action):
    """The FENCE_ACTION a flight runs with: install_fence replaces "report only" (0) by LAND."""
    return FENCE_ACTION_LAND if action == 0 else action


def describe_fence(scenario, link: Link | None = None) -> str:
    how = ""
    if link is not None and uses_points(link):
        how = " (as FENCE_POINTs; where the vehicle has none, altitude and a circle about home instead)"
    return f"inclusion polygon of the area's 4 corners{how}, FENCE_ALT_MAX {scenario.z_max:g} m, FENCE_ACTION 2 (land) if 0"


def uses_points(link: Link) -> bool:
    """FENCE_POINT where the fence mission type is missing (firmware before 4.0, or MAVLink 1)."""
    return link.wire == 1 or link.lacks("fence_mission")


async def install_fence(link: Link, scenario, say=print, record: dict | None = None,
                        probe_s: float = FENCE_TOTAL_PROBE_S) -> dict:
    """Save the vehicle's fence, upload and verify the polygon, then set FENCE_ALT_MAX, FENCE_TYPE,
    FENCE_ACTION (if 0) and FENCE_ENABLE. ``probe_s``: how long the FENCE_TOTAL read that tells whether a vehicle
    on FENCE_POINTs has them waits (--fence-probe-wait).

    ``record`` (the caller's, filled as it goes, so that an interruption half way still leaves the
    previous values to restore) is returned."""
    corners = area_corners(scenario)
    record = {} if record is None else record
    record.update(polygon=[list(c) for c in corners], alt_max=scenario.z_max, status="not installed",
                  method="FENCE_POINT" if uses_points(link) else "mission_type FENCE")
    polygon = True
    try:
        record["vehicle_fence"] = await save_vehicle_fence(link, probe_s)
    except (LinkError, TransferError, TimeoutError, UploadError) as exc:
        polygon = False
        record["polygon_error"] = f"the vehicle's own fence could not be read, so it is not overwritten ({exc})"
    if polygon:
        try:
            if uses_points(link):
                record["verify"] = await upload_points(link, corners)
            else:
                record["verify"] = await upload_verified(link, fence_items(corners), attempts=2, say=say)
            record["polygon_uploaded"] = True
        except (UploadError, LinkError) as exc:
            polygon = False
            record["polygon_error"] = f"the vehicle did not take the polygon: {exc}"
    wanted = {"FENCE_ALT_MAX": scenario.z_max, "FENCE_TYPE": FENCE_TYPE_ALT_MAX | FENCE_TYPE_POLYGON}
    if not polygon:
        radius = _circle_radius(scenario, corners)
        wanted = {"FENCE_ALT_MAX": scenario.z_max, "FENCE_RADIUS": radius, "FENCE_TYPE": FENCE_TYPE_ALT_MAX | FENCE_TYPE_CIRCLE}
        record["method"] = f"altitude and circle (FENCE_RADIUS {radius:g} m about home): no polygon"
        say(f"WARNING: {record['polygon_error']}; fencing with the altitude ceiling and a {radius:g} m circle about "
            "home instead")
    record["params"], record["previous"] = {}, {}
    try:
        action = await link.get_param("FENCE_ACTION")
        if flight_fence_action(action) != action:
            wanted["FENCE_ACTION"] = flight_fence_action(action)  # report only would protect nothing
    except LinkError as exc:
        record["error"] = str(exc)
    wanted["FENCE_ENABLE"] = 1
    for name, value in wanted.items():
        if "error" in record:
            break
        try:
            record["previous"][name] = await link.get_param(name)  # put back after landing
            now = await link.set_param(name, value)
        except LinkError as exc:
            record["error"] = str(exc)
            break
        record["params"][name] = now
        if abs(now - value) > 1e-3:
            record["error"] = f"{name} is {now:g} on the vehicle, {value:g} was asked"
    if "error" in record:
        record["status"] = "polygon uploaded, not enabled" if polygon else "not enabled"
        say(f"WARNING: geofence not enabled: {record['error']}")
    else:
        record["status"] = "enabled" if polygon else "enabled: altitude and circle only"
    return record


def _circle_radius(scenario, corners) -> float:
    import math

    far = max(math.hypot(*scenario.frame.to_enu(lat, lon, 0.0)[:2]) for lat, lon in corners)
    return float(math.ceil(far + CIRCLE_MARGIN_M))


async def save_vehicle_fence(link: Link, probe_s: float = FENCE_TOTAL_PROBE_S) -> dict:
    """The vehicle's fence as it is now: {'method', 'items' (count), 'saved'} for the restore."""
    if uses_points(link):
        points = await download_points(link, probe_s)
        return {"method": "FENCE_POINT", "items": len(points), "saved": points}
    items = await link.download(fence=True, timeout=20.0)
    return {"method": "mission_type FENCE", "items": len(items), "saved": [i.to_dict() for i in items]}


async def restore_fence(link: Link, record: dict, say=print) -> str:
    """Put the fence parameters and the vehicle's own polygon back as they were, once it is disarmed.

    A vehicle still armed (loitering at the goal, interrupted in the air) keeps the fence: taking it
    away in flight would be the unsafe choice. Returns what was done, for run.json.
    """
    previous = record.get("previous") or {}
    if not previous and not record.get("polygon_uploaded"):
        return "nothing to restore"
    if link.armed is not False or link.fresh_mode() is None:
        say("fence left as set for the flight: the vehicle is still armed (or not heard)")
        return "left enabled: the vehicle is still armed"
    done = []
    try:
        for name in reversed(list(previous)):  # FENCE_ENABLE first
            await link.set_param(name, previous[name])
        if previous:
            done.append("restored " + ", ".join(f"{k}={v:g}" for k, v in previous.items()))
        if record.get("polygon_uploaded"):
            done.append(await _put_back_polygon(link, record["vehicle_fence"]))
    except (LinkError, TransferError, TimeoutError, UploadError) as exc:
        say(f"WARNING: could not restore the vehicle's fence: {exc}")
        return "; ".join(done + [f"restore failed: {exc}"])
    return "; ".join(done)


async def _put_back_polygon(link: Link, saved: dict) -> str:
    from ..items import items_from_dicts

    if saved["method"] == "FENCE_POINT":
        await upload_points(link, None, points=saved["saved"])
    elif saved["saved"]:
        await upload_verified(link, items_from_dicts(saved["saved"]), attempts=2, say=lambda *_: None)
    else:
        await clear_fence(link)
        return "the vehicle's fence polygon cleared again (it had none)"
    return f"the vehicle's own fence polygon put back ({saved['items']} items)"


async def clear_fence(link: Link) -> None:
    """MISSION_CLEAR_ALL for the fence (mission_type FENCE): how a vehicle that had no fence polygon
    gets none back. (An empty upload is no way: MAVSDK refuses it, NO_MISSION_AVAILABLE, which left
    the flight's polygon on the vehicle.)"""
    m = await link.exchange("MISSION_CLEAR_ALL", {**link.target, "mission_type": MISSION_TYPE_FENCE}, "MISSION_ACK",
                            lambda m: int(m.get("mission_type", 0)) == MISSION_TYPE_FENCE, 10.0,
                            "the vehicle did not acknowledge clearing its fence")
    if int(m["type"]) != 0:
        raise TransferError("clear_geofence", MISSION_RESULTS.get(int(m["type"]), str(m["type"])))


# ---------------------------------------------------------------- FENCE_POINT (before 4.0, MAVLink 1)

async def download_points(link: Link, probe_s: float = FENCE_TOTAL_PROBE_S) -> list[list[float]]:
    # Also the probe for FENCE_POINT support: a firmware without it has no FENCE_TOTAL and never answers, so
    # this read is given less time than a parameter that must exist (a miss falls back to altitude and circle).
    total = int(await link.get_param("FENCE_TOTAL", timeout=probe_s))
    return [await _fetch_point(link, idx) for idx in range(total)]


def point_tolerance(deg: float) -> float:
    """How far a FENCE_POINT may read back from what was sent and still be it: two float32 steps of the value
    (ArduCopter stores it as ``(int32)(lat * 1.0e7f)`` and answers ``point * 1.0e-7f``, two float roundings on top
    of the message's float32: at longitude 149 one step is 1.5e-5 degrees, and 3.6.12 SITL read 149.1661353 back as
    149.1661530), and at least POINT_TOLERANCE_DEG. A point a lossy link dropped reads back as another, tens of
    metres away."""
    return max(POINT_TOLERANCE_DEG, 2 * math.ulp(abs(deg)) * 2 ** 29)  # a float32 step: 29 bits fewer than a double's


async def _fetch_point(link: Link, idx: int) -> list[float]:
    m = await link.exchange("FENCE_FETCH_POINT", {**link.target, "idx": idx}, "FENCE_POINT", lambda m: int(m["idx"]) == idx,
                            10.0, f"fence point {idx}: the vehicle did not answer")
    return [float(m["lat"]), float(m["lng"])]


async def upload_points(link: Link, corners, points=None) -> dict:
    """ArduCopter's FENCE_POINT polygon: point 0 the return point (the centroid), then the vertices,
    then the first vertex again to close it; FENCE_TOTAL first. Read back and compared."""
    if points is None:
        lat = sum(c[0] for c in corners) / len(corners)
        lon = sum(c[1] for c in corners) / len(corners)
        points = [[lat, lon], *[list(c) for c in corners], list(corners[0])]
    target = link.target
    total = await link.set_param("FENCE_TOTAL", len(points))
    if int(total) != len(points):
        raise UploadError(f"FENCE_TOTAL is {total:g} on the vehicle, {len(points)} was asked")
    # FENCE_POINT has no ack: the read-back is one. A point a lossy link dropped reads back as the old
    # one, and is sent again (POINT_ROUNDS in all) before the fence counts as not verified.
    pending, diffs, rounds = list(range(len(points))), [], 0
    while pending and rounds < POINT_ROUNDS:
        rounds += 1
        for idx in pending:
            await link.send("FENCE_POINT", {**target, "idx": idx, "count": len(points), "lat": points[idx][0],
                                            "lng": points[idx][1]})
        diffs, again = [], []
        for idx in pending:
            lat, lon = points[idx]
            got = await _fetch_point(link, idx)
            if abs(got[0] - lat) > point_tolerance(lat) or abs(got[1] - lon) > point_tolerance(lon):
                diffs.append(f"fence point {idx}: sent {lat:.7f}, {lon:.7f}, read back {got[0]:.7f}, {got[1]:.7f}")
                again.append(idx)
        pending = again
    if diffs:
        raise UploadError(f"fence points not verified after {rounds} rounds: " + "; ".join(diffs[:3]))
    return {"verified": True, "items": len(points), "method": "FENCE_POINT"}
