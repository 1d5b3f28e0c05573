"""``verify --ray local``: each flight a Ray task that runs the same flight process as ``--jobs`` and
sends its run directory back; against loopback test vehicles here (tests/test_replay_sitl.py flies
SITL). The campaign is the same runs, seeds and verdicts as with worker processes."""
import json
from pathlib import Path

import pytest

from test_campaign import AROUND, run_verify, vehicles, verify_argv, write_plan  # noqa: F401 - the campaign tests' set-up
from mission.cli.ray_flights import _set

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[cluster]')")

SAME = ("index", "seed", "entered_safe_range", "measured_on")  # the status may differ: a telemetry-gap check under load


@pytest.mark.slow
def test_ray_local_flies_the_campaign_that_worker_processes_fly(vehicles, tmp_path):
    vehicles[0].truth_offset = (0.0, -0.4, 0.0)
    plan = write_plan(tmp_path / "in", AROUND)
    # exit 0 or 1 (a run may fail a telemetry-gap check on a loaded machine): what is compared is below
    r = run_verify(verify_argv(vehicles, plan, tmp_path / "ray", 4, "--ray", "local"), timeout=400)
    assert r.returncode in (0, 1) and "4/4 completed" in r.stdout, r.stdout + r.stderr
    p = run_verify(verify_argv(vehicles, plan, tmp_path / "jobs", 4), timeout=400)
    assert p.returncode in (0, 1) and "4/4 completed" in p.stdout, p.stdout + p.stderr
    by_ray, by_jobs = (json.loads((tmp_path / d / "campaign.json").read_text()) for d in ("ray", "jobs"))
    assert [{k: e[k] for k in SAME} for e in by_ray["runs"]] == [{k: e[k] for k in SAME} for e in by_jobs["runs"]]
    assert by_ray["summary"]["completed"] == by_jobs["summary"]["completed"] == 4
    assert "--ray" in by_ray["command_line"]
    for entry in by_ray["runs"]:  # each run directory came back whole, where --jobs would have written it
        d = Path(entry["run_dir"])
        assert d.parent == tmp_path / "ray"
        for name in ("run.json", "flown.csv", "report.json", "console.log", "plan.json"):
            assert (d / name).exists(), (d, name)
        run = json.loads((d / "run.json").read_text())
        assert run["status"] == "ok" and run["parameters"]["disturbance_seed"] == entry["seed"]
        assert entry["cross_track"]["max"] == json.loads((d / "report.json").read_text())["cross_track"]["max"]


def test_the_task_rewrites_only_the_node_local_options():
    argv = ["--plan", "/head/plan.json", "--out", "/head/run-003", "--sitl", "--instance", "0", "--sitl-binary", "/head/ac"]
    assert _set(argv, "--out", "/tmp/x/run-003") == ["--plan", "/head/plan.json", "--out", "/tmp/x/run-003", "--sitl",
                                                      "--instance", "0", "--sitl-binary", "/head/ac"]
    assert _set(argv, "--sitl-binary", None) == argv[:-2]
