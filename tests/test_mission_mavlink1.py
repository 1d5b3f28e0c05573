"""UDP, MAVLink 1 and older firmware, against the loopback test vehicle (tests/fakevehicle.py, a protocol
double) sending UDP as a Solo's controller does: one vehicle locked onto and answered alone, the
backend chosen from the framing of the vehicle's heartbeats, forced MAVLink 2 refused in one line,
and each ArduCopter generation flown with its fallbacks or refused before consent."""
import asyncio
import json
import threading
import time

import pytest

from fakevehicle import FakeVehicle
from mission.cli import main
from mission.items import from_wpl
from mission.vehicle.connect import open_link
from mission.vehicle.link import LinkError
from mission.vehicle.transport import Transport
from sitl_support import free_udp_port
from mission_plans import AROUND, HOME, write_plan

MAV_CMD_DO_SET_MODE, MAV_CMD_ARM, MAV_CMD_GET_HOME = 176, 400, 410
# ArduCopter 4.7 over MAVLink 1: no FENCE_POINT, so the FENCE_TOTAL probe is never answered (the fence is the altitude
# and a circle); it waits 1 s for that, not the default 5. Older generations answer it and keep the default.
NO_FENCE_POINT = ("--fence-probe-wait", "1")


def fly_udp(tmp_path, port, *extra, where="127.0.0.1"):
    plan = write_plan(tmp_path / "in", AROUND)
    out = tmp_path / "run"
    code = main(["--udp", f"{where}:{port}", "--plan", str(plan), "--out", str(out), "--no-progress", *extra])
    return code, out, json.loads((out / "run.json").read_text())


def test_one_vehicle_is_locked_onto_and_answered_alone(tmp_path):
    """Two senders on the port, both system 1 (two Solos, or a Solo and a stray simulator): the first
    autopilot heard is flown; the other never receives a single byte, and none of its positions is
    recorded (it stands 30 m north, so any mixing would show)."""
    port = free_udp_port()
    far = (HOME[0] + 30 / 111_320, HOME[1], HOME[2])
    second = FakeVehicle(home=far, time_scale=10.0, udp_to=("127.0.0.1", port))
    with FakeVehicle(home=HOME, time_scale=10.0, udp_to=("127.0.0.1", port)) as first:
        def second_appears():  # once we have answered the first: it was the first autopilot heard
            deadline = time.monotonic() + 30
            while not first.received and time.monotonic() < deadline:
                time.sleep(0.01)
            second.start()
        threading.Thread(target=second_appears, daemon=True).start()
        try:
            code, out, run = fly_udp(tmp_path, port, "--yes")
            assert second.up_s > 1.0  # it was there, talking, for the flight
        finally:
            second.stop()
    assert code == 0, run.get("error")
    assert second.received == [] and second.peers == set()
    assert first.commands(MAV_CMD_ARM) and run["vehicle_lock"]["address"] == f"127.0.0.1:{first.port}"
    rows = (out / "flown.csv").read_text().splitlines()[1:]
    assert rows and max(abs(float(r.split(",")[5])) for r in rows) < 10  # north: never the second vehicle's 30 m
    assert run["vehicle_lock"]["ignored"]["other_addresses"][f"127.0.0.1:{second.port}"] > 0  # heard, counted, dropped


