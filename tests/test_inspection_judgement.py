"""The inspection judged from a DataFlash log (mission/analysis/inspection.py, issue 31 items 5-6): synthetic logs
whose CAM records sit at the planned photos (covered, errors ~0), one with a photo missing, one 2 m off, one yawed
10 degrees (each check fails, naming the photo), a face nobody photographed listed, the footprint geometry against
hand-computed footprints, and `analyze --log` end to end."""
import json
import math

import numpy as np
import pytest

from dataflash import FORMATS, e7
from mission.analysis.inspection import gimbal_pose, judge, match_in_order
from mstlbo.inspection.surface import (Occluders, camera_frame, edge_margin, footprint_outline, photo_view, pixel_gsd_cm,
                                       target_faces)
from mission.analysis.logs import read_vehicle_log
from mission.analysis.recording import write_recording
from mission.cli.analyze import analyze_and_report, analyze_command
from mission.flown import COLUMNS
from mstlbo.inspection.camera import PRESETS
from mstlbo.inspection.targets import inspection_for
from mstlbo.inspection.tour import plan_inspection
from mstlbo.planning.plan import PlanOptions
from mstlbo.world.scenario import scenario_from_dict
from rrd_reader import static_data
from scenario_factory import enu_dict, geo
from synthetic_logs import BOOT_S, HOME_AMSL, dataflash_flight, keyframes, sample

FAST = PlanOptions(max_fes=3000, restarts=2, workers=1, seed=7)
# 4.x's CAM and MNT (libraries/AP_Camera/LogStructure.h, libraries/AP_Mount/LogStructure.h, V4.7.0-dev)
CAM_FORMATS = {**FORMATS, "CAM": (170, "QBHIHLLeeeccC", "TimeUS,I,Img,GPSTime,GPSWeek,Lat,Lng,Alt,RelAlt,GPSAlt,R,P,Y"),
               "MNT": (171, "QBfffffffff", "TimeUS,I,DRoll,Roll,DPitch,Pitch,DYawB,YawB,DYawE,YawE,Dist")}
# 3.5.4-4.0.7's CAM (libraries/DataFlash/LogStructure.h, AP_Logger/LogStructure.h): no instance, no image number, no MNT
OLD_CAM_FORMATS = {**FORMATS, "CAM": (170, "QIHLLeeeccC", "TimeUS,GPSTime,GPSWeek,Lat,Lng,Alt,RelAlt,GPSAlt,Roll,Pitch,Yaw"),
                   "RCOU": (172, "QHHHHHHHHHHHHHH", "TimeUS,C1,C2,C3,C4,C5,C6,C7,C8,C9,C10,C11,C12,C13,C14")}
# The Solo gimbal's joint angles (AP_Mount/SoloGimbal.cpp write_logs; V4.7.0-dev's by TimeUS, 4.0.7's by TimeMS, read alike)
GMB1 = (173, "Qffffffffff", "TimeUS,dt,dax,day,daz,dvx,dvy,dvz,jx,jy,jz")
GMB_FORMATS, OLD_GMB_FORMATS = {**CAM_FORMATS, "GMB1": GMB1}, {**OLD_CAM_FORMATS, "GMB1": GMB1}
TILT_MIN, TILT_MAX = -90.0, 20.0  # MNT_ANGMIN_TIL / MNT_ANGMAX_TIL, as sitl/gimbal.py sets them before 4.2
HALL = [(20.0, -3.0), (30.0, -3.0), (30.0, 3.0), (20.0, 3.0)]  # 10 x 6 m, counter-clockwise


def polygon(name, pts, height):
    return {"name": name, "outline": [geo(e, n) for e, n in pts], "height": height}


