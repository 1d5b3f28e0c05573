"""The project's parameter files written for an older ArduCopter SITL (sitl/generations.py), against a
stand-in program whose bytes hold an old firmware's banner as a real binary holds it. ArduCopter 3.5.4
rejects a defaults file naming a parameter it does not know and then never answers: before, SITL got
copter-mstlbo.parm with 4.7's MAV1_* names and "no autopilot heard within 30 s" followed."""
from __future__ import annotations

import json

import pytest

from sitl import SitlProcess, default_params
from sitl.generations import adapt_text, binary_version
from sitl_support import free_instance, make_fake_sitl

HOME = (12.184333, 109.163583, 0.0, 90.0)


def fake_with_banner(tmp_path, banner: str):
    fake = make_fake_sitl(tmp_path)
    fake.write_text(fake.read_text() + f"# {banner} (284349c3)\n")  # a string constant, as in the binary
    return fake


def names(text: str) -> dict:
    rows = [ln.split("#", 1)[0].split() for ln in text.splitlines()]
    return {r[0]: r[1] for r in rows if len(r) >= 2}


@pytest.mark.parametrize("banner, version", [("APM:Copter V3.5.4", (3, 5, 4)), ("ArduCopter V3.6.12", (3, 6, 12)),
                                             ("ArduCopter V4.7.0-dev", (4, 7, 0))])
def test_the_version_is_read_from_the_binary(tmp_path, banner, version):
    assert binary_version(fake_with_banner(tmp_path, banner)) == version
    assert binary_version(tmp_path / "none") is None


def test_each_generation_gets_the_names_it_knows():
    text = default_params().read_text()
    today = names(text)
    for version in ((4, 7, 0), (4, 8, 0)):
        assert adapt_text(text, version) == (text.rstrip("\n") + "\n", [])  # today's file, unchanged
    v46 = names(adapt_text(text, (4, 6, 0))[0])
    assert not any(n.startswith("MAV1_") for n in v46) and v46["SR0_POSITION"] == today["SR0_POSITION"]
    assert v46["GPS1_DELAY_MS"] == today["GPS1_DELAY_MS"] and v46["FENCE_ACTION"] == "5"
    assert v46["BRD_SD_MISSION"] == today["BRD_SD_MISSION"]
    v40 = names(adapt_text(text, (4, 0, 7))[0])
    assert "GPS1_DELAY_MS" not in v40 and v40["GPS_DELAY_MS"] == today["GPS1_DELAY_MS"] and v40["FENCE_ACTION"] == "2"
    assert "BRD_SD_MISSION" not in v40  # 4.1's: 3.5.4 SITL stops at "invalid param BRD_SD_MISSION in defaults file"
    v35, changes = adapt_text(text, (3, 5, 4))
    assert names(v35)["FENCE_ACTION"] == "1" and len(changes) == 8  # 5 MAV1_, GPS1_DELAY_MS, FENCE_ACTION, BRD_SD_MISSION
    assert all(len(ln) < 100 for ln in v35.splitlines())  # ArduPilot reads 100-byte lines
    assert set(names(v35)) == (set(today) - {n for n in today if n.startswith("MAV1_")} - {"GPS1_DELAY_MS", "BRD_SD_MISSION"}
                               | {"GPS_DELAY_MS"})