def test_a_mavlink1_vehicle_is_flown_in_mavlink1(tmp_path, capsys):
    """A SoloLink stand-in: every frame the vehicle sends is MAVLink 1, every MAVLink 2 frame it gets is
    dropped. Chosen from its heartbeats, without --mavlink, the whole flight works."""
    port = free_udp_port()
    with FakeVehicle(home=HOME, time_scale=10.0, udp_to=("127.0.0.1", port), mavlink1=True, gimbal=True) as vehicle:
        code, out, run = fly_udp(tmp_path, port, "--yes", *NO_FENCE_POINT)
    assert code == 0, run.get("error")
    assert vehicle.dropped_mavlink2 == 0  # nothing we sent was MAVLink 2
    assert run["vehicle_lock"]["mavlink"] == 1 and run["vehicle_lock"]["backend"] == "pymavlink"
    # ArduCopter 4.7 has no FENCE_POINT and MAVLink 1 no fence mission type: altitude and circle instead.
    assert run["verify"]["verified"] and run["fence"]["status"] == "enabled: altitude and circle only"
    assert run["fence"]["params"]["FENCE_TYPE"] == 3 and run["fence"]["params"]["FENCE_RADIUS"] > 20
    assert vehicle.params["FENCE_ENABLE"] == 0 and vehicle.params["FENCE_RADIUS"] == 300  # restored after landing
    assert not vehicle.armed and run["flight"]["done"]


def test_forced_mavlink2_onto_a_mavlink1_link_is_refused_in_one_line(tmp_path, capsys):
    port = free_udp_port()
    with FakeVehicle(home=HOME, time_scale=10.0, udp_to=("127.0.0.1", port), mavlink1=True) as vehicle:
        code, out, run = fly_udp(tmp_path, port, "--yes", "--mavlink", "2")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "MAVLink 1" in err[0] and "--mavlink 1" in err[0]
    assert vehicle.commands(MAV_CMD_ARM) == [] and vehicle.got("MISSION_COUNT") == []


async def test_udp_host_is_the_vehicles_address_never_bound_here():
    """--udp 10.1.1.1:PORT (the Solo's controller) listens on PORT here and takes only 10.1.1.1:
    binding that address on this machine would fail; a sender on loopback is not the vehicle."""
    port = free_udp_port()
    transport = await Transport(f"udpin://10.1.1.1:{port}").open()
    try:
        with FakeVehicle(home=HOME, time_scale=10.0, udp_to=("127.0.0.1", port)):
            with pytest.raises(LinkError, match="no autopilot heard.*heard only: 127.0.0.1"):
                await transport.wait_lock(1.5)
    finally:
        transport.close()


async def test_solo_profile_warns_when_telemetry_is_not_from_the_controller():
    port = free_udp_port()
    said = []
    with FakeVehicle(home=HOME, time_scale=10.0, udp_to=("127.0.0.1", port), mavlink1=True):
        link = await open_link(f"udpin://0.0.0.0:{port}", 5, solo=True, say=said.append)
        await link.close()
    assert any("not the Solo's controller 10.1.1.1" in s for s in said)


# ---------------------------------------------------------------- firmware generations

def test_opensolo3_firmware_flies_with_the_fallbacks(tmp_path):
    """ArduCopter 3.5 (OpenSolo 3) over MAVLink 1: no DO_SET_MODE (SET_MODE instead), no
    REQUEST_MESSAGE (GET_HOME_POSITION), no SET_MESSAGE_INTERVAL (REQUEST_DATA_STREAM), no fence mission
    type (FENCE_POINT), no 'ArduPilot Ready'."""
    port = free_udp_port()
    with FakeVehicle(home=HOME, time_scale=10.0, udp_to=("127.0.0.1", port), mavlink1=True, firmware=(3, 5),
                     params={"FENCE_ACTION": 0.0}) as vehicle:
        vehicle.stream_home = False  # sent only when asked for: GET_HOME_POSITION must ask
        code, out, run = fly_udp(tmp_path, port, "--yes")
    assert code == 0, run.get("error")
    assert run["autopilot"]["firmware"].startswith("ArduCopter 3.5")
    assert "do_set_mode" in run["autopilot"]["lacks"]
    assert vehicle.got("SET_MODE") and vehicle.got("REQUEST_DATA_STREAM") and vehicle.commands(MAV_CMD_GET_HOME)
    assert run["fence"]["method"] == "FENCE_POINT" and run["fence"]["status"] == "enabled"
    assert len(vehicle.fence_points) == 6 and vehicle.params["FENCE_ACTION"] == 0  # restored after landing
    assert not vehicle.armed and run["flight"]["done"]