@pytest.fixture(scope="module")
def hall(tmp_path_factory):
    """A hall (10 x 6 x 6 m) alone in a yard, its scan planned (generic camera, 0.15 cm/px, 70/60 %, roof):
    (scenario, plan.json's document, its path, the plan's file)."""
    d = enu_dict(start=(0, 0, 5), goal=(45, 0, 5), obstacles=[], box=((-10, -20), (50, 20)), band=(1.0, 20.0), margin=1.0)
    d["polygons"] = [polygon("hall", HALL, 6.0)]
    sc = scenario_from_dict(d, "test")
    sc, insp = inspection_for(sc, {"targets": [{"polygon": "hall", "roof": True}], "camera": "generic", "gsd_cm": 0.15,
                                   "overlap": {"front": 70, "side": 60}})
    planned = plan_inspection(sc, insp, FAST)
    out = tmp_path_factory.mktemp("hall")
    path = out / "plan.json"
    path.write_text(json.dumps(planned.document), encoding="utf-8")
    return sc, planned.document, np.asarray(planned.document["path_enu"], float), path


def photo_records(doc, path_enu, scenario, offsets=None, yaw_off=None, drop=(), old=False, mount=True, servo=False,
                  gimbal=None):
    """CAM (and MNT) records at the planned photos as the kinematic flight (tests/synthetic_logs.py) passes them:
    ``offsets`` {photo: ENU metres added}, ``yaw_off`` {photo: degrees added to the camera's yaw}, ``drop`` photos
    never taken. The vehicle's yaw is the camera's (the vehicle turns to it); MNT gives the pitch and earth yaw.
    ``gimbal``: the Solo's MAVLink gimbal's GMB1 as well, its elevation joint at the planned pitch ("moved") or at 0
    ("stuck": V4.7.0-dev's simulated gimbal, whose MNT still logs the target)."""
    frames = keyframes(path_enu)
    out = []
    for k, q in enumerate(doc["inspection"]["photos"]):
        if k in drop:
            continue
        t = float(frames[2 + q["waypoint"], 0]) if q["waypoint"] else float(frames[2, 0])
        enu = np.asarray(q["enu"], float) + np.asarray((offsets or {}).get(k, (0, 0, 0)), float)
        lat, lon, _ = scenario.frame.to_geodetic(enu[0], enu[1], enu[2])
        yaw = (q["gimbal_yaw_deg"] + (yaw_off or {}).get(k, 0.0)) % 360.0
        alt, rel = int(round((HOME_AMSL + enu[2]) * 100)), int(round(enu[2] * 100))
        if old:
            out.append((t, "CAM", (0, 0, e7(float(lat)), e7(float(lon)), alt, rel, alt, 0, 0, int(round(yaw * 100)) % 36000)))
            if servo:  # the tilt servo (SERVO6, 1100-1900 us) driven to the planned pitch a little before the photo
                pwm = int(round(1100 + (q["gimbal_pitch_deg"] - TILT_MIN) / (TILT_MAX - TILT_MIN) * 800))
                out.append((t - 0.05, "RCOU", (1500,) * 5 + (pwm,) + (1500,) * 8))
        else:
            out.append((t, "CAM", (0, k + 1, 0, 0, e7(float(lat)), e7(float(lon)), alt, rel, alt, 0, 0, int(round(yaw * 100)) % 36000)))
            if mount:
                p = q["gimbal_pitch_deg"]
                out.append((t, "MNT", (0, 0.0, 0.0, p, p, math.nan, 0.0, yaw, yaw, math.nan)))
        if gimbal:  # 25 Hz in the log; the nearest one 0.02 s from the photo
            el = math.radians(q["gimbal_pitch_deg"]) if gimbal == "moved" else 0.0
            out.append((t - 0.02, "GMB1", (0.04, 0, 0, 0, 0, 0, 0, 0.0, el, 0.0)))
    return out


def flown_log(tmp_path, hall, name="flight.BIN", **kw):
    """The kinematic flight of the plan with its photos; a displaced photo's waypoint is flown displaced too (the
    estimate and SITL's truth both there), the mission's items still the plan's."""
    sc, doc, path_enu, _ = hall
    old = kw.get("old", False)
    flown = np.array(path_enu)
    for k, off in (kw.get("offsets") or {}).items():
        flown[doc["inspection"]["photos"][k]["waypoint"]] += off
    params = [(1.0, "PARM", (n.encode(), v, v)) for n, v in (("SERVO6_FUNCTION", 7.0), ("MNT_ANGMIN_TIL", 100 * TILT_MIN),
                                                           ("MNT_ANGMAX_TIL", 100 * TILT_MAX))] if kw.get("servo") else []
    log, _ = dataflash_flight({**doc, "path_enu": flown.tolist()}, sc, tmp_path / name,
                              formats=(OLD_GMB_FORMATS if old else GMB_FORMATS) if kw.get("gimbal") else
                              OLD_CAM_FORMATS if old else CAM_FORMATS,
                              extra_records=params + photo_records(doc, flown, sc, **kw))
    return log