def test_the_simulated_board_is_kept_at_the_simulated_air_s_temperature_where_the_baro_converts_with_it(tmp_path):
    """Issue 31: 3.6-4.1's SITL makes the pressure from the standard atmosphere (15 C at sea level) and the sensor's
    temperature from SIM_TEMP_START/SIM_TEMP_FLIGHT (25 -> 35 C), and the autopilot converts with the temperature at
    boot: 4.0.7 SITL's heights came out 1.036 x the truth. GND_TEMP cannot be given at boot (AP_Baro::init() zeroes
    it): before 3.6, whose simulated sensor reads 30 C fixed, it is set once booted, in SITL only."""
    from sitl.generations import AIR_PARM, air_temperature_c, ground_temperature_param, plan_params

    assert air_temperature_c(0.0) == 15.0 and air_temperature_c(1000.0) == pytest.approx(8.5, abs=0.01)
    for version, air in (((4, 0, 7), True), ((3, 6, 12), True), ((3, 5, 4), False), ((4, 7, 0), False)):
        plan, changes = plan_params([default_params()], version, tmp_path, home_alt_m=0.0)
        texts = {p.name: t for p, t in plan}
        assert (AIR_PARM in texts) == air, version
        if air:
            assert {k: float(v) for k, v in names(texts[AIR_PARM]).items()} == {"SIM_TEMP_START": 15.0, "SIM_TEMP_FLIGHT": 15.0}
            assert any(AIR_PARM in c for c in changes) and all(len(ln) < 100 for ln in texts[AIR_PARM].splitlines())
    assert names(dict((p.name, t) for p, t in plan_params([default_params()], (4, 0, 7), tmp_path, 1000.0)[0])[AIR_PARM])[
        "SIM_TEMP_FLIGHT"] == "8.50"
    assert plan_params([], (4, 0, 7), tmp_path)[0] == []  # no defaults asked for, none added
    assert ground_temperature_param((3, 5, 4), 0.0) == ("GND_TEMP", 15.0)
    assert ground_temperature_param((3, 6, 12), 0.0) is None and ground_temperature_param(None, 0.0) is None


def test_the_solo_profile_for_35():
    """--vehicle solo's solo.parm names 3.6's LOITER; 3.5.4 SITL did not know 7 of its lines (asked one by one)."""
    from sitl.profiles import PROFILES

    text = PROFILES["solo"].params[0].read_text()
    v35, changes = adapt_text(text, (3, 5, 4))
    got = names(v35)
    assert got["WPNAV_LOIT_SPEED"] == names(text)["LOIT_SPEED"] and "LOIT_BRK_JERK" not in got and len(changes) == 7
    assert adapt_text(text, (3, 6, 12))[1] == []


def test_an_old_binary_is_started_with_its_own_names(tmp_path):
    fake = fake_with_banner(tmp_path, "APM:Copter V3.5.4")
    work = tmp_path / "w"
    with SitlProcess(fake, HOME, instance=free_instance(), workdir=work) as sitl:
        loaded = sitl.command[sitl.command.index("--defaults") + 1].split(",")
        argv = json.loads((work / "fake-args.json").read_text())["argv"]
    assert sitl.firmware_version == (3, 5, 4) and any("MAV1_POSITION" in c for c in sitl.param_changes)
    assert argv[argv.index("--defaults") + 1] == ",".join(loaded)
    assert loaded[0] != str(default_params()) and "MAV1_" not in open(loaded[0]).read()
    (tmp_path / "b").mkdir()
    today = SitlProcess(fake_with_banner(tmp_path / "b", "ArduCopter V4.7.0-dev"), HOME, workdir=tmp_path / "b")
    assert today.command[today.command.index("--defaults") + 1] == str(default_params()) and today.param_changes == []


def test_a_runs_disturbance_gets_the_simulators_names_of_its_generation():
    """SIM_GPS1_GLTCH_* is 4.7's name (SIM_GPS_GLITCH_* before) and SIM_WIND_T 3.6's: 3.5.4 SITL given --wind or
    --gps never answered ("invalid param SIM_WIND_T in defaults file"), 3.6.12 and 4.0.7 ignored the GPS error."""
    from sitl.disturbance import Disturbance

    text = Disturbance(seed=3, wind_speed=5, turbulence=2, gps="standard").parm_text(12.18)
    today = names(text)
    assert adapt_text(text, (4, 7, 0))[1] == []
    for version in ((4, 0, 7), (3, 6, 12), (3, 5, 4)):
        got = names(adapt_text(text, version)[0])
        assert not any(n.startswith("SIM_GPS1_") for n in got), version
        assert [got[f"SIM_GPS_GLITCH_{a}"] for a in "XYZ"] == [today[f"SIM_GPS1_GLTCH_{a}"] for a in "XYZ"]
        assert ("SIM_WIND_T" in got) == (version >= (3, 6)) and got["SIM_WIND_SPD"] == today["SIM_WIND_SPD"]