def test_stock_solo_firmware_is_refused_before_consent(tmp_path, capsys):
    """3DR's stock firmware is ArduCopter 3.2-based: no MISSION_ITEM_INT, no polygon fence."""
    port = free_udp_port()
    with FakeVehicle(home=HOME, time_scale=10.0, udp_to=("127.0.0.1", port), mavlink1=True, firmware=(3, 2)) as vehicle:
        code, out, run = fly_udp(tmp_path, port)  # no --yes: the refusal must come before the question
    captured = capsys.readouterr()
    assert code == 1 and "About to ARM" not in captured.out
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "3.2" in err[0] and "MISSION_ITEM_INT" in err[0]
    assert vehicle.got("MISSION_COUNT") == [] and vehicle.commands(MAV_CMD_ARM) == []


def test_stock_solo_firmware_naming_itself_by_its_release_tag_is_refused(tmp_path, capsys):
    """As 3DR's own firmware does: AUTOPILOT_VERSION says version 0, the banner (asked for) says
    'APM:Copter solo-1.5.3'. Before, no version was found, so nothing was refused and it was flown as if modern."""
    port = free_udp_port()
    with FakeVehicle(home=HOME, time_scale=10.0, udp_to=("127.0.0.1", port), mavlink1=True, firmware=(3, 2)) as vehicle:
        vehicle.stock = True
        code, out, run = fly_udp(tmp_path, port, "--yes")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "stock Solo firmware solo-1.5.3" in err[0] and "3.2" in err[0], err
    assert "OpenSolo" in err[0] and vehicle.got("MISSION_COUNT") == [] and vehicle.commands(MAV_CMD_ARM) == []


async def test_the_same_vehicle_from_a_new_port_is_taken_back_after_silence():
    """A relay restarted (the Solo's controller, say): the locked vehicle's own heartbeat from a new port
    of the same host, after 5 s of silence, is taken back; another host never is."""
    port = free_udp_port()
    transport = await Transport(f"udpin://0.0.0.0:{port}").open()
    try:
        with FakeVehicle(home=HOME, time_scale=10.0, udp_to=("127.0.0.1", port), mavlink1=True) as first:
            lock = await transport.wait_lock(5)
            old = lock.address
        assert old == f"127.0.0.1:{first.port}"
        await asyncio.sleep(5.5)
        with FakeVehicle(home=HOME, time_scale=10.0, udp_to=("127.0.0.1", port), mavlink1=True) as again:
            await asyncio.sleep(1.0)
        assert transport.lock.address == f"127.0.0.1:{again.port}" and transport.relocks == [f"{old} -> {transport.lock.address}"]
    finally:
        transport.close()


def test_mavlink1_forced_over_tcp(tmp_path):
    """`--mavlink 1` on a TCP connection: the pymavlink backend over TCP, every frame MAVLink 1."""
    with FakeVehicle(home=HOME, time_scale=10.0, mavlink1=True) as vehicle:
        plan = write_plan(tmp_path / "in", AROUND)
        out = tmp_path / "run"
        code = main(["--connect", vehicle.url, "--mavlink", "1", "--plan", str(plan), "--out", str(out), "--no-progress",
                     "--yes", *NO_FENCE_POINT])
        run = json.loads((out / "run.json").read_text())
    assert code == 0, run.get("error")
    assert run["vehicle_lock"]["backend"] == "pymavlink" and run["vehicle_lock"]["mavlink"] == 1
    assert vehicle.dropped_mavlink2 == 0 and run["flight"]["done"] and not vehicle.armed


