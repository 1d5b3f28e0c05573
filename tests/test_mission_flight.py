"""Flights through the real CLI entry (mission.cli.main) against the loopback MAVLink test vehicle:
the safety gate's refusals, a whole flight with its records, the vehicle clock in flown.csv, and
Ctrl-C leaving the vehicle in LOITER. The vehicle is a protocol test double (tests/fakevehicle.py)."""
import asyncio
import io
import json
import signal
import sys
import time

import numpy as np
import pytest

from fakevehicle import COPTER_MODES, FakeVehicle
from mission.cli import main
from mission.vehicle.fly import fly, new_state
from mission.items import MISSION_TYPE_FENCE, build_mission
from mission.vehicle.mavsdk_link import MavsdkLink as Link
from mission.vehicle.readiness import wait_ready
from mission.flown import COLUMNS, read_flown
from mission.vehicle.recorder import Recorder
from mission.vehicle.upload import upload_verified
from mission_plans import AROUND, HOME, THROUGH, plan_doc, write_plan
from mstlbo.world.scenario import scenario_from_dict
from sitl_support import cli_process

MAV_CMD_DO_SET_MODE, MAV_CMD_ARM, MAV_CMD_MISSION_START, MAV_CMD_SET_INTERVAL = 176, 400, 300, 511


def fly_cli(vehicle, tmp_path, *extra, plan_path=AROUND):
    plan = write_plan(tmp_path / "in", plan_path)
    out = tmp_path / "run"
    code = main(["--connect", vehicle.url, "--plan", str(plan), "--out", str(out), "--no-progress", *extra])
    run = json.loads((out / "run.json").read_text())
    return code, out, run


def mission_uploads(vehicle):
    return [m for m in vehicle.got("MISSION_COUNT") if m.get("mission_type", 0) == 0]


def test_a_whole_flight(fake_vehicle, tmp_path):
    fake_vehicle.prearm_failures = 2  # the first two arming attempts fail pre-arm checks
    code, out, run = fly_cli(fake_vehicle, tmp_path, "--yes")
    assert code == 0, run.get("error")
    assert run["status"] == "ok" and run["exit_code"] == 0
    assert run["verify"]["verified"] and run["fence"]["status"] == "enabled"
    assert len(fake_vehicle.commands(MAV_CMD_ARM)) >= 3  # retried while pre-arm failed
    assert any(c["param2"] == COPTER_MODES["AUTO"] for c in fake_vehicle.commands(MAV_CMD_DO_SET_MODE))
    assert fake_vehicle.commands(MAV_CMD_MISSION_START)
    assert any(c["param1"] == 33 for c in fake_vehicle.commands(MAV_CMD_SET_INTERVAL))
    for name in ("plan.json", "mission.waypoints", "plan.png", "flown.csv", "run.json"):
        assert (out / name).exists(), name
    assert (out / "flown.csv").read_text().splitlines()[0] == ",".join(COLUMNS)
    f = read_flown(out / "flown.csv")
    assert np.all(np.diff(f["t"]) > 0)
    assert f["seq"].max() == len(run["mission_items"]) - 1  # reached the land item
    goal = plan_doc(AROUND)["path_enu"][-1]
    assert np.hypot(f["east"][-1] - goal[0], f["north"][-1] - goal[1]) < 0.5 and f["up"][-1] < 0.5
    assert f["up"].max() == pytest.approx(6.0, abs=0.2)  # the plan's highest point
    assert not fake_vehicle.armed  # landed and disarmed
    # The vehicle's clock runs 10x the wall here: t must follow it, not the wall.
    assert run["flight"]["vehicle_s"] > 5 * run["flight"]["wall_s"]
    assert set(run["phases"]) >= {"plan", "connect", "readiness", "fence", "upload_verify", "flight"}
    # The fence parameters were set for the flight and put back once the vehicle had disarmed.
    assert run["fence"]["previous"] == {"FENCE_ALT_MAX": 100.0, "FENCE_TYPE": 7.0, "FENCE_ENABLE": 0.0}
    assert [fake_vehicle.params[k] for k in ("FENCE_ALT_MAX", "FENCE_TYPE", "FENCE_ENABLE")] == [100.0, 7.0, 0.0]
    assert run["fence"]["restore"].startswith("restored") and "failed" not in run["fence"]["restore"]
    # It had no fence polygon of its own: it has none again (an empty upload used to be refused by MAVSDK,
    # NO_MISSION_AVAILABLE, which left the flight's polygon on the vehicle).
    assert run["fence"]["polygon_uploaded"] and fake_vehicle.missions[MISSION_TYPE_FENCE] == []
    assert run["analysis"]["passed"] and (out / "report.json").exists() and (out / "recording.rrd").exists()


