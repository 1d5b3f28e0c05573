"""SitlProcess with the real ArduCopter SITL (marker ``sitl``; skipped, saying how to get one,
without a binary). Each test claims the instances it starts (tests/conftest.py's rule)."""
from __future__ import annotations

import asyncio
import math
import signal
import time

import pytest
from pymavlink import mavutil

from mission.vehicle.firmware import Firmware
from mstlbo.world.scenario import load_scenario
from sitl import SitlError, SitlProcess, parse_version, version_from_autopilot_version
from sitl.generations import binary_version
from sitl_support import free_instance, free_instances, processes_in, start_owner_and_kill_it, wait_gone, wait_until

pytestmark = [pytest.mark.sitl, pytest.mark.slow]
M = mavutil.mavlink


def scenario_home(north_m=0.0, east_m=0.0):
    lat, lon, _ = load_scenario(None).start_geo
    lat += north_m / 111_320.0
    lon += east_m / (111_320.0 * math.cos(math.radians(lat)))
    return (lat, lon, 0.0, 0.0)  # alt = ground AMSL; plan altitudes are relative to it


def metres_between(lat1, lon1, lat2, lon2):
    dn = (lat2 - lat1) * 111_320.0
    de = (lon2 - lon1) * 111_320.0 * math.cos(math.radians(lat1))
    return math.hypot(dn, de)


def connect(sitl):
    """A pymavlink client on the SITL's port, once an ArduCopter heartbeat has arrived."""
    link = mavutil.mavlink_connection(f"tcp:127.0.0.1:{sitl.port}", source_system=245)
    hb = wait_for(link, "HEARTBEAT", lambda m: m.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA, 20)
    assert hb.type == M.MAV_TYPE_QUADROTOR
    return link


def wait_for(link, types, pred=lambda m: True, timeout=30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = link.recv_match(type=types, blocking=True, timeout=0.5)
        if msg is not None and pred(msg):
            return msg
    raise AssertionError(f"no {types} matching within {timeout} s")


def send(link, cmd, *params):
    params = list(params) + [0] * (7 - len(params))
    link.mav.command_long_send(link.target_system, link.target_component, cmd, 0, *params)


def command(link, cmd, *params, timeout=10.0):
    """Send a COMMAND_LONG and return its ACK's result (other messages meanwhile are dropped)."""
    send(link, cmd, *params)
    return wait_for(link, "COMMAND_ACK", lambda m: m.command == cmd, timeout).result


def firmware(binary) -> Firmware:
    """The generation of the binary's banner (sitl.generations), for what it lacks (mission.vehicle.firmware)."""
    return Firmware(*binary_version(binary))


def request(link, fw, msg_id, pred=lambda m: True, timeout=10.0, tries=3):
    """Ask for one message as the generation can be asked (MAV_CMD_REQUEST_MESSAGE from 4.0; before it
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES or MAV_CMD_GET_HOME_POSITION) and return it, with the command's
    result; the message may come before or after the ACK, and the request is sent again (``tries``) where
    neither came."""
    name = M.mavlink_map[msg_id].msgname
    if not fw.lacks("request_message"):
        cmd, params = M.MAV_CMD_REQUEST_MESSAGE, (msg_id,)
    else:
        cmd, params = {M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,)),
                       M.MAVLINK_MSG_ID_HOME_POSITION: (M.MAV_CMD_GET_HOME_POSITION, ())}[msg_id]
    result = msg = None
    for _ in range(tries):
        send(link, cmd, *params)
        deadline = time.monotonic() + timeout / tries
        while time.monotonic() < deadline and (msg is None or result is None):
            m = link.recv_match(type=[name, "COMMAND_ACK"], blocking=True, timeout=0.5)
            if m is not None and m.get_type() == "COMMAND_ACK" and m.command == cmd:
                result = m.result
            elif m is not None and m.get_type() == name and pred(m):
                msg = m
        if msg is not None:
            return msg, result
    raise AssertionError(f"no {name} within {timeout} s of {tries} requests (command {cmd}: result {result})")


def set_mode(link, mode: str, timeout=10.0):
    """SET_MODE (every generation; MAV_CMD_DO_SET_MODE only from 3.6), until the heartbeat shows the mode."""
    number = link.mode_mapping()[mode]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        link.mav.set_mode_send(link.target_system, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)
        hb = link.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        if hb is not None and hb.custom_mode == number:
            return
    raise AssertionError(f"not in {mode} within {timeout} s")


def vehicle_params(link, timeout=20.0):
    link.mav.param_request_list_send(link.target_system, link.target_component)
    values, deadline = {}, time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = link.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if msg is not None:
            values[msg.param_id] = msg.param_value
            if len(values) >= msg.param_count:
                return values
    raise AssertionError(f"got {len(values)} parameters in {timeout} s, not the whole list")