def test_a_vehicle_that_hears_nothing_we_send_is_refused_naming_the_likely_cause(tmp_path, capsys):
    """MAVSDK (the TCP default) onto a MAVLink-1-only vehicle: its telemetry arrives, nothing we send is
    taken. Refused before consent in one line that says why, not 'no home position' after 120 s."""
    with FakeVehicle(home=HOME, time_scale=10.0, mavlink1=True) as vehicle:
        plan = write_plan(tmp_path / "in", AROUND)
        out = tmp_path / "run"
        code = main(["--connect", vehicle.url, "--plan", str(plan), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "--mavlink 1" in err[0], err
    assert vehicle.dropped_mavlink2 > 0 and vehicle.got("MISSION_COUNT") == [] and vehicle.commands(MAV_CMD_ARM) == []


@pytest.mark.parametrize("firmware,set_mode_msg,data_stream,fence_method", [
    ((4, 7), False, False, "altitude and circle"),  # no FENCE_POINT, no mission_type over MAVLink 1
    ((4, 0), False, False, "FENCE_POINT"),
    ((3, 6), False, True, "FENCE_POINT"),
    ((3, 5), True, True, "FENCE_POINT"),
])
def test_each_generation_gets_exactly_its_fallbacks(tmp_path, firmware, set_mode_msg, data_stream, fence_method):
    """Over MAVLink 1, as a Solo's link: the old ways only where the firmware lacks the new ones."""
    port = free_udp_port()
    with FakeVehicle(home=HOME, time_scale=10.0, udp_to=("127.0.0.1", port), mavlink1=True, firmware=firmware) as vehicle:
        code, out, run = fly_udp(tmp_path, port, "--yes", *(NO_FENCE_POINT if firmware >= (4, 5) else ()))
    assert code == 0, run.get("error")
    assert bool(vehicle.got("SET_MODE")) == set_mode_msg
    assert bool(vehicle.commands(MAV_CMD_DO_SET_MODE)) == (firmware >= (3, 6))  # tried first only where it exists
    assert bool(vehicle.got("REQUEST_DATA_STREAM")) == data_stream
    assert run["fence"]["method"].startswith(fence_method) and run["fence"]["status"].startswith("enabled")
    assert run["flight"]["done"] and not vehicle.armed


@pytest.mark.parametrize("firmware", [(3, 5), (3, 6), (4, 0)], ids=["3.5", "3.6", "4.0"])
@pytest.mark.parametrize("mavlink1", [True, False], ids=["mavlink1-udp", "mavsdk-tcp"])
def test_old_generations_streaming_nothing_unasked_fly(tmp_path, firmware, mavlink1):
    """As ArduCopter 3.5.4, 3.6.12 and 4.0.7 SITL with their own defaults: nothing but HEARTBEAT and
    STATUSTEXT until asked, and the _INT frames answered UNSUPPORTED_FRAME. Before: 'vehicle not ready
    after 120 s: no 3D GPS fix' (nothing asked for the streams), then 'upload refused: UNSUPPORTED_FRAME'."""
    port = free_udp_port()
    udp = ("127.0.0.1", port) if mavlink1 else None
    with FakeVehicle(home=HOME, time_scale=10.0, udp_to=udp, mavlink1=mavlink1, firmware=firmware) as vehicle:
        vehicle.quiet = True
        if mavlink1:
            code, out, run = fly_udp(tmp_path, port, "--yes")
        else:
            plan = write_plan(tmp_path / "in", AROUND)
            out = tmp_path / "run"
            code = main(["--connect", vehicle.url, "--plan", str(plan), "--out", str(out), "--no-progress", "--yes"])
            run = json.loads((out / "run.json").read_text())
    assert code == 0, run.get("error")
    assert run["vehicle_lock"]["backend"] == ("pymavlink" if mavlink1 else "mavsdk")
    assert {m["frame"] for m in vehicle.got("MISSION_ITEM_INT") if m["mission_type"] == 0} <= {0, 2, 3}  # plain frames
    assert bool(vehicle.got("REQUEST_DATA_STREAM")) == (firmware < (4, 0))  # 4.0 takes SET_MESSAGE_INTERVAL
    assert run["flight"]["done"] and not vehicle.armed


@pytest.mark.parametrize("accel, asked, flown, warned", [(100.0, None, 3.1, False), (250.0, None, 5.0, False),
                                                         (100.0, "5", 5.0, True), (100.0, "3", 3.0, False),
                                                         (None, None, 5.0, False)])
def test_a_gentle_waypoint_acceleration_slows_the_mission_unless_a_speed_was_asked(tmp_path, capsys, accel, asked,
                                                                                  flown, warned):
    """ArduCopter 3.5 to 4.0 default to WPNAV_ACCEL 100: in SITL their corners came 0.5 m inside the plan at 5 m/s,
    into the safety margin (4.x's 250: 0.17 m). With no --speed the mission flies at 5*sqrt(100/250) = 3.1 m/s,
    where the corners are as tight as 4.x's at 5 (the DO_CHANGE_SPEED uploaded, the run's mission.waypoints and
    run.json say so); an asked --speed is flown as asked, with a warning before consent where its corners are
    wider. The owner's WPNAV_ACCEL is never changed. A vehicle that answers no read of it (None): unknown, flown at
    5 m/s, no warning, and the flight goes on."""
    port = free_udp_port()
    vehicle = FakeVehicle(home=HOME, time_scale=10.0, udp_to=("127.0.0.1", port), mavlink1=True, firmware=(3, 6),
                          params={"WPNAV_ACCEL": accel})
    if accel is None:
        del vehicle.params["WPNAV_ACCEL"]
    with vehicle:
        code, out, run = fly_udp(tmp_path, port, "--yes", *(["--speed", asked] if asked else []))
    said = capsys.readouterr().out
    assert code == 0, run.get("error")
    assert ("WARNING: WPNAV_ACCEL is 100 cm/s/s" in said) == warned
    assert run["cornering"]["WPNAV_ACCEL"] == accel
    assert run["cornering"]["speed_chosen"] == (asked is None and accel is not None and accel < 250)
    assert run["speed_m_s"] == flown and run["mission_items"][2]["param2"] == flown
    uploaded = [m for m in vehicle.got("MISSION_ITEM_INT") + vehicle.got("MISSION_ITEM") if m.get("command") == 178]
    assert uploaded and {round(m["param2"], 3) for m in uploaded} == {flown}
    assert from_wpl((out / "mission.waypoints").read_text())[2].param2 == flown
    assert vehicle.params.get("WPNAV_ACCEL") == accel  # never changed (nor set where the vehicle lacked it)


async def test_fence_points_read_back_to_their_float32_resolution():
    """ArduCopter 3.6 keeps a FENCE_POINT as (int32)(lat * 1.0e7f) and answers point * 1.0e-7f: near Canberra
    (longitude 149, a float32 step 1.5e-5 degrees) 3.6.12 SITL read 149.1661353 back as 149.1661530, and the
    fence was called not verified and fell back to a circle (issue 29: a precision artefact reported as a
    difference). Within two float32 steps it is the point sent; a point that never arrived still is not."""
    from mission.vehicle.fence import UploadError, upload_points

    home = (-35.3632, 149.1652, 584.0)
    corners = [(-35.3632000, 149.1661353), (-35.3632000, 149.1642647), (-35.3641000, 149.1642647), (-35.3641000, 149.1661353)]
    port = free_udp_port()
    with FakeVehicle(home=home, time_scale=10.0, udp_to=("127.0.0.1", port), mavlink1=True, firmware=(3, 6)) as vehicle:
        link = await open_link(f"udpin://0.0.0.0:{port}", 5, say=lambda *_: None)
        try:
            assert (await upload_points(link, corners))["verified"]
            assert abs(vehicle.fence_points[1][1] - corners[0][1]) > 1e-5  # read back more than the old 1e-5 away
            vehicle._on_fence_point = lambda msg: None  # points that never arrive: the old ones read back
            moved = [(lat + 2e-4, lon) for lat, lon in corners]  # 22 m north
            with pytest.raises(UploadError, match="fence points not verified"):
                await upload_points(link, moved)
        finally:
            await link.close()