def test_recording_follows_the_vehicle_clock_at_10_hz(tmp_path):
    with FakeVehicle(home=HOME, time_scale=4.0) as vehicle:
        vehicle.honour_intervals = False
        vehicle.rates[33] = 10.0  # it sends positions at 10 Hz of its own time, whatever it is asked
        code, out, run = fly_cli(vehicle, tmp_path, "--yes")
    assert code == 0, run.get("error")
    t = read_flown(out / "flown.csv")["t"]
    dt = np.diff(t)
    assert np.all(dt > 0)
    assert (len(t) - 1) / (t[-1] - t[0]) >= 9.5
    assert np.median(dt) == pytest.approx(0.1, abs=0.02)
    assert t[-1] == pytest.approx(run["flight"]["vehicle_s"], abs=0.01)
    assert run["flight"]["vehicle_s"] > 2.5 * run["flight"]["wall_s"]  # 4x: the vehicle's seconds, not the wall's


def test_infeasible_plan_is_refused_before_any_upload(fake_vehicle, tmp_path):
    code, _, run = fly_cli(fake_vehicle, tmp_path, "--yes", plan_path=THROUGH)
    assert code == 1 and run["status"] == "refused" and "not feasible" in run["error"]
    assert mission_uploads(fake_vehicle) == [] and fake_vehicle.commands(MAV_CMD_ARM) == []


def photo(waypoint=1, pitch=0.0, yaw=0.0, target="t", **kw):
    """A photo as plan.json's inspection.photos holds it (its position is not the items' business: the waypoint's is)."""
    return {"waypoint": waypoint, "lat": 0.0, "lon": 0.0, "alt": 5.0, "gimbal_pitch_deg": pitch, "gimbal_yaw_deg": yaw,
            "target": target, "face": "side", "layer": 0, "expected_gsd_cm_px": 1.0, **kw}


@pytest.mark.parametrize("photos, why", [([{"waypoint": 1, "gimbal_pitch_deg": 0.0}], "inspection.photos[0]: lacks lat, lon"),
                                         ([photo(waypoint=9)], "inspection.photos: photo 0: waypoint 9 is not a point"),
                                         ([photo(target=k % 2) for k in range(250)], "more than any ArduCopter we know keeps (1306")])
def test_an_inspection_plan_that_cannot_be_flown_is_refused_before_anything_is_sent(fake_vehicle, tmp_path, capsys,
                                                                                   photos, why):
    """A structure scan's plan.json whose photos cannot be flown (a photo without its gimbal yaw; more items than the
    vehicle keeps): one line, exit 2, nothing sent to the vehicle."""
    plan = write_plan(tmp_path / "in", AROUND)
    doc = json.loads(plan.read_text())
    doc["inspection"] = {"photos": photos}
    plan.write_text(json.dumps(doc))
    code = main(["--connect", fake_vehicle.url, "--plan", str(plan), "--out", str(tmp_path / "run"), "--no-progress", "--yes"])
    err = capsys.readouterr().err
    assert code == 2 and why in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert mission_uploads(fake_vehicle) == [] and fake_vehicle.commands(MAV_CMD_ARM) == []


def test_a_mission_the_vehicle_cannot_keep_is_refused_at_upload_in_one_line_and_nothing_armed(fake_vehicle, tmp_path,
                                                                                            capsys):
    """Above the 650 items a 16 KB board keeps on 4.x: warned before the upload; refused by this vehicle (it says
    its N): one line with its N and the mission's count, exit 1, asked once, never armed."""
    fake_vehicle.mission_items_max = 650
    plan = write_plan(tmp_path / "in", AROUND)
    doc = json.loads(plan.read_text())
    doc["inspection"] = {"photos": [photo(target=k % 2) for k in range(120)]}
    plan.write_text(json.dumps(doc))
    code = main(["--connect", fake_vehicle.url, "--plan", str(plan), "--out", str(tmp_path / "run"), "--no-progress", "--yes"])
    out = capsys.readouterr().out
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    n = len(run["mission_items"])
    assert n > 650 and code == 1 and run["status"] == "failed", (code, run["status"], run.get("error"))
    assert run["error"].startswith(f"the vehicle refused the mission: it keeps at most 650 items, this mission is {n};")
    assert "WARNING: the mission is" in out and "keeps 650 on 4.x" in out
    assert [m["count"] for m in mission_uploads(fake_vehicle)] == [n] and fake_vehicle.commands(MAV_CMD_ARM) == []