def flown_run(tmp_path, hall):
    """A run directory as a SITL flight leaves it (plan.json, flown.csv at 10 Hz, run.json and its .BIN), the kinematic
    flight of flown_log with planned photo 3 not taken."""
    sc, doc, path_enu, plan = hall
    run = tmp_path / "run"
    run.mkdir()
    (run / "plan.json").write_text(plan.read_text())
    flown_log(run, hall, name="00000001.BIN", drop=(3,))
    frames = keyframes(path_enu)
    t0 = BOOT_S + 0.95
    boot = np.arange(t0, frames[-1, 0] + 0.5, 0.1)
    x = sample(frames, boot)
    lat, lon, alt = sc.frame.to_geodetic(x[:, 0], x[:, 1], x[:, 2])
    rows = [",".join(COLUMNS)] + [f"{a - t0:.3f},{b:.8f},{c:.8f},{d:.3f},{e[0]:.3f},{e[1]:.3f},{d:.3f},0,0,0,3,,,,,,"
                                  for a, b, c, d, e in zip(boot, lat, lon, alt, x)]
    (run / "flown.csv").write_text("\n".join(rows) + "\n")
    (run / "run.json").write_text(json.dumps({"sitl": {"files": {"dataflash_log": "00000001.BIN"}},
                                              "flight": {"t0_boot_ms": int(round(t0 * 1000))}}))
    return run


def judged(tmp_path, hall, **kw):
    sc, doc, _, _ = hall
    log = flown_log(tmp_path, hall, **kw)
    return judge(doc, sc, read_vehicle_log(log, sc.frame), log).report


def check(r, name):
    return next(c for c in r["checks"] if c["name"] == name)


# ---------------------------------------------------------------- the geometry, against footprints worked by hand

def test_a_photo_square_on_a_flat_face_covers_w_by_h_at_the_asked_gsd():
    """A camera square on to a wall 4 m away sees exactly camera.footprint(4) of it, at camera.gsd_cm(4)
    everywhere in the frame; the rays through the image's corners meet the wall at the footprint's corners."""
    cam = PRESETS["generic"]
    d = 4.0
    w, h = cam.footprint(d)
    wall = {"targets": [{"name": "wall", "kind": "prism", "height_m": 20.0, "roof": False,
                         "footprint_enu": [[0.0, 0.0], [30.0, 0.0], [30.0, 1.0], [0.0, 1.0]]}]}
    faces = target_faces(wall, 25.0, 0.05)
    south = faces[0]  # the edge from vertex 0 to 1: its outward normal faces south (-y)
    occ = Occluders(np.array([[0.0, 0.0]]), np.array([[30.0, 0.0]]), np.array([20.0]), [("wall", "face 0")], [],
                    np.zeros((0, 4)), [], [])
    c = np.array([15.0, -d, 10.0])
    view = photo_view(cam, occ, south.points, south.normals, c, yaw=0.0, pitch=0.0)
    area = view.seen.sum() * south.cell_m2
    assert area == pytest.approx(w * h, rel=0.03)
    seen = south.points[view.seen]
    assert seen[:, 0].min() == pytest.approx(15 - w / 2, abs=0.05) and seen[:, 0].max() == pytest.approx(15 + w / 2, abs=0.05)
    assert seen[:, 2].min() == pytest.approx(10 - h / 2, abs=0.05) and seen[:, 2].max() == pytest.approx(10 + h / 2, abs=0.05)
    assert np.allclose(view.gsd[view.seen], cam.gsd_cm(d), rtol=1e-9)
    fp = footprint_outline(cam, occ, c, 0.0, 0.0)
    assert fp["centre_distance"] == pytest.approx(d)
    corners = fp["corners"]
    assert np.allclose(sorted(corners[:, 0]), [15 - w / 2] * 2 + [15 + w / 2] * 2)
    assert np.allclose(sorted(corners[:, 2]), [10 - h / 2] * 2 + [10 + h / 2] * 2)
    assert np.allclose(corners[:, 1], 0.0)


