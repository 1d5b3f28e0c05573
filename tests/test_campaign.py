"""``plan-and-fly verify`` against several loopback test vehicles at once: the bookkeeping, per-run
numbers equal to ``plan-and-fly analyze``, failures recorded while the others go on, and Ctrl-C
making every airborne vehicle safe and still writing the campaign files. Each flight is a real
plan-and-fly process; the vehicles are tests/fakevehicle.py (protocol test doubles, not simulators)."""
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fakevehicle import COPTER_MODES, FakeVehicle
from mission.analysis.campaign import clopper_pearson, summarize
from mission.cli import main
from mission_plans import AROUND, HOME, THROUGH, write_plan

ROOT = Path(__file__).resolve().parents[1]
MAV_CMD_ARM = 400


def verify_argv(vehicles, plan, out, runs, *extra):
    argv = ["verify", "--runs", str(runs), "--jobs", str(len(vehicles)), "--yes", "--plan", str(plan),
            "--out", str(out), "--no-progress", "--seed", "4", *extra]
    for v in vehicles:
        argv += ["--connect", v.url]
    return argv


def run_verify(argv, timeout=240):
    return subprocess.run([sys.executable, "-m", "mission.cli", *argv], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT / "tests")})


@pytest.fixture
def vehicles():
    vs = [FakeVehicle(home=HOME, time_scale=10.0).start() for _ in range(2)]
    yield vs
    for v in vs:
        v.stop()
    for v in vs:
        assert not v.errors, v.errors


def test_campaign_bookkeeping_matches_analyze(vehicles, tmp_path):
    vehicles[0].truth_offset = (0.0, -0.4, 0.0)
    plan = write_plan(tmp_path / "in", AROUND)
    out = tmp_path / "camp"
    r = run_verify(verify_argv(vehicles, plan, out, 4))
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads((out / "campaign.json").read_text())
    for name in ("campaign.json", "campaign.md", "campaign.png", "campaign.rrd", "plan/plan.json", "plan/plan.png"):
        assert (out / name).exists(), name
    # one plan, drawn once: every flight's plan.png is the campaign's, copied
    assert all((Path(e["run_dir"]) / "plan.png").read_bytes() == (out / "plan/plan.png").read_bytes() for e in doc["runs"])
    s = doc["summary"]
    assert (s["runs"], s["started"], s["completed"], s["analysed"], s["failed"], s["entered"]) == (4, 4, 4, 4, 0, 0)
    assert s["entered_ci95"] == pytest.approx([0.0, 0.6024], abs=1e-4)  # Clopper-Pearson, 0 of 4
    assert [r["index"] for r in doc["runs"]] == [0, 1, 2, 3]
    assert len({r["seed"] for r in doc["runs"]}) == 4
    assert doc["jobs"] == 2
    # both vehicles flew (two at once), each run an ordinary run directory with its own seed
    for entry in doc["runs"]:
        run = json.loads((Path(entry["run_dir"]) / "run.json").read_text())
        assert run["parameters"]["disturbance_seed"] == entry["seed"]
        assert run["status"] == entry["status"] == "ok"
    urls = {json.loads((Path(e["run_dir"]) / "run.json").read_text())["vehicle"] for e in doc["runs"]}
    assert urls == {v.url for v in vehicles}
    # the per-run numbers are those of `plan-and-fly analyze RUN_DIR`
    for entry in doc["runs"]:
        assert main(["analyze", entry["run_dir"], "--json"]) == 0
        rep = json.loads((Path(entry["run_dir"]) / "report.json").read_text())
        assert entry["cross_track"] == {k: rep["cross_track"][k] for k in ("mean", "rms", "p95", "max")}
        assert entry["min_clearance"] == rep["min_clearance"]
        assert entry["entered_safe_range"] == rep["entered_safe_range"]
        assert entry["flight_time_s"] == rep["flight_time_s"]
        assert entry["measured_on"] == rep["measured_on"] == "truth"
        assert entry["navigation_error"]["horizontal"] == rep["navigation_error"]["horizontal"]
    dist = s["distributions"]["cross_track_max"]
    assert dist["n"] == 4 and dist["max"] == max(e["cross_track"]["max"] for e in doc["runs"])
    assert "Entered a safe range: 0 of 4" in (out / "campaign.md").read_text()


