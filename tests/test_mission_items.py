"""Mission items built from a plan, and the read-back comparison (pure, no vehicle)."""
import dataclasses
import math

import pytest

from mission import items as mi
from mission.vehicle.safety import SafetyError, check_home, check_plan, confirm
from mission_plans import AROUND, SCENARIO, THROUGH, plan_doc
from mstlbo.world.scenario import scenario_from_dict

WPS = [{"lat": 12.1843330, "lon": 109.1635830, "alt": 5.0}, {"lat": 12.1844, "lon": 109.1634, "alt": 7.25},
       {"lat": 12.184594, "lon": 109.16304, "alt": 5.0}]


@pytest.mark.parametrize("end, last", [("land", mi.NAV_LAND), ("loiter", mi.NAV_LOITER_UNLIM), ("rtl", mi.NAV_RETURN_TO_LAUNCH)])
def test_items_layout(end, last):
    items = mi.build_mission(WPS, 4.0, end)
    assert [i.seq for i in items] == list(range(len(items)))  # contiguous from 0
    assert [i.command for i in items[:3]] == [mi.NAV_WAYPOINT, mi.NAV_TAKEOFF, mi.DO_CHANGE_SPEED]
    assert items[0].current == 1 and sum(i.current for i in items) == 1
    assert items[1].z == 5.0 and items[1].frame == mi.FRAME_GLOBAL_RELATIVE_ALT_INT
    assert items[2].param2 == 4.0
    # seq 3: the start at altitude, held (3.5 and 3.6 end NAV_TAKEOFF 2 m low and would cut to the next point)
    start = items[3]
    assert (start.command, start.frame) == (mi.NAV_WAYPOINT, mi.FRAME_GLOBAL_RELATIVE_ALT_INT)
    assert (start.x, start.y, start.z) == (round(WPS[0]["lat"] * 1e7), round(WPS[0]["lon"] * 1e7), WPS[0]["alt"])
    assert start.param1 == mi.START_HOLD_S >= 1  # a hold: not a "fast" waypoint, so it is reached, not passed by
    assert mi.start_seq(items) == 3 and mi.waypoint_seqs(items) == (4, len(items) - 2)
    wps = items[4:-1]
    assert [i.command for i in wps] == [mi.NAV_WAYPOINT] * (len(WPS) - 1)  # every point after the start, goal last
    assert [(i.x, i.y, i.z) for i in wps] == [(round(w["lat"] * 1e7), round(w["lon"] * 1e7), w["alt"]) for w in WPS[1:]]
    assert all(i.frame == mi.FRAME_GLOBAL_RELATIVE_ALT_INT for i in wps)
    assert items[-1].command == last
    if end != "rtl":
        assert (items[-1].x, items[-1].y) == (wps[-1].x, wps[-1].y)  # at the goal
    assert items[-1].z == (0.0 if end == "land" else (WPS[-1]["alt"] if end == "loiter" else 0.0))


def test_the_layout_before_the_start_item_is_still_read():
    """run.json files and logs of missions uploaded before the start item: the first waypoint after the start
    is seq 3 there, and a planned point after the start is never taken for the start item."""
    old = mi.build_mission(WPS, 4.0, "land", start_item=False)
    assert [i.command for i in old[:4]] == [mi.NAV_WAYPOINT, mi.NAV_TAKEOFF, mi.DO_CHANGE_SPEED, mi.NAV_WAYPOINT]
    assert mi.start_seq(old) is None and mi.waypoint_seqs(old) == (3, len(old) - 2)
    new = mi.build_mission(WPS, 4.0, "land")
    assert len(new) == len(old) + 1 and mi.waypoint_seqs(new) == (4, len(new) - 2)
    # A vehicle's own home at seq 0 (a downloaded mission), metres from the start: the plan's start decides.
    moved = [dataclasses.replace(new[0], x=new[0].x + 300)] + new[1:]
    assert mi.start_seq(moved, WPS[0]) == 3 and mi.start_seq(moved) is None
    # The first point after the start at the start's lat/lon, but higher (a climb): not a start item.
    climb = [dict(WPS[0]), {**WPS[0], "alt": 9.0}, WPS[2]]
    assert mi.waypoint_seqs(mi.build_mission(climb, 4.0, "land", start_item=False)) == (3, 4)
    # Float32 degrees read back (MISSION_ITEM, 3.5's CMD log): a float32 step off is still the start.
    f32 = [dataclasses.replace(i, x=i.x + 9) if i.seq == 3 else i for i in new]
    assert mi.start_seq(f32) == 3


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError):
        mi.build_mission(WPS[:1], 5, "land")
    with pytest.raises(ValueError):
        mi.build_mission(WPS, 0, "land")
    with pytest.raises(ValueError):
        mi.build_mission(WPS, 5, "crash")


