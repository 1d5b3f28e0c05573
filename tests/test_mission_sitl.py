"""plan-and-fly --sitl end to end in real ArduCopter SITL (skipped without a binary): two instances at once,
and Ctrl-C mid-flight. Through the installed CLI, as a user runs it."""
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from mission.flown import COLUMNS, read_flown
from sitl.generations import binary_version
from sitl_support import cli_process, free_instance, free_instances, processes_in, wait_gone

pytestmark = [pytest.mark.sitl, pytest.mark.slow, pytest.mark.sitl_matrix]
CLI = [sys.executable, "-m", "mission.cli"]


def sitl_cmd(binary, out, instance, *extra):
    return [*CLI, "--sitl", "--sitl-binary", str(binary), "--instance", str(instance), "--speedup", "5",
            "--out", str(out), "--no-progress", *extra]


@pytest.fixture(scope="module")
def two_runs(sitl_binary, tmp_path_factory):
    base = tmp_path_factory.mktemp("sitl")
    procs = []
    for k, instance in enumerate(free_instances(2)):
        out = base / f"run{k}"
        procs.append((out, instance, subprocess.Popen(sitl_cmd(sitl_binary, out, instance, "--max-fes", "20000", "--seed",
                                                               str(k + 1)),
                                                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)))
    results = []
    for out, instance, p in procs:
        try:
            output, _ = p.communicate(timeout=240)
        finally:
            if p.poll() is None:
                p.kill()
        results.append((out, p.returncode, output, instance))
    return results


@pytest.mark.parametrize("index", [0, 1])
def test_flies_the_plan_and_lands_at_the_goal(two_runs, index, sitl_binary):
    out, code, output, instance = two_runs[index]
    assert code == 0, output
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "ok" and run["sitl"]["instance"] == instance
    assert run["verify"]["verified"] and run["verify"]["attempts"][-1]["differences"] == []
    version = binary_version(sitl_binary)  # the generation flown is the one the binary is
    assert version is None or ".".join(map(str, version)) in (run["autopilot"]["version"] or ""), run["autopilot"]
    last_seq = run["mission_items"][-1]["seq"]
    f = read_flown(out / "flown.csv")
    assert (out / "flown.csv").read_text().splitlines()[0] == ",".join(COLUMNS)
    assert f["seq"].max() >= last_seq or last_seq in run["flight"]["reached"]
    goal_seq = run["goal_seq"]
    assert all(s in run["flight"]["reached"] for s in range(run["first_waypoint_seq"], goal_seq + 1))
    goal = json.loads((out / "plan.json").read_text())["path_enu"][-1]
    assert np.hypot(f["east"][-1] - goal[0], f["north"][-1] - goal[1]) < 2.0
    assert f["alt"][-1] < 0.5 and f["up"].max() > 3.0
    dt = np.diff(f["t"])
    # >= 10 Hz of vehicle time; before 3.6 GLOBAL_POSITION_INT carries the last GPS fix's time
    # (ArduCopter/GCS_Mavlink.cpp send_location), so the distinct samples come at SITL's GPS rate, 5 Hz
    period = 0.2 if version is not None and version < (3, 6) else 0.1
    assert np.all(dt > 0) and np.median(dt) <= period + 1e-6
    assert f["t"][-1] > 1.5 * run["flight"]["wall_s"]  # vehicle seconds (speedup 5), not wall seconds
    assert (out / run["sitl"]["files"]["dataflash_log"]).stat().st_size > 10_000
    assert (out / "sitl.log").exists() and not processes_in(out / "sitl")


def test_ctrl_c_mid_flight_leaves_loiter_and_the_recording(two_runs, sitl_binary, tmp_path):
    plan = two_runs[0][0] / "plan.json"
    out = tmp_path / "run"
    with cli_process(sitl_cmd(sitl_binary, out, free_instance(), "--plan", str(plan), "--speed", "3")) as proc:
        deadline = time.monotonic() + 120
        while True:
            assert proc.poll() is None and time.monotonic() < deadline, "the flight never reached altitude"
            csv = out / "flown.csv"
            rows = csv.read_text().splitlines()[1:] if csv.exists() else []
            if rows and float(rows[-1].split(",")[6]) > 3.0:
                break
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        output, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, output
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "interrupted"
    assert run["flight"]["safe_action"] == "switched to LOITER" and run["flight"]["final_mode"] == "LOITER"
    f = read_flown(out / "flown.csv")
    assert len(f["t"]) == run["flight"]["samples"] and f["up"].max() > 3.0
    assert run["sitl"]["exit_status"] is not None and not wait_gone(processes_in(out / "sitl"), 5)