def test_a_failed_run_is_recorded_and_the_others_go_on(vehicles, tmp_path):
    vehicles[1].refuse_start = True  # every flight on this vehicle fails at the mission start
    plan = write_plan(tmp_path / "in", AROUND)
    out = tmp_path / "camp"
    r = run_verify(verify_argv(vehicles, plan, out, 4))
    assert r.returncode == 1
    doc = json.loads((out / "campaign.json").read_text())
    statuses = [e["status"] for e in doc["runs"]]
    assert len(statuses) == 4 and "failed" in statuses and "ok" in statuses
    failed = [e for e in doc["runs"] if e["status"] == "failed"]
    assert all("refused to start the mission" in e["error"] for e in failed)
    assert doc["summary"]["failed"] == len(failed) and doc["summary"]["completed"] == 4 - len(failed)
    assert not any(v.armed for v in vehicles)  # the failed ones were disarmed on the ground


def test_a_takeoff_refusal_is_recorded_as_refused_not_failed(tmp_path):
    """One vehicle's home is 8.7 m from the start (inside --max-home-distance), 2.5 m from the pole's axis, so
    that its vertical climb is inside the pole's 3 m safe range (from the take-off's end it flies to the start
    item, the plan's first point at altitude, and on along the plan): the take-off check refuses that flight
    before arming, and the campaign says so, apart from the machinery's failures."""
    from scenario_factory import geo

    displaced = geo(8.5, -2.0)
    vs = [FakeVehicle(home=HOME, time_scale=10.0).start(),
          FakeVehicle(home=(displaced["lat"], displaced["lon"], HOME[2]), time_scale=10.0).start()]
    try:
        plan = write_plan(tmp_path / "in", AROUND)
        out = tmp_path / "camp"
        r = run_verify(verify_argv(vs, plan, out, 2))
    finally:
        for v in vs:
            v.stop()
    assert r.returncode == 1, r.stdout + r.stderr
    doc = json.loads((out / "campaign.json").read_text())
    by_status = {e["status"]: e for e in doc["runs"]}
    assert sorted(by_status) == ["ok", "refused"], [e["status"] for e in doc["runs"]]
    refused = by_status["refused"]
    assert "take-off" in refused["error"] and "inside the safe range" in refused["error"]
    assert not refused["analysed"] and refused["exit_code"] == 1
    s = doc["summary"]
    assert (s["completed"], s["refused"], s["failed"], s["analysed"]) == (1, 1, 0, 1)
    md = (out / "campaign.md").read_text()
    assert "1 refused before take-off (safety check)" in md and "0 failed" in md
    assert "| refused before take-off (safety check): the take-off" in md
    assert "1 refused before take-off (safety check)" in r.stdout
    assert "refused before take-off (safety check): the take-off" in r.stderr
    assert vs[1].commands(MAV_CMD_ARM) == [] and vs[1].got("MISSION_COUNT") == []  # nothing armed, nothing sent


def test_a_vehicle_that_is_not_there(tmp_path):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with FakeVehicle(home=HOME, time_scale=10.0) as good:
        plan = write_plan(tmp_path / "in", AROUND)
        out = tmp_path / "camp"
        argv = ["verify", "--runs", "2", "--jobs", "2", "--yes", "--plan", str(plan), "--out", str(out), "--no-progress",
                "--connect", good.url, "--connect", f"tcpout://127.0.0.1:{port}",
                "--connect-timeout", "10"]  # the absent one's wait, not the default 30 s; the good one connects in ~1 s
        r = run_verify(argv)
    assert r.returncode == 1
    doc = json.loads((out / "campaign.json").read_text())
    assert sorted(e["status"] for e in doc["runs"]) == ["failed", "ok"]
    assert [e["error"] for e in doc["runs"] if e["status"] == "failed"] == [f"no autopilot heard at tcpout://127.0.0.1:{port} within 10 s"]