def loaded_params(sitl):
    """The parameters in the files SITL was given (--defaults; for an older generation the project's file as
    sitl.generations wrote it for it), a later file's value winning."""
    values = {}
    for path in sitl.command[sitl.command.index("--defaults") + 1].split(","):
        for ln in open(path).read().splitlines():
            fields = ln.split("#", 1)[0].split()
            if len(fields) >= 2:
                values[fields[0]] = float(fields[1])
    return values


def finished_cleanly(sitl, workdir):
    assert sitl.returncode is not None
    assert wait_gone([sitl.pid], 3) == [], "SITL still runs"
    assert processes_in(workdir) == [], "a process still runs in the SITL's workdir"


def test_boots_at_home_reports_version_arms_and_stops_cleanly(sitl_binary, tmp_path):
    home, fw = scenario_home(), firmware(sitl_binary)
    work, instance = tmp_path / "sitl", free_instance()
    t0 = time.monotonic()
    with SitlProcess(sitl_binary, home, instance=instance, speedup=10, workdir=work) as sitl:
        started = time.monotonic() - t0
        assert sitl.port == 5760 + 10 * instance and sitl.running and started < 10
        out = sitl.stdout_path.read_text()
        assert "Waiting for connection" in out and "Connection on serial port" not in out  # start() did not connect
        link = connect(sitl)

        send(link, M.MAV_CMD_DO_SEND_BANNER)  # the banner texts come before the command's ACK
        banner = parse_version(wait_for(link, "STATUSTEXT", lambda m: parse_version([m.text]), 10).text)
        # the version the binary holds ("ArduCopter V4.7.0-dev", "APM:Copter V3.5.4" before 4.0)
        assert banner.split(" V")[0] in ("ArduCopter", "APM:Copter") and f" V{fw.major}.{fw.minor}.{fw.patch}" in banner
        av, result = request(link, fw, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert result == M.MAV_RESULT_ACCEPTED
        # AUTOPILOT_VERSION carries up to 8 characters of the git hash (flight_custom_version is uint8_t[8]; 4.0.7
        # ends it with a 0 after 7). The banner prints the hash the build was given: 8 characters for a plain
        # build, up to 40 for others, and STATUSTEXT's 50 characters then cut it off before its ')'.
        numbers = version_from_autopilot_version(av.flight_sw_version, av.flight_custom_version)
        name, _, git = numbers.partition(" (")
        git, banner_git = git.rstrip(")"), banner.partition(" (")[2].rstrip(")")
        assert name.partition(" V")[2] == banner.partition(" (")[0].partition(" V")[2]  # the same version, in numbers
        assert len(git) >= 7 and (banner_git.startswith(git) or git.startswith(banner_git)), (banner, numbers)
        print(f"\nSITL {banner}: port open after {started:.2f} s wall")

        # Every parameter SITL was given reached the vehicle; the only unknown names are the stream rates
        # up to 4.6 (SR0_*: 4.7 names them MAV1_*; for older generations the file was written without MAV1_*).
        onboard, loaded = vehicle_params(link), loaded_params(sitl)
        unknown = {n for n in loaded if n not in onboard}
        assert unknown == ({n for n in loaded if n.startswith("SR0_")} if fw.version >= (4, 7) else set())
        for name in loaded.keys() - unknown:
            assert onboard[name] == pytest.approx(loaded[name], abs=1e-4), name

        wait_for(link, "STATUSTEXT", lambda m: "is using GPS" in m.text, 60)
        # The rate on the vehicle's clock, as ATTITUDE stamps it (3.5.4's GLOBAL_POSITION_INT carries the last
        # GPS fix's time, 5 Hz steps, whatever its rate)
        fixes, clock = [], []
        while len(fixes) < 30 or clock[-1] - clock[0] < 3000:  # about 3 s of vehicle time at the shipped 10 Hz
            m = wait_for(link, ["GLOBAL_POSITION_INT", "ATTITUDE"], timeout=10)
            if m.get_type() == "ATTITUDE":
                clock.append(m.time_boot_ms)
            elif clock and m.lat != 0:
                fixes.append(m)
        rate = len(fixes) / ((clock[-1] - clock[0]) / 1000)
        assert rate >= 8, f"GLOBAL_POSITION_INT at {rate:.1f} Hz: the .parm stream rates did not apply"
        here = fixes[-1]
        assert metres_between(home[0], home[1], here.lat / 1e7, here.lon / 1e7) < 3
        assert abs(here.relative_alt) < 500  # mm: on the ground
        hp, _ = request(link, fw, M.MAVLINK_MSG_ID_HOME_POSITION, lambda m: m.latitude != 0)
        assert metres_between(home[0], home[1], hp.latitude / 1e7, hp.longitude / 1e7) < 3

        # The shipped parameters make the simulated quad armable with every pre-arm check on.
        set_mode(link, "GUIDED")
        assert command(link, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert command(link, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
        # Arming opened the DataFlash log; SITL's logger thread writes it in blocks, a moment later on a loaded
        # machine. Stopped before its first block, SITL leaves it empty: wait for it while SITL runs.
        wait_until(lambda: any(f.stat().st_size > 0 for f in sitl.log_files()), 60, "the DataFlash log written")
        link.close()
    finished_cleanly(sitl, work)
    # SIGTERM: SITL shuts down on its own, closing its log, from 4.0 (HAL_SITL_Class.cpp's handler); 3.5.4 and
    # 3.6.12 have no handler and die of it, their log as far as written (the wait above)
    assert sitl.returncode == (0 if fw.version >= (4, 0) else -signal.SIGTERM)
    logs = sitl.log_files()
    assert logs and logs[-1].stat().st_size > 0 and logs[-1].parent == work / "logs"
    assert (work / "eeprom.bin").exists()


def test_two_instances_answer_on_their_own_ports(sitl_binary, tmp_path):
    fw = firmware(sitl_binary)
    i, j = free_instances(2)
    homes = {i: scenario_home(), j: scenario_home(north_m=100, east_m=50)}
    with SitlProcess(sitl_binary, homes[i], i, 10, tmp_path / "a") as a, \
            SitlProcess(sitl_binary, homes[j], j, 10, tmp_path / "b") as b:
        assert (a.port, b.port) == (5760 + 10 * i, 5760 + 10 * j) and a.pid != b.pid
        for sitl in (a, b):
            link = connect(sitl)
            hp, _ = request(link, fw, M.MAVLINK_MSG_ID_HOME_POSITION, lambda m: m.latitude != 0, timeout=30, tries=6)
            lat, lon = homes[sitl.instance][:2]
            assert metres_between(lat, lon, hp.latitude / 1e7, hp.longitude / 1e7) < 3
            link.close()
    for sitl in (a, b):
        finished_cleanly(sitl, sitl.workdir)


def test_keyboard_interrupt_inside_the_block_stops_sitl(sitl_binary, tmp_path):
    work = tmp_path / "ki"
    sitl = SitlProcess(sitl_binary, scenario_home(), instance=free_instance(), workdir=work)
    with pytest.raises(KeyboardInterrupt):
        with sitl:
            connect(sitl)
            raise KeyboardInterrupt
    finished_cleanly(sitl, work)


def test_sitl_dies_when_the_owning_python_is_killed(sitl_binary, tmp_path):
    work = tmp_path / "owner"
    pid = start_owner_and_kill_it(sitl_binary, work, free_instance())
    assert wait_gone([pid], 3) == [], "SITL outlived its SIGKILLed owner"
    assert processes_in(work) == []


async def test_mavsdk_connects_to_url_and_sees_the_boot(sitl_binary, tmp_path):
    """The MAVLink layer's path: async with, MAVSDK on sitl.url, 'ArduPilot Ready' not missed (before 4.1,
    which does not send it, the EKF's 'is using GPS', which readiness takes then)."""
    from mission.vehicle.readiness import EKF_TEXT
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    work = tmp_path / "mavsdk"
    sitl = SitlProcess(sitl_binary, scenario_home(), instance=free_instance(), workdir=work)
    ready = asyncio.Event()
    if firmware(sitl_binary).lacks("ready_text"):
        booted, what = EKF_TEXT.search, "its EKF's 'is using GPS'"
    else:
        booted, what = (lambda t: t == "ArduPilot Ready"), "'ArduPilot Ready'"

    async def session():
        async with sitl:
            config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            async with Mavsdk(config) as mavsdk:
                await mavsdk.add_any_connection(sitl.url)
                system = await mavsdk.first_autopilot(timeout_s=20.0)
                assert system is not None
                async for text in TelemetryAsync(system).subscribe_status_text():
                    if booted(text.text):
                        ready.set()
                        break
                await asyncio.sleep(60)  # cancelled below, as a Ctrl-C'd flight would be

    task = asyncio.create_task(session())
    waiter = asyncio.create_task(ready.wait())
    await asyncio.wait([task, waiter], timeout=60, return_when=asyncio.FIRST_COMPLETED)
    waiter.cancel()
    if task.done():
        task.result()  # re-raises what went wrong inside
    assert ready.is_set(), f"MAVSDK never saw {what}"
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    finished_cleanly(sitl, work)


def test_unknown_model_fails_with_the_sitl_output(sitl_binary, tmp_path):
    sitl = SitlProcess(sitl_binary, scenario_home(), instance=free_instance(), workdir=tmp_path / "bad", model="nosuchframe")
    with pytest.raises(SitlError) as info:
        sitl.start()
    assert "exited with status 1" in str(info.value) and "Vehicle model (nosuchframe) not found" in str(info.value)
    assert sitl.returncode is not None


def test_second_sitl_on_a_taken_instance_is_refused(sitl_binary, tmp_path):
    instance = free_instance()
    with SitlProcess(sitl_binary, scenario_home(), instance=instance, workdir=tmp_path / "first") as first:
        with pytest.raises(SitlError, match=f"{first.port} .*already in use"):
            SitlProcess(sitl_binary, scenario_home(), instance=instance, workdir=tmp_path / "second").start()
        assert first.running
        assert "Connection on serial port" not in first.stdout_path.read_text()  # the check did not boot it
    finished_cleanly(first, tmp_path / "first")