def test_the_gimbal_item_per_generation():
    """Chosen once the vehicle has said its version (an inspection flown end to end on four generations:
    tests/test_inspection_sitl.py)."""
    from mission.cli.flight import _mount_for
    from mission.vehicle.firmware import Firmware

    got = {v: _mount_for(Firmware(*v)) for v in ((3, 5), (3, 6), (4, 0), (4, 2), (4, 3), (4, 7))}
    assert got == {(3, 5): "mount_control", (3, 6): "mount_control", (4, 0): "roi", (4, 2): "roi", (4, 3): "gimbal_manager",
                   (4, 7): "gimbal_manager"}
    assert _mount_for(None) == "gimbal_manager"


def test_home_too_far_is_refused(tmp_path):
    with FakeVehicle(home=(HOME[0] + 30 / 111_320, HOME[1], HOME[2]), time_scale=10.0) as vehicle:  # 30 m north
        code, _, run = fly_cli(vehicle, tmp_path, "--yes")
    assert code == 1 and "from the scenario's start" in run["error"]
    assert vehicle.got("MISSION_COUNT") == [] and vehicle.commands(MAV_CMD_ARM) == []


def test_real_vehicle_is_not_armed_without_confirmation(fake_vehicle, tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "stdin", io.StringIO("yes\n"))  # not a terminal: 'yes' on a pipe does not count
    code, _, run = fly_cli(fake_vehicle, tmp_path)
    assert code == 1 and "no terminal" in run["error"]
    assert fake_vehicle.got("MISSION_COUNT") == [] and fake_vehicle.commands(MAV_CMD_ARM) == []


def test_refused_mission_start_disarms_on_the_ground(fake_vehicle, tmp_path):
    fake_vehicle.refuse_start = True
    code, _, run = fly_cli(fake_vehicle, tmp_path, "--yes")
    assert code == 1 and "start the mission" in run["error"]
    assert any(c["param1"] == 0 for c in fake_vehicle.commands(MAV_CMD_ARM)) and not fake_vehicle.armed
    assert run["flight"]["safe_action"] == "disarmed on the ground"


async def test_cancelling_the_flight_switches_to_loiter(tmp_path):
    scenario = scenario_from_dict(plan_doc(AROUND)["scenario"])
    waypoints = plan_doc(AROUND)["waypoints"]
    items = build_mission(waypoints, 2.0, "land")
    with FakeVehicle(home=HOME, time_scale=2.0) as vehicle:
        link = await Link.open(vehicle.url, 10)
        try:
            await wait_ready(link, 10, need_boot=True, say=lambda *_: None)
            await upload_verified(link, items, say=lambda *_: None)
            recorder = Recorder(tmp_path / "flown.csv", scenario.frame)
            state = new_state(items)
            task = asyncio.create_task(fly(link, items, recorder, 300, waypoints[-1], state, say=lambda *_: None))
            async with asyncio.timeout(30):
                # Airborne with a few samples recorded: what is on disk after the cancel is then checkable.
                while recorder.last is None or recorder.last["up"] < 3.0 or recorder.samples <= 5:
                    await asyncio.sleep(0.05)
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task
            recorder.close()
        finally:
            await link.close()
        assert vehicle.mode == COPTER_MODES["LOITER"] and vehicle.armed
    loiter = [c for c in vehicle.commands(MAV_CMD_DO_SET_MODE) if c["param2"] == COPTER_MODES["LOITER"]]
    assert loiter and state.safe_action == "switched to LOITER" and state.final_mode == "LOITER"
    f = read_flown(tmp_path / "flown.csv")
    assert len(f["t"]) == recorder.samples > 5 and f["up"].max() >= 3.0


