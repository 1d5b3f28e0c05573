"""An inspection flown in real ArduCopter SITL (skipped without a binary; once per binary of $ARDUCOPTER_SITL_MATRIX):
one mast, its photos round it (two layers of eight: docs/inspection.md, "The scan") and one of its top looking down,
planned and flown in one command with SITL's servo gimbal and servo camera trigger (sitl/gimbal.py). The vehicle's
own DataFlash log must hold a CAM message per planned photo, each taken within 1 m of the photo's position, the
vehicle's heading within 3 degrees of the planned gimbal yaw (the Solo's gimbal has no yaw axis) and the mount's
pitch within 3 degrees of the planned one: MNT's Pitch on 4.x, the tilt servo's output (RCOU.C6, no mount message
before) on 3.5-4.0, plus the vehicle's pitch (ATT)."""
import json
import math
import subprocess
import sys

import pytest

from sitl import gimbal
from sitl.generations import binary_version
from sitl_support import free_instance

pytestmark = [pytest.mark.sitl, pytest.mark.slow, pytest.mark.sitl_matrix]
CLI = [sys.executable, "-m", "mission.cli"]
POSITION_M, ANGLE_DEG = 1.0, 3.0
M_PER_DEG = 111_320.0

MAST = {"name": "mast", "area": {"corner_a": {"lat": 12.18460, "lon": 109.16340, "alt": 2.0},
                                 "corner_b": {"lat": 12.18425, "lon": 109.16375, "alt": 20.0}},
        "altitude": {"min": 2.0, "max": 20.0},
        "start": {"lat": 12.184333, "lon": 109.163583, "alt": 5.0}, "goal": {"lat": 12.184333, "lon": 109.1637, "alt": 5.0},
        "obstacles": [{"lat": 12.18445, "lon": 109.163583, "radius": 0.5, "height": 5}], "safety_margin": 1.0,
        "waypoints": 1,
        "inspect": {"targets": [{"obstacle": 0, "roof": True}], "camera": "generic", "gsd_cm": 0.2,
                    "overlap": {"front": 50, "side": 50}}}


def photos_in_log(path) -> list[dict]:
    """Each CAM (or TRIG) message of a DataFlash log with the mount's pitch and the vehicle's attitude at that moment."""
    from pymavlink import DFReader

    log = DFReader.DFReader_binary(str(path))
    last: dict = {}
    out = []
    while (m := log.recv_match(type=["CAM", "TRIG", "MNT", "RCOU", "ATT"])) is not None:
        kind = m.get_type()
        if kind not in ("CAM", "TRIG"):
            last[kind] = m
            continue
        d = m.to_dict()
        yaw = d.get("Y", d.get("Yaw"))  # 4.4's CAM names them R, P, Y
        att = last.get("ATT")
        if "MNT" in last:
            pitch, how = float(last["MNT"].Pitch), "MNT.Pitch"
        else:  # before 4.x's MNT: the tilt servo's angle (body frame) plus the vehicle's pitch
            body = gimbal.tilt_from_pwm(getattr(last["RCOU"], f"C{gimbal.TILT_SERVO}"))
            pitch, how = body + (float(att.Pitch) if att is not None else 0.0), f"RCOU.C{gimbal.TILT_SERVO} + ATT.Pitch"
        out.append({"type": kind, "lat": d["Lat"], "lon": d["Lng"], "rel_alt": d["RelAlt"], "yaw": float(yaw),
                    "pitch": pitch, "pitch_from": how, "t_s": d["TimeUS"] / 1e6})
    return out


def errors(photo: dict, taken: dict) -> tuple[float, float, float]:
    """(position error m, heading error deg, mount pitch error deg) of a photo as taken against as planned."""
    north = (taken["lat"] - photo["lat"]) * M_PER_DEG
    east = (taken["lon"] - photo["lon"]) * M_PER_DEG * math.cos(math.radians(photo["lat"]))
    up = taken["rel_alt"] - photo["alt"]
    yaw = (taken["yaw"] - photo["gimbal_yaw_deg"] + 180.0) % 360.0 - 180.0
    return math.sqrt(north ** 2 + east ** 2 + up ** 2), abs(yaw), abs(taken["pitch"] - photo["gimbal_pitch_deg"])


@pytest.fixture(scope="module")
def flown(sitl_binary, tmp_path_factory):
    base = tmp_path_factory.mktemp("inspection")
    (base / "mast.json").write_text(json.dumps(MAST))
    out = base / "run"
    cmd = [*CLI, "--sitl", "--sitl-binary", str(sitl_binary), "--instance", str(free_instance(prefer=range(40, 50))),
           "--speedup", "5", "--scenario", str(base / "mast.json"), "--max-fes", "20000", "--out", str(out), "--no-progress"]
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=420)
    return out, p.returncode, p.stdout


