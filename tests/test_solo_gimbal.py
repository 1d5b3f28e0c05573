"""sitl/solo_gimbal.py's relay between SITL's simulated MAVLink gimbal and its vehicle, on real loopback sockets (a
stand-in gimbal and vehicle speaking MAVLink with pymavlink), and ``--sitl-gimbal mavlink``'s refusals on the
command line: one line, exit 2, before anything is planned."""
import socket
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.slots import claim_port
from sitl.solo_gimbal import GIMBAL_PORT, K_RATE, GimbalRelay, serial1_args

CLI = [sys.executable, "-m", "mission.cli"]


def _recv_all(sock, seconds=1.0) -> bytes:
    sock.settimeout(0.1)
    out, end = bytearray(), time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            chunk = sock.recv(65536)
        except socket.timeout:
            continue
        if not chunk:
            break
        out += chunk
    return bytes(out)


def test_the_relay_passes_every_byte_and_sets_the_gimbal_s_k_rate_until_it_echoes(tmp_path):
    """The vehicle's HEARTBEAT reaches the gimbal unchanged, followed by one PARAM_SET GMB_K_RATE 2.0 (the real
    gimbal's value; the simulation's is 0, which leaves ArduPilot's SoloGimbal driver idle); the gimbal's bytes reach
    the vehicle unchanged; once the gimbal's PARAM_VALUE of it has passed, later heartbeats bring no more PARAM_SET."""
    vehicle_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    gimbal_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=154)
    heartbeat = vehicle_mav.heartbeat_encode(2, 3, 0x51, 0, 0).pack(vehicle_mav)
    with GimbalRelay(gimbal_port=0) as relay:  # port 0: the kernel's, not 5762, so the test needs no claim
        gimbal = socket.create_connection(("127.0.0.1", relay.gimbal_port_bound))
        vehicle = socket.create_connection(("127.0.0.1", relay.vehicle_port))
        vehicle.sendall(heartbeat)
        got = _recv_all(gimbal)
        assert got.startswith(heartbeat)
        sets = [m for m in mavlink.MAVLink(None).parse_buffer(got[len(heartbeat):]) or []]
        assert [(m.get_type(), m.param_id, m.param_value, m.target_component) for m in sets] == \
            [("PARAM_SET", "GMB_K_RATE", K_RATE, 154)]
        report = gimbal_mav.gimbal_report_encode(1, 1, 0.01, 0, 0, 0, 0, 0, 0, 0.0, -0.5, 0.0).pack(gimbal_mav)
        echo = gimbal_mav.param_value_encode(b"GMB_K_RATE", K_RATE, 9, 18, 12).pack(gimbal_mav)
        gimbal.sendall(report + echo)
        assert _recv_all(vehicle) == report + echo
        vehicle.sendall(heartbeat)
        assert _recv_all(gimbal) == heartbeat  # no PARAM_SET after the echo
        assert relay.k_rate_echoed == K_RATE and relay.counts["param_sets"] == 1
        gimbal.close()
        vehicle.close()
    assert relay.report()["k_rate_echoed"] == K_RATE


def test_serial1_is_named_as_each_generation_s_sitl_takes_it():
    assert serial1_args((4, 0, 7), 40000) == ["--uartC", "tcpclient:127.0.0.1:40000"]
    assert serial1_args((3, 5, 4), 40000)[0] == "--uartC"
    assert serial1_args((4, 7, 0), 40000) == ["--serial1", "tcpclient:127.0.0.1:40000"]  # 4.7 refuses --uartC


def _fake_binary(tmp_path):
    b = tmp_path / "arducopter"
    b.write_text("#!/bin/sh\nexit 3\n")
    b.chmod(0o755)
    return b


