"""A record cut short is still a record (issue 23, item 3).

A killed process or a power cut leaves flown.csv with its last line cut off mid-write (the recorder
writes whole lines, so a missing line end is the trace), sometimes followed by NUL bytes (a file
system that grew the file before its data landed), and run.json still saying "running". The complete
lines are judged; how much was cut, and where, is said; a corrupt line in the middle is still refused.
"""
from __future__ import annotations

import json

import pytest

from mission.analysis.measure import analyze
from mission.analysis.report import markdown, summary_lines
from mission.cli.analyze import analyze_and_report, analyze_command
from test_analysis import STRAIGHT, densify, make_scenario, write_run


def _good_run(path):
    return write_run(path, make_scenario(), STRAIGHT, densify(STRAIGHT, 0.1) + [0, 0.3, 0])


def _cut_last_line(run, keep_chars: int, padding: bytes = b"") -> tuple[int, bytes]:
    """Cut flown.csv's last line after ``keep_chars`` characters; returns (its line number, what stays of it)."""
    path = run / "flown.csv"
    data = path.read_bytes()
    start = data.rstrip(b"\n").rfind(b"\n") + 1
    kept = data[start:start + keep_chars]
    path.write_bytes(data[:start] + kept + padding)
    return data[:start].count(b"\n") + 1, kept


def _drop_last_line(run) -> None:
    path = run / "flown.csv"
    data = path.read_bytes()
    path.write_bytes(data[:data.rstrip(b"\n").rfind(b"\n") + 1])


@pytest.mark.parametrize("padding", [b"", b"\0" * 300])
def test_a_cut_last_line_is_judged_on_the_complete_lines(tmp_path, capsys, padding):
    cut_run, whole_run = _good_run(tmp_path / "cut"), _good_run(tmp_path / "whole")
    line, kept = _cut_last_line(cut_run, 14, padding)
    _drop_last_line(whole_run)
    rc = analyze_command([str(cut_run)])
    out, err = capsys.readouterr()
    assert rc == 1 and err == ""  # judged (a check fails), not refused
    r = json.loads((cut_run / "report.json").read_text())
    whole = analyze(whole_run).report
    assert r["samples"]["total"] == whole["samples"]["total"] == line - 2  # the header and the cut line are not samples
    assert r["cross_track"] == whole["cross_track"] and r["min_clearance"] == whole["min_clearance"]
    cut = r["record"]["flown_cut"]
    assert cut["line"] == line and cut["bytes"] == len(kept) + len(padding) and cut["nul_bytes"] == len(padding)
    assert cut["text"] == kept.decode()
    assert cut["last_complete_t"] == pytest.approx(whole["window"]["t_end"], abs=0.2)
    assert r["record"]["complete"] is False
    assert r["failed_checks"] == ["record_complete"]  # everything else passes, as on the whole record
    assert [c["name"] for c in whole["checks"] if not c["passed"]] == []
    head = out.splitlines()
    assert any(f"flown.csv was cut off at line {line}" in s and f"{len(kept) + len(padding)} bytes" in s for s in head)
    assert f"line {line}" in (cut_run / "report.md").read_text()


def test_a_corrupt_line_in_the_middle_is_still_refused(tmp_path, capsys):
    run = _good_run(tmp_path)
    path = run / "flown.csv"
    lines = path.read_text().splitlines(keepends=True)
    lines[40] = lines[40][:14] + "\n"  # the same cut, but with lines after it: not a cut-off end
    path.write_text("".join(lines))
    rc = analyze_command([str(run)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "flown.csv" in err and "line 41: missing value" in err
    assert not (run / "report.json").exists()


def test_a_short_last_line_with_its_line_end_is_corrupt_not_cut(tmp_path, capsys):
    """The recorder writes the line end last: a short line that has one was written short, not cut."""
    run = _good_run(tmp_path)
    line, _ = _cut_last_line(run, 14, b"\n")
    assert analyze_command([str(run)]) == 2
    assert f"line {line}: missing value" in capsys.readouterr().err


def test_only_a_cut_row_after_the_header_is_no_record(tmp_path, capsys):
    run = _good_run(tmp_path)
    path = run / "flown.csv"
    header, first = path.read_text().splitlines()[:2]
    path.write_text(header + "\n" + first[:10])
    assert analyze_command([str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert "flown.csv" in err and "rows" in err and "cut off" in err


def _run_json(run, **fields):
    doc = {"tool": "plan-and-fly", "status": "running", "phase": "flight", "phases": {"connect": 1.0},
           "flight": {"samples": 2000, "vehicle_s": 250.0}, **fields}
    (run / "run.json").write_text(json.dumps(doc))


def test_a_run_left_running_by_a_killed_process_says_so(tmp_path, capsys):
    run = _good_run(tmp_path)
    _run_json(run)
    rc = analyze_command([str(run)])
    out = capsys.readouterr().out
    r = json.loads((run / "report.json").read_text())
    rec = r["record"]
    assert rec["run_status"] == "running" and rec["abandoned"] and not rec["flight_ended"]
    assert rec["run_json_vehicle_s"] == 250.0 and rec["run_json_samples"] == 2000
    assert rc == 1 and r["failed_checks"] == ["record_complete"]
    line = next(s for s in out.splitlines() if "run.json" in s)
    assert "still says 'running'" in line and "phase flight" in line and "250.0 s" in line
    assert "running" in markdown(r)


def test_a_process_killed_after_the_flight_only_notes_it(tmp_path):
    run = _good_run(tmp_path)
    _run_json(run, phase="analysis", phases={"connect": 1.0, "flight": 60.0})
    r = analyze(run).report
    assert r["record"]["abandoned"] and r["record"]["flight_ended"] and r["record"]["complete"]
    assert r["passed"]
    assert any("still says 'running'" in s and "the flight phase had ended" in s for s in summary_lines(r))


def test_the_flying_process_own_analysis_is_not_abandoned(tmp_path):
    """While plan-and-fly analyses its own flight, run.json still says 'running': that is no killed process."""
    run = _good_run(tmp_path)
    _run_json(run)
    r = analyze_and_report(run, run_info={"status": "running", "phase": "analysis"}).report
    assert not r["record"]["abandoned"] and r["passed"]


def test_a_whole_record_reports_complete(tmp_path):
    r = analyze(_good_run(tmp_path)).report
    assert r["record"] == {"complete": True, "flown_cut": None, "run_status": None, "abandoned": False,
                           "flight_ended": None, "run_json_samples": None, "run_json_vehicle_s": None}
    assert not any("cut off" in s or "run.json" in s for s in summary_lines(r))