def test_a_tilted_view_is_coarser_by_the_tilt_and_a_face_behind_another_is_hidden():
    cam = PRESETS["generic"]
    right, up, fwd = camera_frame(0.0, 0.0)
    # the wall y = 0 facing -y seen from 4 m with the camera yawed 30 degrees: the centre's pixel grows by the slant
    # distance and the tilt (the longer side: 1 / cos^2 30 at the centre of a camera yawed by 30 degrees)
    right, up, fwd = camera_frame(30.0, 0.0)
    c = np.array([0.0, -4.0, 5.0])
    p = c + fwd * (4.0 / math.cos(math.radians(30)))
    g = pixel_gsd_cm(cam, c, right, up, fwd, p[None, :], np.array([[0.0, -1.0, 0.0]]))
    assert g[0] == pytest.approx(cam.gsd_cm(4.0 / math.cos(math.radians(30))) / math.cos(math.radians(30)), rel=1e-9)
    # a second wall 2 m in front hides the first
    occ = Occluders(np.array([[-10.0, 0.0], [-10.0, -2.0]]), np.array([[10.0, 0.0], [10.0, -2.0]]), np.array([20.0, 20.0]),
                    [("a", "face 0"), ("b", "face 0")], [], np.zeros((0, 4)), [], [])
    pts = np.array([[0.0, 0.0, 5.0]])
    view = photo_view(cam, occ, pts, np.array([[0.0, -1.0, 0.0]]), np.array([0.0, -4.0, 5.0]), 0.0, 0.0)
    assert not view.seen[0]


def test_photos_are_matched_in_order_and_the_unmatched_are_said():
    planned = np.array([[0, 0, 0], [2, 0, 0], [4, 0, 0], [6, 0, 0]], float)
    taken = np.array([[0.1, 0, 0], [4.2, 0, 0], [30, 0, 0], [6.0, 0.1, 0]], float)
    assert match_in_order(planned, taken) == [(0, 0), (2, 1), (3, 3)]


# ---------------------------------------------------------------- the judgement from logs

def test_photos_taken_at_the_planned_ones_cover_the_hall_and_pass(tmp_path, hall):
    r = judged(tmp_path, hall)
    ph = r["photos"]
    assert ph["planned"] == ph["taken"] == ph["matched"] > 20 and not ph["missing"] and not ph["extra"]
    # judged on SITL's truth (SIM, 10 Hz, interpolated: a corner flown at 2 m/s is cut by up to 0.1 m); the log's
    # own photo positions are the planned ones
    assert r["measured_on"] == "truth" and ph["position_error_m"]["max"] < 0.15 and ph["pointing_error_deg"]["max"] < 0.05
    assert max(p["position_error_estimate_m"] for p in ph["list"]) < 0.02
    assert r["coverage"]["overall_share"] >= 0.95, r["coverage"]["faces"]
    assert {f["face"] for f in r["coverage"]["faces"]} == {"face 0", "face 1", "face 2", "face 3", "roof"}
    assert r["passed"], [c for c in r["checks"] if not c["passed"]]
    assert r["log"]["photo_message"] == "CAM" and r["log"]["mount_angles"].startswith("MNT")
    assert all(p["pointing"]["pitch"].startswith("MNT") for p in ph["list"])
    # as planned: 1 - 1.74 / 6 along a 10 m face (four photos over it and the margin beyond either end,
    # surface.edge_margin), to the sample grid's cell (0.28 m)
    m = edge_margin(4.3757)
    assert r["overlap"]["front"]["min"] == pytest.approx(1 - (10 + 2 * m - 6.0) / 3 / 6.0, abs=0.05)
    assert r["overlap"]["side"]["min"] >= 0.6 and not r["overlap"]["front"]["below_required"]