def test_compare_accepts_ardupilot_read_back_and_catches_changes():
    sent = mi.build_mission(WPS, 5, "land")
    # What ArduPilot returns: its own home at 0, plain frame numbers, altitudes in whole centimetres.
    back = [dataclasses.replace(sent[0], x=121843331, z=10.0, frame=0)]
    back += [dataclasses.replace(i, frame=mi.SAME_FRAME.get(i.frame, i.frame) if i.command != mi.DO_CHANGE_SPEED else 0,
                                 z=round(i.z * 100) / 100, current=0) for i in sent[1:]]
    assert mi.compare(sent, back) == []
    moved = list(back)
    moved[4] = dataclasses.replace(back[4], x=back[4].x + 1)  # 1e-7 degree
    assert any("item 4" in d and "position" in d for d in mi.compare(sent, moved))
    higher = list(back)
    higher[3] = dataclasses.replace(back[3], z=back[3].z + 0.02)
    assert any("altitude" in d for d in mi.compare(sent, higher))
    other = list(back)
    other[2] = dataclasses.replace(back[2], param2=7.0)
    assert any("param2" in d for d in mi.compare(sent, other))
    assert any("items came back" in d for d in mi.compare(sent, back[:-1]))
    wrong_frame = list(back)
    wrong_frame[3] = dataclasses.replace(back[3], frame=mi.FRAME_GLOBAL)  # absolute altitude: not the same thing
    assert any("frame" in d for d in mi.compare(sent, wrong_frame))


def test_fence_items_are_the_area_corners():
    scenario = scenario_from_dict(SCENARIO)
    fence = mi.fence_items(mi.area_corners(scenario))
    assert len(fence) == 4 and all(i.mission_type == mi.MISSION_TYPE_FENCE and i.param1 == 4 for i in fence)
    lats = {i.x for i in fence}
    lons = {i.y for i in fence}
    assert lats == {mi.e7(scenario.corner_a[0]), mi.e7(scenario.corner_b[0])}
    assert lons == {mi.e7(scenario.corner_a[1]), mi.e7(scenario.corner_b[1])}


def test_safety_gate_plan_and_home():
    scenario = scenario_from_dict(SCENARIO)
    assert check_plan(scenario, AROUND) > 0
    with pytest.raises(SafetyError, match="not feasible"):
        check_plan(scenario, THROUGH)
    start = scenario.start_geo
    assert check_home(scenario, (start[0], start[1], 3.0), 10.0) < 0.01
    far = (start[0] + 20 / 111_320, start[1], 3.0)  # 20 m north
    with pytest.raises(SafetyError, match=r"is 19\.9 m from the scenario.s start"):
        check_home(scenario, far, 10.0)
    with pytest.raises(SafetyError):
        check_home(scenario, None, 10.0)


class _Pipe:
    def __init__(self, tty, text=""):
        self.tty, self.text, self.closed = tty, text, False

    def isatty(self):
        return self.tty

    def readline(self):
        return self.text


def test_confirmation(capsys):
    import io

    with pytest.raises(SafetyError, match="no terminal"):
        confirm("summary", yes=False, stdin=_Pipe(False, "yes\n"), stdout=io.StringIO())
    with pytest.raises(SafetyError, match="not confirmed"):
        confirm("summary", yes=False, stdin=_Pipe(True, "y\n"), stdout=io.StringIO())
    confirm("summary", yes=False, stdin=_Pipe(True, "yes\n"), stdout=io.StringIO())
    confirm("summary", yes=True, stdin=_Pipe(False), stdout=io.StringIO())


def test_plan_doc_helper_is_honest():
    assert plan_doc(AROUND)["feasible"] and not plan_doc(THROUGH)["feasible"]
    assert math.isclose(plan_doc(AROUND)["waypoints"][0]["lat"], 12.184333, abs_tol=1e-9)