def test_ctrl_c_on_the_command_line(tmp_path):
    """SIGINT to a real plan-and-fly process mid-flight: LOITER, exit 130, the recording on disk."""
    plan = write_plan(tmp_path / "in", AROUND)
    out = tmp_path / "run"
    with FakeVehicle(home=HOME, time_scale=1.0) as vehicle:
        with cli_process([sys.executable, "-m", "mission.cli", "--connect", vehicle.url, "--plan", str(plan),
                          "--out", str(out), "--yes", "--speed", "2", "--no-progress"]) as proc:
            deadline = time.monotonic() + 60
            while not (vehicle.rel_alt > 3.0 and (out / "flown.csv").exists()
                       and len((out / "flown.csv").read_text().splitlines()) > 3):
                assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()[0] if proc.poll() is not None else "timeout"
                time.sleep(0.05)
            proc.send_signal(signal.SIGINT)
            output, _ = proc.communicate(timeout=30)
        assert proc.returncode == 130, output
        assert vehicle.mode == COPTER_MODES["LOITER"] and vehicle.armed
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "interrupted" and run["flight"]["final_mode"] == "LOITER"
    rows = (out / "flown.csv").read_text().splitlines()
    assert rows[0] == ",".join(COLUMNS) and len(rows) - 1 == run["flight"]["samples"] > 3


def test_missing_sitl_binary_is_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["--sitl", "--sitl-binary", str(tmp_path / "nope"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0] and not out.exists()  # checked before planning: nothing written


def test_a_closed_stdout_does_not_end_the_flight(tmp_path):
    """`plan-and-fly --connect ... | head`: whatever read the output is gone from the first line on.
    The flight still goes on to the end, watched and recorded (before, the first line raised
    BrokenPipeError: the run failed, and one closed after take-off left run.json 'running')."""
    import os
    import subprocess

    plan = write_plan(tmp_path / "in", AROUND)
    out = tmp_path / "run"
    read, write = os.pipe()
    os.close(read)  # nobody reads: every write to stdout fails with EPIPE
    with FakeVehicle(home=HOME, time_scale=10.0) as vehicle:
        try:
            r = subprocess.run([sys.executable, "-m", "mission.cli", "--connect", vehicle.url, "--plan", str(plan),
                                "--out", str(out), "--yes", "--no-progress", "--no-viewer"],
                               stdout=write, stderr=subprocess.PIPE, text=True, timeout=120)
        finally:
            os.close(write)
        assert not vehicle.armed  # landed and disarmed: it was watched to the end
    run = json.loads((out / "run.json").read_text())
    assert (r.returncode, run["status"], run["exit_code"]) == (0, "ok", 0), r.stderr
    assert "Traceback" not in r.stderr and "BrokenPipeError" not in r.stderr, r.stderr
    assert r.stderr.count("standard output was closed") == 1, r.stderr
    assert run["analysis"]["passed"] and (out / "report.md").exists()


def test_a_take_off_that_ends_low_still_starts_at_the_start(tmp_path):
    """ArduCopter 3.5 and 3.6 complete NAV_TAKEOFF about 2 m below its altitude and head for the next item while
    still climbing (issue 29: 2.14 m and 1.89 m from the start at altitude, "FAILED: reached_start"). The
    mission's start item brings the vehicle to the start at altitude first: reached, and held, before the first leg."""
    from mission.items import START_HOLD_S

    with FakeVehicle(home=HOME, time_scale=5.0) as vehicle:
        vehicle.takeoff_done_below = 2.0
        code, out, run = fly_cli(vehicle, tmp_path, "--yes", "--speed", "2")
    report = json.loads((out / "report.json").read_text())
    assert code == 0 and report["passed"], (run.get("error"), report["failed_checks"])
    w = report["window"]
    assert w["start_method"] == "geometric" and w["reached_start"] and w["start_offset_m"] < 0.1
    f = read_flown(out / "flown.csv")
    at_start = f["seq"] == 3  # the start item: the vehicle climbs the last 2 m there, then holds
    assert run["mission_items"][3]["param1"] == START_HOLD_S and f["t"][at_start][-1] - f["t"][at_start][0] >= START_HOLD_S
    start = np.asarray(plan_doc(AROUND)["path_enu"][0])
    left = np.nonzero(f["seq"] >= 4)[0][0] - 1  # the last sample before the first leg: at the start, at altitude
    assert np.linalg.norm(np.array([f["east"][left], f["north"][left], f["up"][left]]) - start) < 0.1