def test_every_planned_photo_is_taken_where_and_as_planned(flown, sitl_binary):
    out, code, output = flown
    run = json.loads((out / "run.json").read_text())
    assert run["verify"]["verified"], output
    assert run["flight"]["current"] == run["mission_items"][-1]["seq"] or \
        run["mission_items"][-1]["seq"] in run["flight"]["reached"], output
    assert "camera_gimbal" in run["sitl"], run["sitl"]
    photos = json.loads((out / "plan.json").read_text())["inspection"]["photos"]
    assert len(photos) >= 5 and any(p["gimbal_pitch_deg"] < -80 for p in photos)
    taken = photos_in_log(out / run["sitl"]["files"]["dataflash_log"])
    version = binary_version(sitl_binary)
    assert len(taken) == len(photos), (version, taken)
    worst = [0.0, 0.0, 0.0]
    for k, (photo, shot) in enumerate(zip(photos, taken)):
        pos, yaw, pitch = errors(photo, shot)
        print(f"{'.'.join(map(str, version or ()))} photo {k}: {shot['type']} at {shot['t_s']:.1f} s, position {pos:.2f} m, "
              f"heading {shot['yaw']:.2f} (planned {photo['gimbal_yaw_deg']:.2f}, {yaw:.2f} off), mount pitch "
              f"{shot['pitch']:.2f} from {shot['pitch_from']} (planned {photo['gimbal_pitch_deg']:.1f}, {pitch:.2f} off)")
        worst = [max(a, b) for a, b in zip(worst, (pos, yaw, pitch))]
    print(f"worst: position {worst[0]:.2f} m, heading {worst[1]:.2f} deg, pitch {worst[2]:.2f} deg over {len(photos)} photos")
    assert worst[0] <= POSITION_M and worst[1] <= ANGLE_DEG and worst[2] <= ANGLE_DEG, worst


@pytest.fixture(scope="module")
def flown_mavlink_gimbal(sitl_binary, tmp_path_factory):
    """The same mast flown with the Solo's MAVLink gimbal simulation (``--sitl-gimbal mavlink``: SITL's --gimbal
    through sitl/solo_gimbal.py's relay on TCP 5762, which the command claims itself). Only where the simulation
    points the camera (docs/inspection.md, "The Solo's MAVLink gimbal"): 3.5, 3.6 (the relay serving its parameters)
    and 4.0; V4.7.0-dev's simulated gimbal is held to the vehicle's body (SIM_Gimbal.cpp's init_done is never set)."""
    version = binary_version(sitl_binary)
    if version is None or tuple(version[:2]) not in {(3, 5), (3, 6), (4, 0)}:
        pytest.skip(f"SITL's simulated MAVLink gimbal points no camera on {version}: flown where it does, 3.5, 3.6 "
                    "and 4.0 (docs/inspection.md, The Solo's MAVLink gimbal)")
    from sitl.slots import claim_port
    from sitl.solo_gimbal import GIMBAL_PORT

    probe = claim_port([GIMBAL_PORT])  # the flight claims it itself: here only whether it is free now
    if probe is None:
        pytest.skip(f"TCP {GIMBAL_PORT} (the simulated gimbal's) is held by another run")
    probe.release()
    base = tmp_path_factory.mktemp("inspection-mavlink-gimbal")
    (base / "mast.json").write_text(json.dumps(MAST))
    out = base / "run"
    cmd = [*CLI, "--sitl", "--sitl-binary", str(sitl_binary), "--sitl-gimbal", "mavlink",
           "--instance", str(free_instance(prefer=range(40, 50))), "--speedup", "5", "--scenario", str(base / "mast.json"),
           "--max-fes", "20000", "--out", str(out), "--no-progress"]
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=420)
    return out, p.returncode, p.stdout


def test_the_solo_mavlink_gimbal_points_every_photo_and_the_judgement_reads_its_joints(flown_mavlink_gimbal):
    """The relay set the gimbal's GMB_K_RATE and the gimbal echoed it; the log holds the gimbal's own GMB1; the report
    judges every photo's pointing from it (not from the commanded pitch), the roof photo looking down by the
    gimbal's elevation joint, and passes: every photo within 1 m and 3 degrees, the faces covered."""
    from pymavlink import DFReader

    out, code, output = flown_mavlink_gimbal
    run = json.loads((out / "run.json").read_text())
    cg = run["sitl"]["camera_gimbal"]
    assert cg["gimbal"] == "mavlink" and cg["relay"]["k_rate_echoed"] == 2.0, cg
    assert "--gimbal" in run["sitl"]["command"]
    assert json.loads((out / "plan.json").read_text())["inspection"]["gimbal_up_deg"] == 0.0  # planned for it
    log = DFReader.DFReader_binary(str(out / run["sitl"]["files"]["dataflash_log"]))
    elevations = []
    while (m := log.recv_match(type=["GMB1"])) is not None:
        elevations.append(math.degrees(m.jy))
    assert elevations and min(elevations) < -80, (len(elevations), min(elevations or [0]))  # it moved: the roof
    r = json.loads((out / "report.json").read_text())["inspection"]
    assert r["log"]["mount_angles"].startswith("GMB1"), r["log"]
    photos = r["photos"]
    assert photos["planned"] == photos["matched"] >= 5, photos
    assert all(p["pointing"]["pitch"].startswith("GMB1") and not p["pointing_commanded"] for p in photos["list"])
    assert min(p["camera_pitch_deg"] for p in photos["list"]) < -85
    assert photos["position_error_m"]["max"] <= POSITION_M and photos["pointing_error_deg"]["max"] <= ANGLE_DEG, photos
    assert code == 0 and all(c["passed"] for c in r["checks"]), (output[-3000:], r["checks"])