def test_takeoff_from_a_displaced_home_is_checked():
    from mission.vehicle.safety import SafetyError, check_takeoff
    from scenario_factory import enu_scenario
    from mstlbo.world.frame import LocalFrame

    # A pole at (3, 0), safe range 2 m; the plan goes (0,0,5) -> (10,5,5) -> (20,0,5), clear of it.
    s = enu_scenario(obstacles=[(3.0, -3.5, 1.0)], waypoints=1)
    path = [[0, 0, 5], [10, 5, 5], [20, 0, 5]]
    check_takeoff(s, s.start_geo, path)  # home at the start: clear
    lat, lon, _ = LocalFrame(s.start_geo[0], s.start_geo[1]).to_geodetic(3.0, -3.0, 0.0)
    with pytest.raises(SafetyError, match="take-off"):
        check_takeoff(s, (float(lat), float(lon), 0.0), path)  # home next to the pole: refused


def test_rtl_straight_line_is_checked():
    from mission.vehicle.safety import SafetyError, check_rtl, rtl_altitude
    from scenario_factory import enu_scenario

    s = enu_scenario(obstacles=[(10.0, 0.0, 1.0)], waypoints=1)
    path = [[0, 0, 5], [10, 4, 5], [20, 0, 5]]
    with pytest.raises(SafetyError, match="--end rtl"):
        check_rtl(s, s.start_geo, path, rtl_altitude(1500, None, 2))  # the pole is taller than the box: the line home hits it
    low = enu_scenario(obstacles=[(10.0, 0.0, 1.0, 8.0)], waypoints=1)
    check_rtl(low, low.start_geo, path, rtl_altitude(1500, None, 2))  # 8 m pole, return at 15 m: clear
    # An altitude fence at 10 m with FENCE_MARGIN 2 caps RTL at 8 m: inside the 8 m pole's 9 m safe range.
    capped = rtl_altitude(1500, 10.0, 2.0)
    assert capped.alt_m == 8.0 and "FENCE_ALT_MAX" in capped.why
    with pytest.raises(SafetyError, match="8 m"):
        check_rtl(low, low.start_geo, path, capped)


# ---------------------------------------------------------------- an inspection's photo items (issue 31)

PHOTOS = [{"waypoint": 1, "gimbal_pitch_deg": 0.0, "gimbal_yaw_deg": 270.0, "target": "mast"},
          {"waypoint": 1, "gimbal_pitch_deg": -90.0, "gimbal_yaw_deg": -20.0, "target": "mast"}]
AFTER_START = {  # the items after the start, per gimbal item (mission.items.PHOTO_ITEMS)
    "gimbal_manager": mi.DO_GIMBAL_MANAGER_PITCHYAW, "mount_control": mi.DO_MOUNT_CONTROL, "roi": mi.DO_SET_ROI}


@pytest.mark.parametrize("mount", mi.MOUNTS)
def test_each_photo_is_pointed_turned_held_and_shot_then_the_scan_is_levelled(mount):
    items = mi.build_mission(WPS, 4.0, "land", photos=PHOTOS, mount=mount)
    after = 4  # seq 3 is the start; WPS[1] is the photos' waypoint, its NAV_WAYPOINT the first photo's hold
    m, photo, hold = AFTER_START[mount], mi.DO_DIGICAM_CONTROL, mi.NAV_WAYPOINT
    got = [i.command for i in items[after:after + 10]]
    assert got == [m, mi.CONDITION_YAW, hold, photo, m, mi.CONDITION_YAW, hold, photo, m, hold]
    w = WPS[1]
    holds = [i for i in items[after:after + 10] if i.command == hold]
    assert all((i.x, i.y, i.z) == (mi.e7(w["lat"]), mi.e7(w["lon"]), w["alt"]) for i in holds)  # at the photo's point
    assert [i.param1 for i in holds] == [mi.PHOTO_HOLD_S, mi.PHOTO_HOLD_S, mi.SCAN_END_HOLD_S]
    yaws = [i for i in items if i.command == mi.CONDITION_YAW]
    assert [(i.param1, i.param2, i.param3, i.param4) for i in yaws] == [(270.0, 0, 0, 0), (340.0, 0, 0, 0)]  # absolute
    assert [i.x for i in items if i.command == photo] == [mi.SHOOT, mi.SHOOT] and mi.photo_seqs(items) == [7, 11]
    mounts = [i for i in items if i.command == m]
    if mount == "mount_control":
        assert [(i.param1, i.param3, i.z) for i in mounts] == [(0.0, 0.0, 2.0), (-90.0, 0.0, 2.0), (0.0, 0.0, 2.0)]
    elif mount == "gimbal_manager":
        assert [(i.param1, i.param2, i.x) for i in mounts] == [(0.0, 0.0, 0), (-90.0, 0.0, 0), (0.0, 0.0, mi.GIMBAL_MANAGER_FLAGS_NEUTRAL)]
        assert not any(math.isnan(p) for i in mounts for p in (i.param1, i.param2, i.param3, i.param4))
    else:  # the ROI along the camera's axis: 100 m west at the same height, then straight below; then ROI none
        assert mounts[0].z == pytest.approx(w["alt"]) and mounts[0].y < mi.e7(w["lon"]) and abs(mounts[0].x - mi.e7(w["lat"])) <= 1
        assert mounts[1].z == pytest.approx(w["alt"] - mi.ROI_DISTANCE_M) and abs(mounts[1].x - mi.e7(w["lat"])) <= 1
        assert (mounts[2].x, mounts[2].y, mounts[2].z) == (0, 0, 0.0)
    assert items[after + 10].command == mi.NAV_WAYPOINT and items[after + 10].param1 == 0.0  # the transit on
    assert mi.waypoint_seqs(items)[1] == items[-2].seq and items[-1].command == mi.NAV_LAND  # the goal stays the goal
    assert mi.hold_s(items) == mi.START_HOLD_S + 2 * mi.PHOTO_HOLD_S + mi.SCAN_END_HOLD_S
    from mission.qgc import to_qgc_plan

    wpl = mi.from_wpl(mi.to_wpl(items))  # mission.waypoints and mission.plan carry the same items
    qgc = to_qgc_plan(items)["mission"]["items"]
    assert [i.command for i in wpl] == [i.command for i in items] and [q["command"] for q in qgc] == [i.command for i in items[1:]]