def test_an_infeasible_plan_never_flies(vehicles, tmp_path):
    plan = write_plan(tmp_path / "in", THROUGH)
    r = run_verify(verify_argv(vehicles, plan, tmp_path / "camp", 2))
    assert r.returncode == 2 and "refused" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not any(v.got("MISSION_COUNT") for v in vehicles)


@pytest.mark.parametrize("argv,why", [
    (["--runs", "2", "--connect", "tcpout://10.1.1.10:5760", "--yes"], "127.0.0.1"),
    (["--runs", "2", "--connect", "tcpout://127.0.0.1:5760"], "--yes"),
    (["--runs", "0", "--connect", "tcpout://127.0.0.1:5760", "--yes"], "--runs"),
    (["--runs", "2", "--udp", "solo"], "--udp"),
])
def test_verify_refuses_bad_input(argv, why, capsys, tmp_path):
    assert main(["verify", *argv, "--out", str(tmp_path / "c"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and why in err[0], err
    assert not (tmp_path / "c").exists()


def test_ctrl_c_makes_every_vehicle_safe_and_writes_the_campaign(tmp_path):
    vs = [FakeVehicle(home=HOME, time_scale=1.0).start() for _ in range(2)]  # real time: flights last ~10 s
    try:
        plan = write_plan(tmp_path / "in", AROUND)
        out = tmp_path / "camp"
        proc = subprocess.Popen([sys.executable, "-m", "mission.cli", *verify_argv(vs, plan, out, 5)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                                env={**os.environ, "PYTHONPATH": str(ROOT / "tests")})
        deadline = time.monotonic() + 60
        while not all(v.armed and v.rel_alt > 2.0 for v in vs):  # both airborne
            assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
        assert proc.returncode == 130, stdout + stderr
        for v in vs:
            assert v.armed and v.mode == COPTER_MODES["LOITER"]  # left airborne in LOITER, as a single flight does
        doc = json.loads((out / "campaign.json").read_text())
        statuses = [e["status"] for e in doc["runs"]]
        assert statuses.count("interrupted") == 2 and statuses.count("not started") == 3
        assert doc["interrupted"] and doc["summary"]["interrupted"] == 2
        for e in doc["runs"][:2]:
            assert (Path(e["run_dir"]) / "flown.csv").exists() and e["analysed"]  # what was flown is kept and measured
        assert (out / "campaign.png").exists() and (out / "campaign.md").exists()
    finally:
        for v in vs:
            v.stop()


def test_summary_and_interval():
    assert clopper_pearson(0, 20) == pytest.approx([0.0, 0.1684], abs=1e-4)
    assert clopper_pearson(20, 20) == pytest.approx([0.8316, 1.0], abs=1e-4)
    assert clopper_pearson(3, 10) == pytest.approx([0.0667, 0.6525], abs=1e-4)
    assert clopper_pearson(0, 0) is None
    runs = [{"index": i, "status": "ok", "analysed": True, "entered_safe_range": i < 2, "passed": i >= 2,
             "measured_on": "truth", "cross_track": {"mean": 0.1, "rms": 0.1, "p95": 0.2 * i, "max": 0.3 * i},
             "min_clearance": 1.0 + i, "min_safe_range_margin": i - 0.5, "flight_time_s": 30.0,
             "navigation_error": None} for i in range(5)]
    runs.append({"index": 5, "status": "failed", "analysed": False, "entered_safe_range": None, "passed": None,
                 "measured_on": None})
    s = summarize(runs, 6)
    assert (s["runs"], s["started"], s["completed"], s["analysed"], s["failed"], s["entered"]) == (6, 6, 5, 5, 1, 2)
    assert s["entered_ci95"] == clopper_pearson(2, 5)
    assert s["distributions"]["cross_track_max"]["max"] == pytest.approx(1.2)
    assert s["distributions"]["navigation_error_p95"] is None


def auto_campaign(tmp_path, obstacles, south: float):
    """`verify --flight-allowance auto` on a straight scene with these poles, flown by two test vehicles
    that fly their estimate exactly while their truth sits ``south`` metres south: (process, out dir)."""
    from scenario_factory import enu_dict

    scenario = tmp_path / "poles.json"
    scenario.write_text(json.dumps(enu_dict(obstacles=obstacles, name="poles")))
    vs = [FakeVehicle(home=HOME, time_scale=10.0).start() for _ in range(2)]
    try:
        for v in vs:
            v.truth_offset = (0.0, -south, 0.0)
        out = tmp_path / "camp"
        argv = ["verify", "--runs", "2", "--jobs", "2", "--yes", "--scenario", str(scenario), "--out", str(out),
                "--no-progress", "--flight-allowance", "auto", "--max-fes", "4000", "--restarts", "1"]
        for v in vs:
            argv += ["--connect", v.url]
        return run_verify(argv, timeout=300), out
    finally:
        for v in vs:
            v.stop()


def test_auto_allowance_grows_until_no_run_enters(tmp_path):
    """The test vehicles fly their estimate exactly but their truth sits 1.5 m south: with the default
    0.5 m allowance the straight plan's truth cuts into the pole's safe range; round 1 plans with the
    measured clearance loss (1.5 m, p95) plus a step, and no run enters."""
    r, out = auto_campaign(tmp_path, [(10, -3.6, 2.0)], south=1.5)
    assert r.returncode == 0, r.stdout + r.stderr
    auto = json.loads((out / "auto-allowance.json").read_text())
    rounds = auto["rounds"]
    assert rounds[0]["allowance_m"] == 0.5 and rounds[0]["entered"] == 2
    assert rounds[0]["clearance_loss_p95_m"] == pytest.approx(1.5, abs=0.05)
    assert len(rounds) == 2 and rounds[1]["allowance_m"] == pytest.approx(1.6) and rounds[1]["entered"] == 0
    assert auto["chosen_allowance_m"] == pytest.approx(1.6)
    plan1 = json.loads((out / "round-1" / "plan" / "plan.json").read_text())
    assert plan1["feasible"]
    assert "round 1" in r.stdout and "chose 1.60 m" in r.stdout


def test_auto_allowance_stops_where_the_allowance_leaves_no_scenario(tmp_path):
    """Round 1's allowance (the 3 m loss plus a step) grows a second pole's safe range over the start:
    that scenario cannot be planned. The campaign stops there, says so, and still writes
    auto-allowance.json with both rounds (before, the scenario's error ended the command, exit 2, and
    the file with round 0's measurement was never written)."""
    r, out = auto_campaign(tmp_path, [(10, -3.6, 2.0), (-3.0, 3.0, 0.5)], south=3.0)
    assert r.returncode == 1, r.stdout + r.stderr
    auto = json.loads((out / "auto-allowance.json").read_text())
    rounds = auto["rounds"]
    assert rounds[0]["allowance_m"] == 0.5 and rounds[0]["entered"] == 2
    assert len(rounds) == 2 and rounds[1]["allowance_m"] > 3.0 and "start: lies inside the safe range" in rounds[1]["error"]
    assert auto["chosen_allowance_m"] is None
    assert "round 1:" in r.stdout and "stopping" in r.stdout and "Traceback" not in r.stderr


def test_a_sitl_that_will_not_start_is_recorded(tmp_path):
    """A stand-in arducopter that exits at once (tests/sitl_support.py): every run is recorded as failed
    with SITL's own words, the campaign files are written, and the planned disturbance seeds are kept."""
    from sitl_support import free_instances, make_fake_sitl

    binary = make_fake_sitl(tmp_path)
    instance = free_instances(2)[0]
    plan = write_plan(tmp_path / "in", AROUND)
    out = tmp_path / "camp"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "tests"), "FAKE_SITL_MODE": "exit"}
    r = subprocess.run([sys.executable, "-m", "mission.cli", "verify", "--runs", "3", "--jobs", "2", "--plan", str(plan),
                        "--sitl-binary", str(binary), "--instance", str(instance), "--out", str(out), "--no-progress",
                        "--wind", "4", "--gps", "rtk"], capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
    assert r.returncode == 1, r.stdout + r.stderr
    doc = json.loads((out / "campaign.json").read_text())
    assert [e["status"] for e in doc["runs"]] == ["failed"] * 3
    assert all("SITL exited with status 3" in e["error"] for e in doc["runs"])
    assert doc["summary"]["failed"] == 3 and doc["summary"]["entered_ci95"] is None
    for e in doc["runs"]:
        run = json.loads((Path(e["run_dir"]) / "run.json").read_text())
        assert run["disturbance"]["seed"] == e["seed"] and run["disturbance"]["gps"] == "rtk"
        assert run["sitl"]["boot_params"]["SIM_WIND_SPD"] == 4
        assert (Path(e["run_dir"]) / "sitl" / "disturbance.parm").exists()
    assert (out / "campaign.md").exists()


def test_a_taken_sitl_port_is_refused_before_planning(tmp_path, capsys, monkeypatch):
    from sitl_support import free_instances, make_fake_sitl

    first, second = free_instances(2)
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("0.0.0.0", 5760 + 10 * second))
        s.listen(1)
        code = main(["verify", "--runs", "2", "--jobs", "2", "--instance", str(first), "--sitl-binary", str(make_fake_sitl(tmp_path)),
                     "--out", str(tmp_path / "c"), "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(5760 + 10 * second) in err[0] and f"instance {second}" in err[0]
    assert not (tmp_path / "c").exists()


def test_a_campaign_says_whether_it_was_flown_faithfully(tmp_path):
    """Telemetry at the asked rate in vehicle time, without gaps: the check that a speed-up is not too fast."""
    from mission.analysis.campaign import telemetry, telemetry_summary, telemetry_text

    def run(name, t):
        d = tmp_path / name
        d.mkdir()
        (d / "run.json").write_text(json.dumps({"streams": {"33": {"hz": 20.0, "result": "ACCEPTED"}}}))
        rows = ["t,lat,lon,alt,east,north,up,vn,ve,vd,seq"] + [f"{x:.3f},12.1,109.1,5,0,0,5,0,0,0,2" for x in t]
        (d / "flown.csv").write_text("\n".join(rows) + "\n")
        return {"telemetry": telemetry(d)}

    steady = [k * 0.05 for k in range(400)]
    gappy = steady[:100] + steady[110:]  # half a second lost
    good, bad = run("good", steady), run("bad", gappy)
    assert good["telemetry"] == {"asked_hz": 20.0, "samples": 400, "rate_hz": 20.0, "longest_gap_s": 0.05}
    assert bad["telemetry"]["longest_gap_s"] == 0.55
    assert telemetry_summary([good], 20)["faithful"]
    summary = telemetry_summary([good, bad], 50)
    assert not summary["faithful"] and summary["longest_gap_s_max"] == 0.55
    assert "NOT flown faithfully" in telemetry_text(summary) and "--speedup 50" in telemetry_text(summary)


def test_a_campaign_flies_at_its_own_speedup_unless_told():
    from mission.cli.verify import CAMPAIGN_SPEEDUP, with_campaign_speedup

    assert with_campaign_speedup(["--wind", "5"]) == ["--wind", "5", "--speedup", repr(CAMPAIGN_SPEEDUP)]
    assert with_campaign_speedup(["--speedup", "5"]) == ["--speedup", "5"]
    assert with_campaign_speedup(["--speedup=7"]) == ["--speedup=7"]
    assert CAMPAIGN_SPEEDUP > 5  # a single flight's default