@pytest.mark.parametrize("fault,name", [({"drop": (5,)}, "inspection_photos_taken"),
                                        ({"offsets": {5: (0.0, -2.0, 0.0)}}, "inspection_position"),
                                        ({"yaw_off": {5: 10.0}}, "inspection_pointing")])
def test_a_missing_a_displaced_and_a_yawed_photo_fail_their_check_naming_it(tmp_path, hall, fault, name):
    r = judged(tmp_path, hall, **fault)
    c = check(r, name)
    assert not c["passed"] and "photo 5 (" in c["what"], c
    assert not r["passed"]
    if name == "inspection_position":
        assert c["value"] == pytest.approx(2.0, abs=0.02)
    if name == "inspection_pointing":
        assert c["value"] == pytest.approx(10.0, abs=0.05)
    if name == "inspection_photos_taken":
        assert [m["planned_index"] for m in r["photos"]["missing"]] == [5]


def test_a_face_nobody_photographed_is_listed_with_its_heights(tmp_path, hall):
    sc, doc, _, _ = hall
    south = [k for k, q in enumerate(doc["inspection"]["photos"]) if q["face"] == "face 0"]
    r = judged(tmp_path, hall, drop=tuple(south))
    face = next(f for f in r["coverage"]["faces"] if f["face"] == "face 0")
    assert face["covered_share"] < 0.05
    band = [u for u in r["coverage"]["unphotographed"] if u["face"] == "face 0"]
    assert band and band[0]["height_m"][0] == pytest.approx(0.0, abs=0.3) and band[0]["height_m"][1] == pytest.approx(6.0, abs=0.3)
    assert not check(r, "inspection_coverage")["passed"]


def test_the_solo_gimbal_s_joint_angles_give_the_camera_s_axis_before_mnt_s_target(tmp_path, hall):
    """The Solo's MAVLink gimbal: GMB1's joints turn the vehicle's attitude into the camera's axis. Where they moved
    to the plan (4.0.7 SITL's simulated gimbal), the photos pass on them; where the joints stayed at 0 while MNT
    logs the target as the actual angle (V4.7.0-dev's AP_Mount_SoloGimbal and its simulated gimbal), the roof's
    photos looking down are judged level and fail: MNT is not what the gimbal did."""
    sc, doc, _, _ = hall
    assert any(q["gimbal_pitch_deg"] == -90.0 for q in doc["inspection"]["photos"])
    for old in (False, True):  # 4.x's CAM with MNT beside, 4.0's without
        r = judged(tmp_path, hall, old=old, gimbal="moved")
        assert r["log"]["mount_angles"].startswith("GMB1") and r["log"]["records"]["GMB1"] > 20
        assert all(p["pointing"]["pitch"].startswith("GMB1") and not p["pointing_commanded"] for p in r["photos"]["list"])
        assert r["photos"]["pointing_error_deg"]["max"] < 0.01 and r["passed"], [c for c in r["checks"] if not c["passed"]]
    r = judged(tmp_path, hall, gimbal="stuck")
    c = check(r, "inspection_pointing")
    assert not c["passed"] and c["value"] == pytest.approx(90.0, abs=0.01), c
    down = [p for p in r["photos"]["list"] if doc["inspection"]["photos"][p["planned_index"]]["gimbal_pitch_deg"] == -90.0]
    assert down and all(abs(p["camera_pitch_deg"]) < 0.01 for p in down)


def test_gimbal_pose_turns_the_vehicle_by_the_joints_in_312_order():
    """gimbal_pose against the axis worked by hand: elevation pitches the camera in the vehicle's frame (so the
    vehicle's own pitch adds), the azimuth joint turns it right of the nose, the roll joint rolls the image."""
    assert gimbal_pose((0, 0, 90), (0, math.radians(-30), 0)) == pytest.approx((90.0, -30.0, 0.0), abs=1e-9)
    assert gimbal_pose((0, 10, 90), (0, math.radians(-30), 0))[1] == pytest.approx(-20.0, abs=1e-9)
    assert gimbal_pose((0, 0, 350), (0, 0, math.radians(15))) == pytest.approx((5.0, 0.0, 0.0), abs=1e-9)
    assert gimbal_pose((0, 0, 0), (math.radians(4), 0, 0))[2] == pytest.approx(4.0, abs=1e-9)
    # straight down from a vehicle yawed 30 degrees: the axis is down whatever the yaw
    assert gimbal_pose((0, 0, 30), (0, math.radians(-90), 0))[1] == pytest.approx(-90.0, abs=1e-6)