@pytest.mark.parametrize("mount", mi.MOUNTS)
def test_the_mount_item_only_where_the_camera_must_move(mount):
    """A layer's photos share a pitch: one mount item for the layer (an ROI's point moves with the yaw, so there
    each photo keeps its own); after a target's level item the next photo points again."""
    wps = [dict(WPS[0]), dict(WPS[1]), {"lat": WPS[1]["lat"] + 1e-4, "lon": WPS[1]["lon"], "alt": WPS[1]["alt"]}, dict(WPS[2])]
    photos = [{"waypoint": 1, "gimbal_pitch_deg": -10.0, "gimbal_yaw_deg": 90.0, "target": "a"},
              {"waypoint": 2, "gimbal_pitch_deg": -10.0, "gimbal_yaw_deg": 180.0, "target": "a"},
              {"waypoint": 2, "gimbal_pitch_deg": -10.0, "gimbal_yaw_deg": 180.0, "target": "a"},
              {"waypoint": 2, "gimbal_pitch_deg": -10.0, "gimbal_yaw_deg": 180.0, "target": "b"}]
    items = mi.build_mission(wps, 4.0, "land", photos=photos, mount=mount)
    m = AFTER_START[mount]
    mounts = [i for i in items if i.command == m]
    # a: pointed once (an ROI: for each new point: waypoint 1 then 2), levelled; b: pointed again, levelled
    assert len(mounts) == (5 if mount == "roi" else 4), [(i.seq, i.param1, i.x) for i in mounts]
    assert len(mi.photo_seqs(items)) == 4 and len([i for i in items if i.command == mi.CONDITION_YAW]) == 4
    before = {i.seq: i for i in items}
    for s in mi.photo_seqs(items):  # each shutter right after its held NAV_WAYPOINT
        assert before[s - 1].command == mi.NAV_WAYPOINT and before[s - 1].param1 == mi.PHOTO_HOLD_S
    assert len(items) == 3 + 1 + len(mounts) + 4 * 3 + 2 + 1 + 1  # home..start, mounts, photos, 2 scan-end holds, goal, land


@pytest.mark.parametrize("mount", mi.MOUNTS)
def test_the_layout_before_fewer_items_is_still_built_for_older_logs(mount):
    """fewer=False: each photo its own mount item and its waypoint's NAV_WAYPOINT before the first hold."""
    items = mi.build_mission(WPS, 4.0, "land", photos=PHOTOS, mount=mount, fewer=False)
    m = AFTER_START[mount]
    assert (items[4].command, items[4].param1) == (mi.NAV_WAYPOINT, 0.0)
    assert [i.command for i in items[5:15]] == [m, mi.CONDITION_YAW, mi.NAV_WAYPOINT, mi.DO_DIGICAM_CONTROL] * 2 + [m, mi.NAV_WAYPOINT]
    assert len(items) == len(mi.build_mission(WPS, 4.0, "land", photos=PHOTOS, mount=mount)) + 1