def test_sitl_gimbal_mavlink_without_sitl_is_refused_in_one_line(tmp_path):
    p = subprocess.run([*CLI, "--plan-only", "--sitl-gimbal", "mavlink", "--out", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines() == ["plan-and-fly: --sitl-gimbal mavlink: only with --sitl (it is SITL's simulated gimbal)"]
    assert not (tmp_path / "run").exists()


def test_sitl_gimbal_mavlink_with_5762_taken_is_refused_before_planning(tmp_path):
    """Another run holds TCP 5762 (here: this test's claim): the flight is refused in one line, exit 2, nothing
    planned, no SITL started."""
    held = claim_port([GIMBAL_PORT])
    if held is None:
        pytest.skip(f"TCP {GIMBAL_PORT} is held by someone else right now")
    try:
        p = subprocess.run([*CLI, "--sitl", "--sitl-binary", str(_fake_binary(tmp_path)), "--sitl-gimbal", "mavlink",
                            "--instance", "45", "--out", str(tmp_path / "run"), "--no-progress"],
                           capture_output=True, text=True, timeout=120)
    finally:
        held.release()
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"plan-and-fly: --sitl-gimbal mavlink: TCP {GIMBAL_PORT}, where SITL's "
                                                   "simulated gimbal connects whatever the instance, is taken"), lines
    assert not (tmp_path / "run").exists()


def test_where_the_simulation_has_no_parameters_the_relay_answers_for_the_gimbal():
    """3.5.4 and 3.6.12's simulated gimbal answers no parameter message, and ArduPilot's driver then never leaves
    initialising. With serve_params the relay answers as the gimbal's firmware: all 18 tracked parameters on
    PARAM_REQUEST_LIST (GMB_K_RATE 2.0, from component 154), the new value on PARAM_SET; the gimbal's own frames
    still reach the vehicle unchanged, ours only between them."""
    vehicle_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    gimbal_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)  # 3.5.4's simulation sends as the vehicle
    report = gimbal_mav.gimbal_report_encode(1, 1, 0.01, 0, 0, 0, 0, 0, 0, 0.0, -0.5, 0.0).pack(gimbal_mav)
    with GimbalRelay(gimbal_port=0, serve_params=True) as relay:
        gimbal = socket.create_connection(("127.0.0.1", relay.gimbal_port_bound))
        vehicle = socket.create_connection(("127.0.0.1", relay.vehicle_port))
        asks = vehicle_mav.param_request_list_encode(0, 154).pack(vehicle_mav) + \
            vehicle_mav.param_set_encode(0, 154, b"GMB_MAX_TORQUE", 5000.0, 9).pack(vehicle_mav)
        vehicle.sendall(asks)
        assert _recv_all(gimbal) == asks  # passed on unchanged (the simulation ignores them)
        gimbal.sendall(report)
        time.sleep(0.2)
        gimbal.sendall(report)  # the answers go in after a whole frame of the gimbal's
        got = _recv_all(vehicle)
        assert got[:len(report)] == report and got[-len(report):] == report  # report, our 19 answers, report
        msgs = mavlink.MAVLink(None).parse_buffer(got) or []
        values = [m for m in msgs if m.get_type() == "PARAM_VALUE"]
        assert [m.get_type() for m in msgs].count("GIMBAL_REPORT") == 2
        assert len(values) == 19 and all(m.get_srcComponent() == 154 for m in values)
        by_name = {m.param_id: m.param_value for m in values}
        assert by_name["GMB_K_RATE"] == K_RATE and values[-1].param_id == "GMB_MAX_TORQUE" and values[-1].param_value == 5000.0
        assert relay.report()["param_values_served"] == 19
        gimbal.close()
        vehicle.close()


# ---------------------------------------------------------------- planning for a gimbal that stops at level

def test_a_gimbal_that_stops_at_level_plans_the_top_layer_level_and_asks_less_of_the_mast():
    """A mast taller than the band: with the servo gimbal's 20 degrees up its top layer pitches up towards the top
    (the forest mast's +5), with the Solo's 0 it stays level, so the asked part ends lower; the fill aims no photo
    up either. layer_plan is what asked_faces, the notes and plan.json's faces_asked_m read."""
    from mstlbo.inspection.camera import PRESETS, spacing
    from mstlbo.inspection.scan import _aim, asked_faces, layer_plan

    up20 = spacing(PRESETS["gopro-hero4"], gsd_cm=0.5, front=0.7, side=0.6)
    up0 = spacing(PRESETS["gopro-hero4"], gsd_cm=0.5, front=0.7, side=0.6, up_deg=0)
    _, pitches20, _, top20 = layer_plan(53.2, up20, 2.5, 39.5)
    _, pitches0, _, top0 = layer_plan(53.2, up0, 2.5, 39.5)
    assert max(pitches20) > 0 and max(pitches0) == 0.0
    assert top0 < top20 == pytest.approx(asked_faces(53.2, up20, 2.5, 39.5)[1])
    assert asked_faces(53.2, up0, 2.5, 39.5)[1] == pytest.approx(top0)
    assert _aim(50.0, 39.5, 5.0, up0.up_deg) == 0.0 and _aim(50.0, 39.5, 5.0, up20.up_deg) == 20.0
    assert up0.to_dict()["gimbal_up_deg"] == 0.0


