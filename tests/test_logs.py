"""Judging a vehicle's own log: DataFlash logs packed here in ArduPilot's formats (tests/dataflash.py), and a
telemetry log recorded from a loopback flight of the test vehicle (tests/mavlink_tap.py)."""
import json

import numpy as np
import pytest

from dataflash import DataflashWriter
from mavlink_tap import MavlinkTap, encoder, write_tlog
from mission.analysis.logs import TRUTH_COLUMNS, read_vehicle_log
from mission.cli.analyze import analyze_command, analyze_run
from mission.analysis.report import summary_lines
from mission.cli.main import main
from mission.flown import COLUMNS
from mission.items import build_mission, land_without_direction
from mission_plans import AROUND, HOME, THROUGH, plan_doc
from mstlbo.world.scenario import scenario_from_dict
from synthetic_logs import BOOT_S, HOME_AMSL, dataflash_flight, keyframes, sample

DOC = plan_doc(AROUND)
SCENARIO = scenario_from_dict(DOC["scenario"])


@pytest.fixture
def plan(tmp_path):
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(DOC))
    return path


def bin_log(tmp_path, name="flight.BIN", doc=DOC, **kw):
    return dataflash_flight(doc, SCENARIO, tmp_path / name, **kw)[0]


def run_analyze(capsys, *argv):
    code = analyze_command([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, tmp_path, plan, log, *words):
    """The log is refused: exit 2, one line naming the file and saying what is wrong, nothing written."""
    out = tmp_path / "out"
    code, stdout, err = run_analyze(capsys, "--plan", plan, "--log", log, "--out", out)
    assert code == 2, stdout + err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert str(log) in err, err
    for w in words:
        assert w in err, err
    assert not out.exists()
    return err


# ---------------------------------------------------------------- DataFlash

def test_a_dataflash_log_is_judged_like_a_flight(capsys, tmp_path, plan):
    log = bin_log(tmp_path, nav_error=(0.3, 0.1, 0.05))
    out = tmp_path / "out"
    code, stdout, err = run_analyze(capsys, "--plan", plan, "--log", log, "--out", out)
    for name in ("report.json", "report.md", "report.png", "log.png", "recording.rrd"):
        assert (out / name).stat().st_size > 0, name
    r = json.loads((out / "report.json").read_text())
    assert r["flown"] == str(log) and r["window"]["reached_start"] and r["window"]["reached_goal"]
    # Measured on the truth where the log has it (issue 7): the truth flies the plan; the estimate, beside
    # it, flies the plan shifted by the navigation error: its cross-track is that shift (up to 1e-7 deg rounding)
    assert r["measured_on"] == "truth" and r["cross_track"]["max"] < 0.04
    est = r["estimate"]["cross_track"]
    assert 0.04 < est["mean"] < 0.33 and est["max"] < 0.33
    assert r["navigation_error"]["horizontal"]["mean"] == pytest.approx(np.hypot(0.3, 0.1), abs=0.015)
    log_r = r["log"]
    assert log_r["kind"] == "dataflash" and log_r["vehicle"].startswith("ArduCopter V4.7.0")
    assert log_r["mission"]["checked"] and log_r["mission"]["end"] == "land" and log_r["mission"]["speed_m_s"] == 2.0
    assert [c["mode"] for c in log_r["modes"]["changes"]] == ["AUTO", "STABILIZE"] and not log_r["modes"]["failsafes"]
    nav = log_r["navigation"]
    assert nav["estimate_minus_truth"]["horizontal"]["mean"] == pytest.approx(np.hypot(0.3, 0.1), abs=0.015)
    assert nav["estimate_minus_truth"]["vertical"]["mean"] == pytest.approx(0.05, abs=0.005)
    assert nav["gps_minus_truth"]["horizontal"]["max"] < 0.02  # this GPS reports the truth
    assert log_r["gps"]["fix_types"] == {"RTK fixed": log_r["gps"]["samples"]} and log_r["gps"]["satellites"]["min"] == 17
    # t = 0 where item 1 started; the samples are the armed part, with a second either side
    assert log_r["time_base"]["t0_boot_s"] == pytest.approx(BOOT_S + 1.0 - 0.05, abs=1e-6)  # 1 s on the ground armed
    md = (out / "report.md").read_text()
    for heading in ("## The vehicle's log", "## Modes along the way", "## GPS", "## Estimate, GPS and truth"):
        assert heading in md
    assert "mission matches the plan" in stdout and code == 0, stdout + err


def test_the_flight_log_carries_the_truth_columns(tmp_path):
    log = read_vehicle_log(bin_log(tmp_path, nav_error=(0.5, 0.0, 0.0)), SCENARIO.frame)
    f = log.flight
    assert set(TRUTH_COLUMNS) <= set(f.columns) and set(COLUMNS) - {"vn", "ve", "vd"} <= set(f.columns)
    truth = np.column_stack([f["true_east"], f["true_north"], f["true_up"]])
    assert np.allclose(f.enu - truth, [0.5, 0.0, 0.0], atol=0.02)
    assert np.allclose(f["true_alt"], f["true_up"]) and np.all(np.diff(f.t) > 0)
    lat, lon, _ = SCENARIO.frame.to_geodetic(f["true_east"], f["true_north"], f["true_up"])
    assert np.allclose(lat, f["true_lat"], atol=1e-9) and np.allclose(lon, f["true_lon"], atol=1e-9)


def test_a_log_that_starts_armed_is_armed_from_its_start(tmp_path):
    log = read_vehicle_log(bin_log(tmp_path, arm_record=False), SCENARIO.frame)
    (start, end), = log.armed
    assert start == pytest.approx(-BOOT_S - 0.95 + 1.0, abs=0.01)  # the first POS record (1 s after boot)
    assert end == pytest.approx(log.flight.t[-1] - 1.0, abs=0.11)


def test_a_failsafe_rtl_shows_on_the_track(capsys, tmp_path, plan):
    log = bin_log(tmp_path, rtl_after_leg=1)
    out = tmp_path / "out"
    code, stdout, _ = run_analyze(capsys, "--plan", plan, "--log", log, "--out", out)
    r = json.loads((out / "report.json").read_text())
    fs = r["log"]["modes"]["failsafes"]
    assert len(fs) == 1 and fs[0]["mode"] == "RTL" and fs[0]["reason"] == "GCS failsafe"
    assert np.hypot(fs[0]["east"] - AROUND[1][0], fs[0]["north"] - AROUND[1][1]) < 0.3  # where the leg ended
    assert r["log"]["modes"]["time_in_mode_s"]["RTL"] > 5.0
    assert code == 1 and "reached_goal" in r["failed_checks"]
    assert "FAILSAFE: RTL" in stdout and "**RTL**" in (out / "report.md").read_text()


def test_speed_and_end_action_are_the_logs_own(capsys, tmp_path, plan):
    log = bin_log(tmp_path, speed=3.0, end="rtl")
    code, stdout, err = run_analyze(capsys, "--plan", plan, "--log", log, "--out", tmp_path / "out")
    m = json.loads((tmp_path / "out" / "report.json").read_text())["log"]["mission"]
    assert code in (0, 1) and m["checked"] and m["speed_m_s"] == 3.0 and m["end"] == "rtl", err


def test_a_3_5_log_whose_mission_has_no_frames_is_checked_without_them(capsys, tmp_path, plan):
    """ArduCopter 3.5.4's CMD has float degrees and no Frame field ("QHHHfffffff", read off a 3.5.4 SITL log):
    its mission is compared on everything else, and a position moved is still another mission (it was refused
    "CMD: has no Frame field ... a log format plan-and-fly does not know")."""
    from dataflash import FORMATS

    old = {**FORMATS, "CMD": (150, "QHHHfffffff", "TimeUS,CTot,CNum,CId,Prm1,Prm2,Prm3,Prm4,Lat,Lng,Alt")}
    as_uploaded = land_without_direction(build_mission(DOC["waypoints"], 2.0, "land"))  # NAV_LAND param4 0 for 3.5
    log = bin_log(tmp_path, formats=old, mission_items=as_uploaded)
    code, stdout, err = run_analyze(capsys, "--plan", plan, "--log", log, "--out", tmp_path / "old")
    mission = json.loads((tmp_path / "old" / "report.json").read_text())["log"]["mission"]
    assert code == 0 and mission["checked"] and mission["compared"].startswith("commands, lat/lon"), stdout + err
    moved = [dict(w) for w in DOC["waypoints"]]
    moved[1]["lat"] += 2e-5  # 2 m north: beyond float32's rounding of degrees
    items = build_mission(moved, 2.0, "land")
    refused(capsys, tmp_path, plan, bin_log(tmp_path, "moved.BIN", formats=old, mission_items=items), "not this plan's mission")


def test_another_missions_log_is_refused(capsys, tmp_path, plan):
    log = bin_log(tmp_path, doc=plan_doc(THROUGH))
    refused(capsys, tmp_path, plan, log, "mission: not this plan's mission: item 4 (NAV_WAYPOINT): position")  # 3: the same start


def test_a_waypoint_a_centimetre_off_is_another_mission(capsys, tmp_path, plan):
    from dataclasses import replace

    from mission.items import build_mission

    items = build_mission(DOC["waypoints"], 2.0, "land")
    items[4] = replace(items[4], z=items[4].z + 0.02)
    refused(capsys, tmp_path, plan, bin_log(tmp_path, mission_items=items), "item 4 (NAV_WAYPOINT): altitude")


def test_a_log_without_a_mission_is_judged_with_a_warning(capsys, tmp_path, plan):
    data = bytearray(bin_log(tmp_path).read_bytes())
    w = DataflashWriter()
    cmd_type = w.formats["CMD"][0]
    n = 3 + w.structs["CMD"].size
    i = 0
    while (i := data.find(b"\xa3\x95" + bytes([cmd_type]), i)) >= 0:  # the CMD records become MISE: no mission left
        data[i + 2] = w.formats["MISE"][0]
        i += n
    log = tmp_path / "nomission.BIN"
    log.write_bytes(bytes(data))
    code, stdout, err = run_analyze(capsys, "--plan", plan, "--log", log, "--out", tmp_path / "out")
    r = json.loads((tmp_path / "out" / "report.json").read_text())
    assert not r["log"]["mission"]["checked"] and any("nothing shows this flight flew this plan" in w for w in r["warnings"])


@pytest.mark.parametrize("case", ["random", "empty", "header-only", "plane", "rover-msg", "no-position"])
def test_bad_dataflash_logs_are_one_line(capsys, tmp_path, plan, case):
    log = tmp_path / "bad.BIN"
    words = []
    if case == "random":
        log.write_bytes(np.random.default_rng(1).bytes(50_000))
        words = ["not an ArduPilot DataFlash log"]
    elif case == "empty":
        log.write_bytes(b"")
        words = ["empty"]
    elif case == "header-only":  # truncated inside its format records
        log.write_bytes(bin_log(tmp_path, "full.BIN").read_bytes()[:1500])
        words = ["POS: no position records"]
    elif case == "plane":
        bin_log(tmp_path, "bad.BIN", build_type=3, vehicle="ArduPlane V4.5.7 (abcdef12)")
        words = ["vehicle: the log is from ArduPlane (VER build type 3)"]
    elif case == "rover-msg":
        bin_log(tmp_path, "bad.BIN", build_type=0, vehicle="ArduRover V4.5.7 (abcdef12)")
        words = ["vehicle: the log is from Rover ('ArduRover V4.5.7"]
    else:
        bin_log(tmp_path, "bad.BIN", pos=False)
        words = ["POS: no position records"]
    refused(capsys, tmp_path, plan, log, *words)


def test_a_log_cut_mid_flight_is_judged_and_says_so(capsys, tmp_path, plan):
    data = bin_log(tmp_path).read_bytes()
    log = tmp_path / "cut.BIN"
    log.write_bytes(data[: int(len(data) * 0.55) + 7])  # mid-flight, through a record
    code, stdout, err = run_analyze(capsys, "--plan", plan, "--log", log, "--out", tmp_path / "out")
    r = json.loads((tmp_path / "out" / "report.json").read_text())
    assert any("ends inside a record" in w for w in r["warnings"]) and code == 1
    assert "reached_goal" in r["failed_checks"]


def test_a_partial_last_record_after_landing_is_no_warning(tmp_path):
    """SITL stopped mid-write leaves half a record at the end of its log, after the flight: nothing lost."""
    log = bin_log(tmp_path)
    log.write_bytes(log.read_bytes() + b"\xa3\x95" + bytes([DataflashWriter().formats["POS"][0]]) + b"\0" * 9)
    assert read_vehicle_log(log, SCENARIO.frame).warnings == []


def test_corrupt_bytes_inside_a_log_are_skipped_and_counted(capsys, tmp_path, plan):
    data = bytearray(bin_log(tmp_path).read_bytes())
    mid = len(data) // 2
    data[mid:mid + 2000] = np.random.default_rng(2).bytes(2000)
    log = tmp_path / "corrupt.BIN"
    log.write_bytes(bytes(data))
    code, stdout, err = run_analyze(capsys, "--plan", plan, "--log", log, "--out", tmp_path / "out")
    assert "Traceback" not in err and code in (0, 1), err
    r = json.loads((tmp_path / "out" / "report.json").read_text())
    assert any("not readable records" in w for w in r["warnings"]), r["warnings"]


def test_usage_errors_are_one_line(capsys, tmp_path, plan):
    for argv in (["--log", "x.BIN"], ["--plan", str(plan)], [str(tmp_path), "--log", "x.BIN", "--plan", str(plan)],
                 [str(tmp_path), "--out", str(tmp_path / "o")]):
        code, _, err = run_analyze(capsys, *argv)
        assert code == 2 and len(err.strip().splitlines()) == 1, argv
    refused(capsys, tmp_path, plan, tmp_path / "missing.BIN", "not found")


# ---------------------------------------------------------------- tlog

@pytest.fixture
def tlog_flight(fake_vehicle, tmp_path, plan):
    """A loopback flight of the plan through a MAVLink tap that writes the tlog a ground station would."""
    tlog = tmp_path / "flight.tlog"
    with MavlinkTap(("127.0.0.1", fake_vehicle.port), tlog) as tap:
        code = main(["--connect", tap.url, "--plan", str(plan), "--out", str(tmp_path / "run"), "--no-progress", "--yes"])
    assert code == 0 and tap.messages > 100
    return tmp_path / "run", tlog


def test_a_tlog_of_a_loopback_flight_matches_its_flown_csv(capsys, tmp_path, plan, tlog_flight):
    run, tlog = tlog_flight
    out = tmp_path / "tl"
    code, stdout, err = run_analyze(capsys, "--plan", plan, "--log", tlog, "--out", out)
    assert code == 0, stdout + err
    r = json.loads((out / "report.json").read_text())
    own = json.loads((run / "report.json").read_text())
    for k in ("mean", "p95", "max"):
        assert abs(r["cross_track"][k] - own["cross_track"][k]) < 0.01, k
    assert r["length"]["flown_m"] == pytest.approx(own["length"]["flown_m"], abs=0.2)
    log_r = r["log"]
    assert log_r["kind"] == "tlog" and log_r["vehicle"].startswith("quadrotor") and log_r["mission"]["checked"]
    assert "AUTO" in [c["mode"] for c in log_r["modes"]["changes"]]
    assert log_r["gps"]["fix_types"] == {"3D": log_r["gps"]["samples"]}
    assert r["samples"]["total"] >= 0.9 * own["samples"]["total"]
    assert log_r["time_base"]["t0"].startswith("the vehicle clock at the first MISSION_CURRENT")
    assert abs(r["flight_time_s"] - own["flight_time_s"]) < 0.3


def tlog_messages(mav_type=2, positions=True, sim_state=True, offset_m=0.0):
    """A short hand-made tlog: a vehicle hovering east of its home, with the simulator's truth offset_m west."""
    m = encoder()
    lat0, lon0, amsl = HOME
    msgs = []
    dlon = 5.0 / (111_320.0 * np.cos(np.radians(lat0)))
    for k in range(60):
        ms = 10_000 + 100 * k
        msgs.append(m.heartbeat_encode(mav_type, 3, 128 | 1, 3, 4, 3))
        if positions:
            msgs.append(m.global_position_int_encode(ms, int(lat0 * 1e7), int((lon0 + dlon) * 1e7), int((amsl + 5) * 1000),
                                                     5000, 0, 0, 0, 0))
        if sim_state:
            lon_t = lon0 + dlon * (1 - offset_m / 5.0)
            msgs.append(m.sim_state_encode(1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, amsl + 5.0, 0, 0, 0, 0, 0,
                                           int(lat0 * 1e7), int(lon_t * 1e7)))
    return msgs


def test_a_tlogs_simulator_truth_gives_the_truth_columns(tmp_path):
    log = read_vehicle_log(write_tlog(tmp_path / "sim.tlog", tlog_messages(offset_m=0.4)), SCENARIO.frame)
    f = log.flight
    assert set(TRUTH_COLUMNS) <= set(f.columns)
    assert np.allclose(f.enu[:, 0] - f["true_east"], 0.4, atol=0.02) and np.allclose(f["true_up"], 5.0, atol=0.01)


@pytest.mark.parametrize("case", ["plane", "no-position", "garbage"])
def test_bad_tlogs_are_one_line(capsys, tmp_path, plan, case):
    log = tmp_path / "bad.tlog"
    if case == "plane":
        write_tlog(log, tlog_messages(mav_type=1))
        words = ["vehicle: the vehicle's heartbeat says MAV_TYPE_FIXED_WING"]
    elif case == "no-position":
        write_tlog(log, tlog_messages(positions=False))
        words = ["GLOBAL_POSITION_INT: no position messages"]
    else:
        for seed in range(5):  # garbage trips mavutil up in different places
            log.write_bytes(np.random.default_rng(seed).bytes(20_000))
            refused(capsys, tmp_path, plan, log, "format: not a telemetry log")
        return
    refused(capsys, tmp_path, plan, log, *words)


# ---------------------------------------------------------------- our own run: flown.csv against its .BIN

def write_run_with_bin(tmp_path, plan, gap=(4.0, 5.5), with_t0=True, gaps=None, nav_error=(0.0, 0.0, 0.0), truth=False,
                       shift=None, amsl_error=0.0, arm_record=True, stamp_lag=0.0):
    """A run directory as a SITL flight leaves it: flown.csv at 20 Hz from the mission start (with the link lost
    for ``gap`` seconds, or for each of ``gaps``), run.json, and the flight's .BIN. ``nav_error``: the estimate
    (flown.csv's east/north/up and the log's POS) minus the truth (the log's SIM); ``truth``: flown.csv has the
    truth columns too (4.x sends SIM_STATE; 3.5 and 3.6 do not); ``shift``: (t_from, t_to, (de, dn, du)) moves
    flown.csv's estimate there (a position the two sources disagree on); ``stamp_lag``: flown.csv's samples carry
    the position of that many seconds before their stamps (telemetry's own stamping delay)."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "plan.json").write_text(plan.read_text())
    log = dataflash_flight(DOC, SCENARIO, run / "00000001.BIN", nav_error=nav_error, amsl_error=amsl_error,
                           arm_record=arm_record)[0]
    frames = keyframes(np.asarray(DOC["path_enu"]), 2.0)
    t0 = BOOT_S + 0.95 - 0.013  # the recorder's t = 0: the last position before MISSION_START
    boot = np.arange(t0, frames[-1, 0] + 0.5, 0.05)
    t = boot - t0
    keep = np.ones(len(t), bool)
    for a, b in gaps or [gap]:
        keep &= ~((t > a) & (t < b))
    true_x = sample(frames, boot - stamp_lag)[keep]
    x = true_x + np.asarray(nav_error, float)
    if shift is not None:
        moved = (t[keep] >= shift[0]) & (t[keep] <= shift[1])
        x[moved] += np.asarray(shift[2], float)
    lat, lon, alt = SCENARIO.frame.to_geodetic(x[:, 0], x[:, 1], x[:, 2])
    tl, tn, ta = SCENARIO.frame.to_geodetic(true_x[:, 0], true_x[:, 1], true_x[:, 2])
    rows = [",".join(COLUMNS)] + [f"{a:.3f},{b:.8f},{c:.8f},{d:.3f},{e:.3f},{n:.3f},{d:.3f},0,0,0,3"
                                  + (f",{q[0]:.8f},{q[1]:.8f},{q[2]:.3f},{q[3]:.3f},{q[4]:.3f},{q[2]:.3f}" if truth else ",,,,,,")
                                  for a, b, c, d, e, n, q in zip(t[keep], lat, lon, alt, x[:, 0], x[:, 1],
                                                                  zip(tl, tn, ta, true_x[:, 0], true_x[:, 1]))]
    (run / "flown.csv").write_text("\n".join(rows) + "\n")
    info = {"sitl": {"files": {"dataflash_log": log.name}}, "flight": {}}
    if with_t0:
        info["flight"]["t0_boot_ms"] = int(round(t0 * 1000))
    (run / "run.json").write_text(json.dumps(info))
    return run


@pytest.mark.parametrize("with_t0", [True, False])
def test_a_runs_own_dataflash_log_shows_what_the_link_lost(tmp_path, plan, with_t0):
    run = write_run_with_bin(tmp_path, plan, with_t0=with_t0)
    r = analyze_run(run)
    dc = r["dataflash_check"]
    assert dc["file"] == "00000001.BIN"
    assert dc["time_alignment"]["shift_s"] == pytest.approx(0.013, abs=0.002 if with_t0 else 0.01)
    g = dc["gaps"]
    assert g["count"] == 1 and g["intervals"][0] == pytest.approx([3.95, 5.5], abs=0.01)
    assert 13 <= g["dataflash_samples_inside"] <= 16  # POS at 10 Hz over the 1.5 s flown.csv lost
    assert dc["position_difference"]["horizontal"]["max"] < 0.03
    assert dc["cross_track"]["largest_difference_m"] < 0.02
    md = (run / "report.md").read_text()
    assert "## flown.csv against the vehicle's DataFlash log" in md and "3.95-5.50 s" in md


@pytest.mark.parametrize("truth", [False, True])
def test_the_log_and_flown_csv_are_measured_over_one_part_on_one_quantity(tmp_path, plan, truth):
    """Issue 29: 3.6.12 on an unseen scene, positions in the log and flown.csv within 0.012 m, yet the log's
    cross-track (on its SIM truth, over a window of its own) read 1.47 m mean against flown.csv's 0.10 m (its
    estimate). Here the estimate is 0.4 m above the truth in both sources: the two estimate rows must agree
    (they are the same positions), and the truth is set only beside a truth (4.x: flown.csv has SIM_STATE)."""
    run = write_run_with_bin(tmp_path, plan, nav_error=(0.0, 0.0, 0.4), truth=truth)
    r = analyze_run(run)
    ct = r["dataflash_check"]["cross_track"]
    assert ct["window"]["t_start"] == r["window"]["t_start"] and ct["window"]["t_end"] == r["window"]["t_end"]
    assert ct["quantity"] == "estimate" and ct["flown_csv"]["max"] > 0.3  # the estimate's deviation, not the truth's
    assert ct["largest_difference_m"] < 0.02 and ct["positions_max_m"] < 0.02
    assert ct["agree"] and ct["verdict"].startswith("flown.csv and the DataFlash log agree: cross-track within")
    if truth:
        tr = ct["truth"]
        assert tr["flown_csv"]["max"] < 0.05 and tr["largest_difference_m"] < 0.02  # the truth lies on the plan
        assert "truth against truth" in ct["verdict"]
    else:
        assert ct["truth"] is None and "only the log has the simulator's truth" in ct["truth_note"]
    md = (run / "report.md").read_text()
    assert ct["verdict"] in md and md.count("flown.csv and the DataFlash log agree") == 1
    assert any(line.startswith("dataflash 00000001.BIN: flown.csv and the DataFlash log agree") for line in summary_lines(r))


def test_tables_that_differ_say_why(tmp_path, plan):
    """Where the two sources' positions differ (flown.csv 0.3 m north for 3 s) and the link lost a stretch, the
    one line says both, with the numbers."""
    run = write_run_with_bin(tmp_path, plan, shift=(7.0, 10.0, (0.0, 0.3, 0.0)))
    ct = analyze_run(run)["dataflash_check"]["cross_track"]
    assert not ct["agree"] and ct["largest_difference_m"] > 0.1
    v = ct["verdict"]
    assert v.startswith("flown.csv and the DataFlash log differ: cross-track by up to"), v
    assert "the positions themselves differ by up to 0.3" in v and "gap(s) the link lost, where the log has 1" in v, v


def test_telemetry_stamped_late_is_said_and_taken_out_of_the_position_comparison(tmp_path, plan):
    """3.5.4 SITL: some flights' GLOBAL_POSITION_INT carried a position one 50 Hz tick older than its time_boot_ms
    (the stream's phase), and flown.csv 'differed' from the log by 0.10 m p95 with the clocks exactly aligned."""
    run = write_run_with_bin(tmp_path, plan, stamp_lag=0.05)
    dc = analyze_run(run)["dataflash_check"]
    assert dc["time_alignment"]["telemetry_lag_s"] == pytest.approx(0.05, abs=0.003)
    assert dc["position_difference"]["horizontal"]["max"] < 0.03
    assert dc["position_difference"]["at_the_clocks"]["horizontal"]["p95"] > 0.05
    assert f"the positions the log has {dc['time_alignment']['telemetry_lag_s'] * 1000:.0f} ms before their stamps" in (run / "report.md").read_text()


def test_every_gap_is_left_out_of_the_position_difference_not_only_the_listed_ones(tmp_path, plan):
    """report.json lists 20 gaps; the 21st, across the corner at t 10.7 s, must still be left out of the
    flown.csv-vs-log difference (flown.csv has no sample there, only a chord). Before: only the listed 20
    were, and the chord across the corner read as a 0.9 m difference."""
    short = [(0.5 + 0.42 * k, 0.85 + 0.42 * k) for k in range(20)]
    run = write_run_with_bin(tmp_path, plan, gaps=[*short, (9.7, 11.7)])
    dc = analyze_run(run)["dataflash_check"]
    assert dc["gaps"]["count"] == 21 and len(dc["gaps"]["intervals"]) == 20
    assert dc["position_difference"]["horizontal"]["max"] < 0.03


def test_an_unreadable_run_log_does_not_stop_the_analysis(tmp_path, plan):
    run = write_run_with_bin(tmp_path, plan)
    (run / "00000001.BIN").write_bytes(b"\xa3\x95\x80" + b"\0" * 100)
    r = analyze_run(run)
    # Judged all the same; it fails only on the 1.55 s gap the fixture's flown.csv has, whose clearance is unknown.
    assert "error" in r["dataflash_check"] and r["failed_checks"] == ["telemetry_complete"]


def test_no_cut_or_corruption_of_a_log_gives_a_traceback(tmp_path, plan):
    """A log cut anywhere or with random bytes anywhere is judged or refused with the one-line error (the
    command line prints a ScenarioError as one line; anything else would be a traceback)."""
    from mission.analysis.logcheck import analyze_log
    from mstlbo.world.scenario import ScenarioError

    data = bin_log(tmp_path).read_bytes()
    rng = np.random.default_rng(7)
    log = tmp_path / "damaged.BIN"
    cases = [data[:n] for n in rng.integers(3, len(data), 10)]
    for _ in range(10):
        d = bytearray(data)
        at = int(rng.integers(0, len(d) - 64))
        d[at:at + 64] = rng.bytes(64)
        cases.append(bytes(d))
    for damaged in cases:
        log.write_bytes(damaged)
        try:
            analyze_log(plan, log, tmp_path / "out")
        except ScenarioError as exc:
            assert str(log) in str(exc) and "\n" not in str(exc)


def test_older_log_formats_are_read(tmp_path):
    """GPS without an instance field (ArduCopter 3.5's "QBIHBcLLefffB") and MODE without a reason ("QMB")."""
    from dataflash import FORMATS, e7

    formats = {**FORMATS, "GPS": (120, "QBIHBcLLefffB", "TimeUS,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,U"),
               "MODE": (83, "QMB", "TimeUS,Mode,ModeNum")}
    w = DataflashWriter(formats)
    w.add("MSG", 1000, "APM:Copter V3.5.4 (284349c3)")
    lat, lon = DOC["waypoints"][0]["lat"], DOC["waypoints"][0]["lon"]
    w.add("MODE", 2_000_000, 5, 5)
    for k in range(50):
        us = 3_000_000 + 100_000 * k
        w.add("POS", us, e7(lat), e7(lon), HOME_AMSL + 5.0, 5.0, 5.0)
        w.add("GPS", us + 1, 3, 0, 0, 11, 90, e7(lat), e7(lon), int((HOME_AMSL + 5.0) * 100), 0.0, 0.0, 0.0, 1)
    log = read_vehicle_log(w.save(tmp_path / "old.BIN"), SCENARIO.frame)
    assert len(log.flight) == 50 and np.allclose(log.flight.enu[:, 2], 5.0)
    assert log.modes[0]["mode"] == "LOITER" and log.modes[0]["reason"] is None
    assert np.all(log.gps["fix"] == 3) and np.all(log.gps["nsats"] == 11) and np.allclose(log.gps["hdop"], 0.9)
    assert np.allclose(log.gps["alt"], 5.0) and log.mission is None and log.vehicle == "APM:Copter V3.5.4 (284349c3)"


def test_a_float32_log_mission_is_compared_to_its_own_resolution():
    """3.5.4's CMD log on a scene near Canberra: items 3-7 a float32 step (3.8e-6 deg at 35 deg) off the sent
    integers are this mission (issue 29: it was called another one); three steps off is not."""
    from mission.analysis.logcheck import _through_float32, float32_step_e7
    from mission.items import Item

    sent = Item(seq=3, frame=3, command=16, x=-353071234, y=1491254321, z=10.0)
    step_x, step_y = float32_step_e7(sent.x), float32_step_e7(sent.y)
    assert 30 < step_x < 40 and 140 < step_y < 160  # 3.8e-6 deg at 35 deg, 1.5e-5 deg at 149 deg
    one_off = Item(seq=3, frame=3, command=16, x=sent.x + round(1.2 * step_x), y=sent.y - round(step_y), z=10.0)
    seen = _through_float32(sent, one_off)
    assert (seen.x, seen.y) == (one_off.x, one_off.y)  # within the log's precision: the same item
    far = Item(seq=3, frame=3, command=16, x=sent.x + round(3 * step_x), y=sent.y, z=10.0)
    assert _through_float32(sent, far).x == sent.x  # beyond it: kept as sent, so compare() reports the difference


def test_a_log_of_a_mission_from_before_the_start_item_is_this_plan(capsys, tmp_path, plan):
    """A log of a flight uploaded before the start item existed (seq 3 the first waypoint after the start): the
    same plan, in its own layout, judged; and today's log with the start item likewise."""
    for start_item in (False, True):
        items = build_mission(DOC["waypoints"], 2.0, "land", start_item=start_item)
        log = bin_log(tmp_path, f"layout-{start_item}.BIN", mission_items=items)
        out = tmp_path / f"out-{start_item}"
        code, stdout, err = run_analyze(capsys, "--plan", plan, "--log", log, "--out", out)
        r = json.loads((out / "report.json").read_text())
        assert code == 0 and r["log"]["mission"]["checked"] and r["log"]["mission"]["items"] == len(items), stdout + err
        assert r["window"]["reached_start"] and r["window"]["start_method"] == "geometric"


@pytest.mark.parametrize("arm_record", [True, False])  # False: the log began at the arming, without its ARM record
def test_the_logs_truth_is_above_the_ground_it_stood_on_not_the_estimates_home(tmp_path, plan, arm_record):
    """V4.7 SITL with --gps standard: the EKF took its origin's AMSL altitude from a GPS 1.07 m off, so POS.Alt -
    RelHomeAlt (the estimate's home) was 1.07 m off the ground's; the log's truth, made relative to that, sat
    1.07 m from flown.csv's (SIM_STATE's own ground) and the truth tables differed by 0.2 m, the positions "by up to
    1.077 m". The log's truth is now relative to where it stood when armed, as flown.csv's."""
    run = write_run_with_bin(tmp_path, plan, truth=True, amsl_error=1.07, arm_record=arm_record)
    log = read_vehicle_log(run / "00000001.BIN", SCENARIO.frame)
    frames = keyframes(np.asarray(DOC["path_enu"]), 2.0)
    t_boot = log.flight.t + log.t0_boot_s
    true_up = sample(frames, t_boot)[:, 2]
    assert np.max(np.abs(log.flight["true_up"] - true_up)) < 0.02  # the truth's own height, not 1.07 m off
    assert np.max(np.abs(log.flight.enu[:, 2] - true_up)) < 0.02  # the estimate's height above home is right too
    ct = analyze_run(run)["dataflash_check"]["cross_track"]
    assert ct["truth"]["positions_max_m"] < 0.05 and ct["truth"]["largest_difference_m"] < 0.02 and ct["agree"], ct["verdict"]


def test_a_3_5_logs_photo_items_keep_their_parameters(tmp_path):
    """3.5's CMD carries a DO_DIGICAM_CONTROL's x (shoot: 1) as it is, not as degrees (AP_Mission::
    mission_cmd_to_mavlink's exception): read as 1e7 before, the log's inspection mission was another mission."""
    from dataclasses import replace

    from dataflash import FORMATS
    from mission.analysis.logs import read_vehicle_log
    from mission.items import DO_DIGICAM_CONTROL, SHOOT, Item

    old = {**FORMATS, "CMD": (150, "QHHHfffffff", "TimeUS,CTot,CNum,CId,Prm1,Prm2,Prm3,Prm4,Lat,Lng,Alt")}
    items = land_without_direction(build_mission(DOC["waypoints"], 2.0, "land"))
    shoot = Item(seq=len(items) - 1, frame=2, command=DO_DIGICAM_CONTROL, x=SHOOT)
    items = items[:-1] + [shoot, replace(items[-1], seq=len(items))]
    for name, fmt in (("old.BIN", old), ("new.BIN", FORMATS)):
        got = read_vehicle_log(bin_log(tmp_path, name, formats=fmt, mission_items=items), SCENARIO.frame).mission
        assert [(i.command, i.x) for i in got][-2] == (DO_DIGICAM_CONTROL, SHOOT), name