@pytest.mark.parametrize("mount", mi.MOUNTS)
def test_the_scans_are_flown_at_the_scan_speed_and_the_transits_at_the_mission_s(mount):
    """Issue 31: 4.0.7 cut the detour corners round trees by 0.8 m at 4.2-4.5 m/s. A DO_CHANGE_SPEED at the scan
    speed as the leg into the scan's first photo begins (3.5.4 overshot a first photo flown into at 5 m/s by 1.3 m;
    before that photo's CONDITION_YAW, which would hold it back), the mission's speed again as the transit after the
    scan begins."""
    wps = [dict(WPS[0]), dict(WPS[1]), {"lat": WPS[1]["lat"] + 1e-4, "lon": WPS[1]["lon"], "alt": WPS[1]["alt"]}, dict(WPS[2])]
    photos = [{"waypoint": 1, "gimbal_pitch_deg": 0.0, "gimbal_yaw_deg": 90.0, "target": "a"},
              {"waypoint": 2, "gimbal_pitch_deg": 0.0, "gimbal_yaw_deg": 180.0, "target": "a"}]
    plain = mi.build_mission(wps, 4.0, "land", photos=photos, mount=mount)
    items = mi.build_mission(wps, 4.0, "land", photos=photos, mount=mount, scans=[(1, 2)])
    speeds = [i for i in items if i.command == mi.DO_CHANGE_SPEED]
    assert [(i.param1, i.param2) for i in speeds] == [(mi.SPEED_TYPE_GROUND, 4.0), (mi.SPEED_TYPE_GROUND, mi.SCAN_SPEED_M_S),
                                                      (mi.SPEED_TYPE_GROUND, 4.0)]
    slow, back = speeds[1].seq, speeds[2].seq
    # after the start (the waypoint before the scan's first), before the first photo's mount and CONDITION_YAW
    assert items[slow - 1].seq == 3 and [i.command for i in items[slow + 1:slow + 3]] == [AFTER_START[mount], mi.CONDITION_YAW]
    assert items[back - 1].command == mi.NAV_WAYPOINT and items[back - 1].param1 == mi.SCAN_END_HOLD_S  # the levelled hold
    assert items[back + 1].command == mi.NAV_WAYPOINT and len(items) == len(plain) + 2
    assert mi.photo_seqs(items) == [s + 1 for s in mi.photo_seqs(plain)]
    assert mi.build_mission(wps, 1.2, "land", photos=photos, mount=mount, scans=[(1, 2)]) == \
        mi.build_mission(wps, 1.2, "land", photos=photos, mount=mount)  # a mission slower than the scans': as it is
    assert [i.param2 for i in mi.build_mission(wps, 4.0, "land", photos=photos, mount=mount, scans=[(1, 3)])
            if i.command == mi.DO_CHANGE_SPEED] == [4.0, mi.SCAN_SPEED_M_S]  # a scan to the goal: nothing to restore
    with pytest.raises(ValueError, match="scan 0: waypoints 2..5"):
        mi.build_mission(wps, 4.0, "land", photos=photos, scans=[(2, 5)])
    assert mi.scan_ranges({"legs": [{"kind": "transit", "waypoints": [0, 1]}, {"kind": "scan", "waypoints": [1, 2]}]}) == [(1, 2)]
    assert mi.scan_ranges(None) == [] and mi.scan_ranges({"photos": []}) == []
    with pytest.raises(ValueError, match="scan 0: waypoints must be"):
        mi.scan_ranges({"legs": [{"kind": "scan", "waypoints": [1]}]})


def test_a_photo_plan_json_got_wrong_is_refused_naming_the_photo():
    for bad, why in (({"waypoint": 2, "gimbal_pitch_deg": 0, "gimbal_yaw_deg": 0}, "not a point of the path before the goal"),
                     ({"waypoint": 1, "gimbal_pitch_deg": 0}, "needs waypoint, gimbal_pitch_deg and gimbal_yaw_deg"),
                     ({"waypoint": 1, "gimbal_pitch_deg": -120, "gimbal_yaw_deg": 0}, "within -90..90")):
        with pytest.raises(ValueError, match=why):
            mi.build_mission(WPS, 4.0, "land", photos=[bad])