@pytest.mark.parametrize("value", [25, 2.5, -1])
def test_a_gimbal_up_out_of_range_is_refused_naming_the_field(value):
    from mstlbo.inspection.camera import PRESETS, spacing
    from mstlbo.world.scenario import ScenarioError

    with pytest.raises(ScenarioError) as err:
        spacing(PRESETS["generic"], gsd_cm=0.5, source="s.json", up_deg=value)
    assert err.value.field == "inspect.gimbal_up_deg" and str(err.value).startswith("s.json: inspect.gimbal_up_deg: ")


def test_gimbal_up_out_of_range_on_the_command_line_is_one_line(tmp_path):
    p = subprocess.run([*CLI, "--plan-only", "--inspect", "x.geojson", "--gimbal-up", "30", "--out", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stderr.strip().splitlines() == \
        ["plan-and-fly: --gimbal-up: a whole number of degrees in [0, 20], got 30"], p.stderr


TALL_POLE = {"name": "pole", "area": {"corner_a": {"lat": 12.18460, "lon": 109.16340, "alt": 2.0},
                                      "corner_b": {"lat": 12.18425, "lon": 109.16375, "alt": 12.0}},
             "altitude": {"min": 2.0, "max": 12.0},
             "start": {"lat": 12.184333, "lon": 109.163583, "alt": 5.0}, "goal": {"lat": 12.184333, "lon": 109.1637, "alt": 5.0},
             "obstacles": [{"lat": 12.18445, "lon": 109.163583, "radius": 0.5, "height": 16}], "safety_margin": 1.0,
             "waypoints": 1, "inspect": {"targets": [{"obstacle": 0}], "camera": "generic", "gsd_cm": 0.2,
                                         "overlap": {"front": 50, "side": 50}}}


def test_a_plan_pitched_up_is_refused_for_the_solo_gimbal_before_sitl_starts(tmp_path):
    """A pole taller than the band, planned with the default (20 degrees up): its top layer looks up. Flown with
    --sitl-gimbal mavlink it is refused in one line naming the photo, exit 2, no SITL started; planned in the same
    command with --sitl-gimbal mavlink the plan is made with gimbal_up_deg 0 (its photos level or down)."""
    import json

    (tmp_path / "pole.json").write_text(json.dumps(TALL_POLE))
    p = subprocess.run([*CLI, "--plan-only", "--scenario", str(tmp_path / "pole.json"), "--max-fes", "4000",
                        "--out", str(tmp_path / "plan"), "--no-progress"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    photos = json.loads((tmp_path / "plan" / "plan.json").read_text())["inspection"]["photos"]
    assert any(q["gimbal_pitch_deg"] > 0 for q in photos)
    held = claim_port([GIMBAL_PORT])
    if held is None:
        pytest.skip(f"TCP {GIMBAL_PORT} is held by another run right now")
    held.release()
    p = subprocess.run([*CLI, "--sitl", "--sitl-binary", str(_fake_binary(tmp_path)), "--sitl-gimbal", "mavlink",
                        "--instance", "45", "--plan", str(tmp_path / "plan" / "plan.json"), "--out", str(tmp_path / "run"),
                        "--yes", "--no-progress"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    line = p.stderr.strip().splitlines()[-1]
    assert "inspection.photos[" in line and "the Solo's gimbal stops at level" in line and "--gimbal-up 0" in line, line
    assert not (tmp_path / "run" / "sitl.log").exists()


def test_the_relay_runs_in_a_process_of_its_own_and_reports_when_stopped(tmp_path):
    """RelayProcess: the child relays as the thread does (so the flight's own process cannot hold it up), writes
    its report when stopped, and a gimbal port already taken is its one-line reason."""
    from sitl.solo_gimbal import RelayProcess

    vehicle_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    heartbeat = vehicle_mav.heartbeat_encode(2, 3, 0x51, 0, 0).pack(vehicle_mav)
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen(1)
    port = taken.getsockname()[1]
    with pytest.raises(OSError, match=f"cannot listen on TCP {port} for the gimbal: Address already in use"):
        RelayProcess(tmp_path / "r0.json", gimbal_port=port).start()
    taken.close()
    relay = RelayProcess(tmp_path / "r.json", gimbal_port=port).start()
    try:
        gimbal = socket.create_connection(("127.0.0.1", port))
        vehicle = socket.create_connection(("127.0.0.1", relay.vehicle_port))
        vehicle.sendall(heartbeat)
        got = _recv_all(gimbal)
        assert got.startswith(heartbeat) and b"GMB_K_RATE" in got[len(heartbeat):]
    finally:
        relay.stop()
    rep = relay.report()
    assert rep["bytes_to_gimbal"] == len(got)  # the vehicle's heartbeat and our PARAM_SET
    assert rep["param_sets_sent"] == 1 and rep["vehicle_port"] == relay.vehicle_port