def test_a_3x_log_without_mount_angles_uses_the_commanded_pitch_and_says_so(tmp_path, hall):
    r = judged(tmp_path, hall, old=True)
    assert r["log"]["mount_angles"].startswith("none in the log")
    assert all(p["pointing"]["pitch"].startswith("commanded") for p in r["photos"]["list"])
    assert all(p["pointing_commanded"] for p in r["photos"]["list"])
    assert r["passed"]


def test_a_3x_log_s_tilt_servo_output_gives_the_pitch_where_no_mount_record_does(tmp_path, hall):
    r = judged(tmp_path, hall, old=True, servo=True)
    assert r["log"]["mount_angles"].startswith("no mount record; the pitch from the tilt servo's output (RCOU.C6")
    assert all(p["pointing"]["pitch"].startswith("servo output") and not p["pointing_commanded"] for p in r["photos"]["list"])
    assert r["photos"]["pointing_error_deg"]["max"] < 0.1  # one microsecond of PWM is 0.14 degrees of tilt
    assert r["passed"]


def test_without_any_mount_angle_the_mission_s_mount_command_is_the_pitch_and_said(tmp_path, hall):
    """A 3.x log with neither MNT nor a tilt servo, whose mission's item 2 is DO_MOUNT_CONTROL pitch -30: every photo's
    pitch is that command, said so, and the pointing check fails on the photos planned level (30 degrees)."""
    from dataclasses import replace

    from mission.items import build_mission

    sc, doc, path_enu, _ = hall
    items = build_mission(doc["waypoints"], 2.0, "land")
    items = [replace(i, command=205, param1=-30.0, param2=0.0, param3=0.0) if i.seq == 2 else i for i in items]
    log, _ = dataflash_flight(doc, sc, tmp_path / "m.BIN", formats=OLD_CAM_FORMATS, mission_items=items,
                              extra_records=photo_records(doc, path_enu, sc, old=True))
    r = judge(doc, sc, read_vehicle_log(log, sc.frame), log).report
    assert all(p["pointing"]["pitch"] == "commanded: the mission's DO_MOUNT_CONTROL (seq 2) pitch" for p in r["photos"]["list"])
    level = [p for p in r["photos"]["list"] if doc["inspection"]["photos"][p["planned_index"]]["gimbal_pitch_deg"] == 0]
    assert level and all(p["pointing_error_deg"] == pytest.approx(30.0, abs=0.01) for p in level)
    assert not check(r, "inspection_pointing")["passed"]