async def test_the_gps_error_is_set_by_the_name_the_vehicles_generation_knows(tmp_path):
    """The PARAM_SET driver (no script: 3.x, 4.0) names the offsets as the vehicle's generation does."""
    import asyncio
    from types import SimpleNamespace

    from mission.cli.disturb import gps_error_running
    from mission.vehicle.firmware import Firmware
    from sitl.disturbance import Disturbance

    sent = {}
    for fw in (Firmware(4, 0, 7), Firmware(4, 7, 0)):
        params = []

        async def send(name, m, params=params):
            params.append(m["param_id"])

        link = SimpleNamespace(firmware=fw, sysid=1, mode=3, send=send,
                               heard=SimpleNamespace(latest={"GLOBAL_POSITION_INT": {"time_boot_ms": 5000}}))
        async with gps_error_running(link, Disturbance(seed=3, gps="standard").to_dict(), 12.18, tmp_path, {}):
            await asyncio.sleep(0.3)
        sent[fw.version] = set(params)
    assert sent[(4, 0)] == {"SIM_GPS_GLITCH_X", "SIM_GPS_GLITCH_Y", "SIM_GPS_GLITCH_Z"}
    assert sent[(4, 7)] == {"SIM_GPS1_GLTCH_X", "SIM_GPS1_GLTCH_Y", "SIM_GPS1_GLTCH_Z"}


def test_the_camera_gimbal_parameters_each_generation_knows(tmp_path):
    """sitl/gimbal.py: a servo gimbal (no pan: the Solo's has none) and a servo camera trigger in each generation's
    names (3.5.4 refuses a whole defaults file over one name it does not know); copter-gimbal.parm read from the
    binary's own tree where it has one, never copied into the repository."""
    from sitl import gimbal

    old = names(gimbal.params_text((3, 5, 4))[0])
    assert old["MNT_TYPE"] == "1" and old["MNT_ANGMIN_TIL"] == "-9000" and old["CAM_TRIGG_TYPE"] == "0"
    assert old["SERVO6_FUNCTION"] == "7" and old["SERVO8_FUNCTION"] == "10" and not any(n.startswith("MNT1_") for n in old)
    assert "SERVO7_FUNCTION" not in old  # no pan servo
    assert names(gimbal.params_text((4, 3, 0))[0])["CAM_TRIGG_TYPE"] == "0"
    new = names(gimbal.params_text((4, 7, 0))[0])
    assert new["MNT1_TYPE"] == "1" and new["CAM1_TYPE"] == "1" and "MNT_TYPE" not in new and "CAM_TRIGG_TYPE" not in new
    tree = tmp_path / "ardupilot"
    (tree / "ArduCopter").mkdir(parents=True)
    (tree / gimbal.GIMBAL_PARM).parent.mkdir(parents=True)
    (tree / gimbal.GIMBAL_PARM).write_text("# a gimbal\nMNT1_TYPE 1\nRC6_OPTION 213\nSERVO5_FUNCTION 8\nSERVO6_FUNCTION 7\n"
                                           "SERVO7_FUNCTION 6\n")
    binary = tree / "build" / "sitl" / "bin" / "arducopter"
    text, source = gimbal.params_text((4, 7, 0), binary)
    got = names(text)
    assert source == str(tree / gimbal.GIMBAL_PARM) and got["RC6_OPTION"] == "213" and "SERVO7_FUNCTION" not in got
    assert "left out: SERVO7_FUNCTION 6 (mount pan)" in text and all(len(ln) < 100 for ln in text.splitlines())
    assert gimbal.tilt_from_pwm(1100) == -90.0 and gimbal.tilt_from_pwm(1900) == 20.0
    assert abs(gimbal.tilt_from_pwm(1754.5454)) < 1e-3  # level: where move_servo puts 0 degrees of [-90, 20]
