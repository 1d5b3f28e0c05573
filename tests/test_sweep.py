"""``plan-and-fly verify --wind 0,2,4``: a sweep, one campaign per value, and the curve of P(entered a
safe range) against the value; and the refusals of a bad list, of a list where no sweep is flown, and
of a disturbance for --connect vehicles (unchanged).

Without SITL: each flight starts a stand-in arducopter (below) through the real --sitl path. It
serves a loopback test vehicle (tests/fakevehicle.py) on SITL's port 5760+10*I and reads the
parameter files SITL is given, the run's disturbance.parm among them; the vehicle flies its estimate
exactly while its true position (SIM_STATE) sits 0.5 s x SIM_WIND_SPD metres downwind of it. That
drift is the test double's rule, not a wind model: it makes whether a run enters a safe range depend
on the swept value through what the flight hands the simulator, and nothing else.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mission.analysis.campaign import clopper_pearson
from mission.analysis.sweep import COUNTS, setting_entry, summary_line, threshold
from mission.cli import main
from mission.cli.sweep import split_sweep
from mission.cli.verify import run_seed
from mission_plans import AROUND, write_plan
from sitl_support import free_instances

ROOT = Path(__file__).resolve().parents[1]
DRIFT_S = 0.5  # metres of true-position drift per m/s of SIM_WIND_SPD

STANDIN_SITL = '''#!{python}
"""Stands in for arducopter: a loopback test vehicle on 5760+10*I whose truth drifts downwind."""
import json, math, signal, socket, sys, time
sys.path.insert(0, {tests!r})
from fakevehicle import FakeVehicle
args = sys.argv[1:]
opt = lambda name: args[args.index(name) + 1]
instance = int(opt("--instance"))
lat, lon, alt, _ = (float(x) for x in opt("--home").split(","))
params = {{}}
for path in opt("--defaults").split(",") if "--defaults" in args else []:
    for line in open(path):
        f = line.split("#")[0].replace(",", " ").split()
        if len(f) == 2:
            params[f[0]] = float(f[1])
v = FakeVehicle(home=(lat, lon, alt), time_scale=float(opt("--speedup")))
port = 5760 + 10 * instance
v._server.close()  # the test vehicle listens on a free port; SITL's is fixed by the instance
v._server = socket.socket()
v._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
v._server.bind(("127.0.0.1", port))
v._server.listen(1)
v.port = port
drift = {drift} * params.get("SIM_WIND_SPD", 0.0)
frm = math.radians(params.get("SIM_WIND_DIR", 0.0))  # where the wind comes from: the truth sits the other way
v.truth_offset = (-drift * math.sin(frm), -drift * math.cos(frm), 0.0)
v.start()
print("SERIAL0 on TCP port %d" % port, flush=True)

def stop(*_):
    v.stop()
    json.dump({{"errors": v.errors, "truth_offset": v.truth_offset, "params": params}}, open("standin.json", "w"))
    sys.exit(0)

signal.signal(signal.SIGTERM, stop)
while True:
    time.sleep(1)
'''


def standin_sitl(directory: Path) -> Path:
    path = Path(directory) / "standin-arducopter"
    path.write_text(STANDIN_SITL.format(python=sys.executable, tests=str(ROOT / "tests"), drift=DRIFT_S))
    path.chmod(0o755)
    return path


def run_cli(argv, timeout=300):
    return subprocess.run([sys.executable, "-m", "mission.cli", *argv], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT / "tests")})


def test_a_wind_sweep_flies_a_campaign_per_value_and_draws_the_curve(tmp_path):
    """AROUND clears the pole's safe range by 1.47 m on a leg whose normal points 27 degrees off north:
    a truth 1 m south (wind 2 m/s from the north) stays out, 2 m south (wind 4) cuts in."""
    plan = write_plan(tmp_path / "in", AROUND)
    out = tmp_path / "sweep"
    r = run_cli(["verify", "--runs", "2", "--jobs", "2", "--plan", str(plan), "--out", str(out), "--no-progress",
                 "--seed", "4", "--sitl-binary", str(standin_sitl(tmp_path)), "--instance", str(free_instances(2)[0]),
                 "--speedup", "10", "--wind-dir", "0", "--wind", "4,0,2"])
    doc = json.loads((out / "campaign.json").read_text())
    sw = doc["sweep"]
    assert doc["kind"] == "sweep" and sw["option"] == "--wind" and sw["values"] == [0.0, 2.0, 4.0]  # ascending
    subs = {}
    for s in sw["settings"]:
        sub_dir = out / f"wind-{s['value']:g}"
        assert s["flown"] and s["out"] == str(sub_dir) and s["campaign"] == str(sub_dir / "campaign.json")
        sub = subs[s["value"]] = json.loads((sub_dir / "campaign.json").read_text())
        # the counts and the interval are the sub-campaign's own
        assert {k: s[k] for k in COUNTS} == {k: sub["summary"][k] for k in COUNTS}
        assert s["run_dirs"] == [e["run_dir"] for e in sub["runs"]] == [str(sub_dir / f"run-{i:03d}") for i in range(2)]
        assert sub["plan"] == doc["plan"] == str(out / "plan" / "plan.json")
        assert sub["disturbance"]["wind_speed"] == s["value"] and sub["sweep_setting"]["value"] == s["value"]
        # the same disturbance seeds at every value; the value reached the simulator, and only it differs
        assert [e["seed"] for e in sub["runs"]] == [run_seed(4, i) for i in range(2)]
        for e in sub["runs"]:
            run = json.loads((Path(e["run_dir"]) / "run.json").read_text())
            assert run["disturbance"]["seed"] == e["seed"] and run["disturbance"]["wind_speed"] == s["value"]
            if s["value"]:  # no disturbance.parm for a calm, undisturbed run
                assert run["sitl"]["boot_params"]["SIM_WIND_SPD"] == s["value"]
            standin = json.loads((Path(e["run_dir"]) / "sitl" / "standin.json").read_text())
            assert standin["errors"] == [] and standin["truth_offset"][1] == pytest.approx(-DRIFT_S * s["value"])
            rep = json.loads((Path(e["run_dir"]) / "report.json").read_text())
            assert e["entered_safe_range"] == rep["entered_safe_range"]
    # the curve: 0/2, 0/2, 2/2 with their Clopper-Pearson intervals, and where entries begin
    assert [(s["entered"], s["analysed"]) for s in sw["settings"]] == [(0, 2), (0, 2), (2, 2)]
    assert [s["entered_fraction"] for s in sw["settings"]] == [0.0, 0.0, 1.0]
    assert [s["entered_ci95"] for s in sw["settings"]] == [clopper_pearson(0, 2), clopper_pearson(0, 2), clopper_pearson(2, 2)]
    assert sw["threshold"]["value"] == 4.0 and sw["threshold"]["clear_values"] == [0.0, 2.0]
    line = "the margin stops being enough at --wind 4 m/s: the first value with any entry, 2/2 (95% CI 0.16-1.00)"
    assert line in r.stdout and line in (out / "campaign.md").read_text() and line in sw["summary"]
    assert "| 4 | 2 | 2 | 2 | 0 | 2 | 1.00 | 0.16-1.00 |" in (out / "campaign.md").read_text()
    # the exit code is the campaigns': wind 2 and 4 fail their checks
    assert r.returncode == 1, r.stdout + r.stderr
    assert subs[4.0]["summary"]["passed"] == 0
    import matplotlib.image

    img = matplotlib.image.imread(out / "campaign.png")
    assert img.shape[0] > 400 and img.shape[1] > 700  # the curve (looked at: three points, bars, the 4 m/s line)


@pytest.mark.parametrize("option,text,why", [
    ("--wind", "3,,x", "--wind 3,,x: item 2 of the list is empty"),
    ("--wind", "3,x", "--wind 3,x: item 2 of the list, 'x', is not a number"),
    ("--turbulence", "1,", "--turbulence 1,: item 2 of the list is empty"),
    ("--wind", "3,3.0", "--wind 3,3.0: 3.0 is in the list twice"),
    ("--gps", "rtk,gnss", "--gps rtk,gnss: item 2 of the list, 'gnss', is not one of none, rtk, standard"),
    ("--wind-dir", "0,400", "--wind-dir: 400.0 must be between 0 and 360 degrees"),  # each value checked before planning
    ("--turbulence", "0,40", "--turbulence: 40.0 must be between 0 and 30 m/s"),
    ("--wind", "0,40", "--wind: 40.0 must be between 0 and 30 m/s"),
])
def test_a_bad_list_is_refused_in_one_line(option, text, why, tmp_path, capsys):
    other = ["--wind", "3"] if option != "--wind" else []  # a wind, so that its direction matters
    code = main(["verify", "--runs", "2", "--sitl-binary", str(standin_sitl(tmp_path)), "--instance", str(free_instances(2)[0]),
                 "--out", str(tmp_path / "c"), "--no-progress", *other, option, text])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and why in err[0], err
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("argv,why", [
    (["verify", "--runs", "2", "--wind", "1,2", "--gps", "none,rtk"], "--gps and --wind are both given a list"),
    (["verify", "--runs", "2", "--wind", "1,2", "--wind", "3"], "--wind is given more than once"),
    (["verify", "--runs", "2", "--wind", "1,2", "--flight-allowance", "auto"], "--flight-allowance auto with a sweep"),
    # a sweep, as any disturbance, is refused for --connect vehicles: this tool sets no wind on them
    (["verify", "--runs", "2", "--connect", "tcpout://127.0.0.1:5760", "--yes", "--wind", "0,3"], "a sweep is for --sitl"),
    (["verify", "--runs", "2", "--connect", "tcpout://127.0.0.1:5760", "--yes", "--wind-dir", "0,90"], "is for --sitl"),
    (["verify", "--runs", "2", "--wind-dir", "0,90"], "with --wind 0 the wind direction changes nothing"),
    (["verify", "--runs", "2", "--connect", "tcpout://10.1.1.10:5760", "--yes", "--wind", "0,3"], "127.0.0.1"),
    # a single flight flies one value
    (["--sitl", "--wind", "3,6"], "--wind 3,6: a list of values is a sweep, which only `plan-and-fly verify` flies"),
    (["--connect", "tcpout://127.0.0.1:5760", "--gps=rtk,none"], "--gps rtk,none: a list of values is a sweep"),
    (["--plan-only", "--wind-dir", "0,90"], "--wind-dir 0,90: a list of values is a sweep"),
])
def test_a_list_where_no_sweep_is_flown_is_refused(argv, why, tmp_path, capsys):
    code = main([*argv, "--sitl-binary", str(standin_sitl(tmp_path)), "--instance", str(free_instances(2)[0]),
                 "--out", str(tmp_path / "c"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and why in err[0], err
    assert not (tmp_path / "c").exists()


def test_split_sweep_takes_the_list_out_and_keeps_the_rest():
    s = split_sweep(["--runs", "3", "--wind=9,0,3.5", "--gps", "rtk", "--seed", "2"])
    assert (s.option, s.values, s.rest) == ("--wind", [0.0, 3.5, 9.0], ["--runs", "3", "--gps", "rtk", "--seed", "2"])
    assert s.argv(3.5)[-2:] == ["--wind", "3.5"] and s.dirname(9.0) == "wind-9"
    g = split_sweep(["--gps", "standard,none", "--wind", "3"])
    assert g.values == ["standard", "none"] and g.dirname("none") == "gps-none" and g.rest == ["--wind", "3"]
    assert split_sweep(["--wind", "3", "--wind-dir", "90"]) is None


def _sub(entered, analysed, runs=4):
    runs_ = [{"run_dir": f"r{i}"} for i in range(runs)]
    return {"summary": {"runs": runs, "started": runs, "completed": analysed, "analysed": analysed, "failed": runs - analysed,
                        "refused": 0, "interrupted": 0, "passed": analysed - entered, "entered": entered,
                        "entered_fraction": entered / analysed if analysed else None,
                        "entered_ci95": clopper_pearson(entered, analysed)}, "runs": runs_}


def test_the_threshold_skips_unanalysed_values_and_says_so():
    """A value whose runs all failed (nothing analysed) is neither clear nor the threshold, and the line says
    it was not analysed; a value never flown (the sweep interrupted) says 'not flown'."""
    settings = [setting_entry(0.0, Path("w0"), _sub(0, 4)), setting_entry(3.0, Path("w3"), _sub(0, 0)),
                setting_entry(6.0, Path("w6"), _sub(1, 4)), setting_entry(9.0, Path("w9"), None)]
    t = threshold(settings)
    assert (t["value"], t["clear_values"], t["not_analysed_values"]) == (6.0, [0.0], [3.0])
    sw = {"option": "--wind", "unit": "m/s", "settings": settings, "threshold": t}
    line = summary_line(sw)
    assert "0/4 at 0, n/a at 3, 1/4 at 6, not flown at 9" in line
    assert f"at --wind 6 m/s: the first value with any entry, 1/4 (95% CI {clopper_pearson(1, 4)[0]:.2f}-" in line
    assert "before it, no run was analysed at 3" in line
    none = [setting_entry(0.0, Path("w0"), _sub(0, 4)), setting_entry(3.0, Path("w3"), _sub(0, 4))]
    t = threshold(none)
    assert t["value"] is None
    assert "no run entered at any value (at --wind 3 m/s: 0/4, 95% CI 0.00-0.60)" in summary_line(
        {"option": "--wind", "unit": "m/s", "settings": none, "threshold": t})


def test_ctrl_c_stops_the_sweep_and_keeps_what_was_flown(tmp_path):
    """A Ctrl-C during the first value's campaign: that campaign handles it as any campaign does, no other
    value is flown, and the sweep's files are still written, saying which values were not flown."""
    import signal
    import time

    from sitl_support import cli_process

    plan = write_plan(tmp_path / "in", AROUND)
    out = tmp_path / "sweep"
    argv = [sys.executable, "-m", "mission.cli", "verify", "--runs", "2", "--plan", str(plan), "--out", str(out),
            "--no-progress", "--sitl-binary", str(standin_sitl(tmp_path)), "--instance", str(free_instances(2)[0]), "--speedup", "1",
            "--wind", "0,4"]
    with cli_process(argv) as proc:
        deadline = time.monotonic() + 90
        while not (out / "wind-0" / "run-000" / "run.json").exists():  # the first flight is under way
            assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, output
    doc = json.loads((out / "campaign.json").read_text())
    assert doc["interrupted"]
    first, second = doc["sweep"]["settings"]
    sub = json.loads((out / "wind-0" / "campaign.json").read_text())
    assert first["flown"] and sub["interrupted"] and first["interrupted"] == sub["summary"]["interrupted"] == 1
    assert not second["flown"] and second["campaign"] is None and not (out / "wind-4").exists()
    assert "not flown at 4" in doc["sweep"]["summary"] and "not flown" in (out / "campaign.md").read_text()
    assert (out / "campaign.png").exists() and "Traceback" not in output