def test_analyze_log_writes_the_inspection_and_another_station_s_mission_is_judged_on_coverage(tmp_path, hall, capsys):
    sc, doc, _, plan = hall
    log = flown_log(tmp_path, hall)
    out = tmp_path / "out"
    assert analyze_command(["--plan", str(plan), "--log", str(log), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    rep = json.loads((out / "report.json").read_text())
    assert rep["inspection"]["photos"]["matched"] == len(doc["inspection"]["photos"]) and rep["passed"]
    assert "## Inspection" in (out / "report.md").read_text()
    assert (out / "inspection.png").stat().st_size > 10_000 and (out / "recording.rrd").is_file()
    assert "inspection: 100.0 % of the asked faces" in printed
    # the photos against the plan's structures alone (another station's mission): coverage and GSD, nothing matched
    assert analyze_command(["--plan", str(plan), "--log", str(log), "--out", str(tmp_path / "cov"), "--inspection-only"]) == 0
    rep = json.loads((tmp_path / "cov" / "report.json").read_text())
    assert rep["inspection"]["photos"]["judged_against_plan"] is False and rep["inspection"]["photos"]["matched"] == 0
    assert [c["name"] for c in rep["checks"]] == ["inspection_coverage"] and rep["passed"]
    assert "coverage and GSD only" in " ".join(rep["inspection"]["notes"])
    assert "wrote" in capsys.readouterr().out


def test_a_log_with_another_mission_is_refused_in_one_line_pointing_at_inspection_only(tmp_path, hall, capsys):
    sc, doc, path_enu, plan = hall
    other = {**doc, "waypoints": doc["waypoints"][:5], "path_enu": doc["path_enu"][:5]}
    log, _ = dataflash_flight(other, sc, tmp_path / "other.BIN", formats=CAM_FORMATS)
    assert analyze_command(["--plan", str(plan), "--log", str(log), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "mission" in err[0] and "--inspection-only" in err[0], err
    assert not (tmp_path / "o").exists()


def test_a_flown_run_s_report_judges_its_photos_and_keeps_them_in_the_geo_files(tmp_path, hall):
    """A run directory as a SITL flight leaves it (plan.json, flown.csv, run.json and its .BIN): the analysis judges
    the photos from the .BIN, fails on a missing one, and plan.geojson/plan.kml keep the planned photos."""
    doc = hall[1]
    run = flown_run(tmp_path, hall)
    a = analyze_and_report(run)
    r = a.report
    assert r["inspection"]["photos"]["missing"][0]["planned_index"] == 3
    assert "inspection_photos_taken" in r["failed_checks"] and not r["passed"]
    assert (run / "inspection.png").is_file() and "## Inspection" in (run / "report.md").read_text()
    geo = json.loads((run / "plan.geojson").read_text())
    assert sum(1 for f in geo["features"] if f["properties"].get("role") == "photo") == len(doc["inspection"]["photos"])
    assert "<name>photos</name>" in (run / "plan.kml").read_text()
    write_recording(run, a)
    entities = static_data(run / "recording.rrd")
    assert "/world/inspection/coverage" in entities and "/world/inspection/planned" in entities


@pytest.mark.parametrize("only", [False, True])
def test_a_plan_whose_inspection_cannot_be_read_is_one_line_naming_it_and_writes_nothing(tmp_path, hall, capsys, only):
    sc, doc, _, _ = hall
    log = flown_log(tmp_path, hall)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**doc, "inspection": {**doc["inspection"], "camera": "potato"}}))
    args = ["--plan", str(bad), "--log", str(log), "--out", str(tmp_path / "o")] + (["--inspection-only"] if only else [])
    assert analyze_command(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and "inspection.camera" in err[0], err
    assert not (tmp_path / "o").exists()


def test_a_log_whose_scans_were_flown_slower_is_this_plan_s_mission(tmp_path, hall):
    """From 2026-12-25 the scans fly at SCAN_SPEED_M_S (a DO_CHANGE_SPEED each way, issue 31): such a log's mission
    is the plan's, at the log's own scan speed; one with the slower leg elsewhere is not."""
    from dataclasses import replace

    from mission.analysis.logcheck import check_mission
    from mission.analysis.logs import VehicleLogError
    from mission.items import DO_CHANGE_SPEED, build_mission, scan_ranges

    sc, doc, path_enu, _ = hall
    photos, scans = doc["inspection"]["photos"], scan_ranges(doc["inspection"])
    assert scans
    for speed in (2.0, 1.5):
        items = build_mission(doc["waypoints"], 5.0, "land", photos=photos, mount="roi", scans=scans, scan_speed=speed)
        log, _ = dataflash_flight(doc, sc, tmp_path / f"s{speed}.BIN", formats=CAM_FORMATS, mission_items=items)
        got = check_mission(read_vehicle_log(log, sc.frame), doc)
        assert got["matches"] and got["items"] == len(items) and got["speed_m_s"] == 5.0
    slow = next(i.seq for i in items if i.command == DO_CHANGE_SPEED and i.seq > 2)
    moved = [replace(i, seq=i.seq - 1) if i.seq == slow + 1 else replace(i, seq=i.seq + 1) if i.seq == slow else i
             for i in items]
    log, _ = dataflash_flight(doc, sc, tmp_path / "moved.BIN", formats=CAM_FORMATS, mission_items=sorted(moved, key=lambda i: i.seq))
    with pytest.raises(VehicleLogError, match="not this plan's mission"):
        check_mission(read_vehicle_log(log, sc.frame), doc)
