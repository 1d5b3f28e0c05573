"""A link cut judged in full from the vehicle's own log (issue 23, item 2): flown.csv's telemetry gaps
filled from the run's DataFlash log, marked so in report.json, report.md and the figures."""
from __future__ import annotations

import json

import pytest

from mission.analysis.recording import write_recording
from mission.analysis.report import summary_lines
from mission.cli.analyze import analyze_and_report, analyze_run
from rerun_sink import static_entities
from test_logs import DOC, write_run_with_bin


@pytest.fixture
def plan(tmp_path):
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(DOC))
    return path


def test_a_ten_second_link_cut_passes_from_the_log(tmp_path, plan):
    for d in ("whole", "cut"):
        (tmp_path / d).mkdir()
    whole = analyze_run(write_run_with_bin(tmp_path / "whole", plan, gap=(0.0, 0.0)))
    run = write_run_with_bin(tmp_path / "cut", plan, gap=(3.0, 13.0))  # 10 s without telemetry, past the pole
    bin_file = run / "00000001.BIN"
    bin_file.rename(run / "kept.off")
    without = analyze_run(run)
    assert "telemetry_complete" in without["failed_checks"] and "telemetry_from_log" not in without
    (run / "kept.off").rename(bin_file)
    r = analyze_run(run)
    assert r["passed"], r["failed_checks"]
    f = r["telemetry_from_log"]
    assert f["file"] == "00000001.BIN" and f["gaps"] == 1 and 99 <= f["samples_added"] <= 101  # POS at 10 Hz for 10 s
    assert f["intervals"][0]["t_from"] == pytest.approx(2.95, abs=0.01) and f["intervals"][0]["t_to"] == pytest.approx(13.0, abs=0.01)
    assert r["telemetry_gaps"]["count"] == 0
    assert r["min_clearance"] == pytest.approx(whole["min_clearance"], abs=0.05)  # the pass by the pole, seen in the log
    assert r["measured_on"] == "estimate"  # the log's truth is not made flown.csv's (it has none)
    assert r["dataflash_check"]["gaps"]["count"] == 1  # the comparison is of flown.csv as the link carried it
    line = next(s for s in summary_lines(r) if "filled from the vehicle's log" in s)
    assert "00000001.BIN" in line and "-13.0 s" in line
    assert "filled from the vehicle's log" in (run / "report.md").read_text()


def test_the_filled_samples_are_marked_in_the_recording(tmp_path, plan):
    run = write_run_with_bin(tmp_path, plan, gap=(3.0, 13.0))
    a = analyze_and_report(run)
    assert int(a.log["from_log"].sum()) == a.report["telemetry_from_log"]["samples_added"]
    write_recording(run, a)
    assert "/world/vehicle/from_log" in static_entities(run / "recording.rrd")


def test_short_gaps_below_the_limit_are_left_alone(tmp_path, plan):
    run = write_run_with_bin(tmp_path, plan, gap=(4.0, 4.5))  # 0.55 s: under max_sample_gap_s (1 s)
    r = analyze_run(run)
    assert r["passed"] and "telemetry_from_log" not in r
