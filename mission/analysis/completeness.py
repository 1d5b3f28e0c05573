"""Whether a run's record covers its whole flight: report.json's ``record``, its summary line and report.md's section.

A killed process or a power cut leaves two traces: flown.csv's last line cut off mid-write (read as
such by mission.flown.split_cut_end: the complete lines are judged, the cut end is not) and run.json
still saying "running" (mission.cli.rundir writes it at every phase and once a second in flight).
Either way the flight went on past what the record holds, or may have: the check ``record_complete``
fails, and everything else is still measured on what there is. A process killed after its flight phase
ended (during the analysis, say) left the flight's record whole: that is only noted.
"""
from __future__ import annotations


def record_state(log, run_info: dict, live: bool = False) -> dict:
    """report.json's ``record``. ``live``: the analysis runs in the process that flew (run.json says
    "running" because that process is still writing it)."""
    status = run_info.get("status")
    abandoned = status == "running" and not live
    phases = run_info.get("phases")
    flight_ended = ("flight" in phases) if abandoned and isinstance(phases, dict) else None
    flight = run_info.get("flight") if isinstance(run_info.get("flight"), dict) else {}
    cut = getattr(log, "cut", None)
    return {
        "complete": cut is None and not (abandoned and not flight_ended),
        "flown_cut": cut,
        "run_status": status if isinstance(status, str) else None,
        "abandoned": abandoned,
        "flight_ended": flight_ended,
        # What run.json's last write (about once a second in flight) had counted: the flight went at least this far.
        "run_json_samples": _number(flight.get("samples")) if abandoned else None,
        "run_json_vehicle_s": _number(flight.get("vehicle_s")) if abandoned else None,
    }


def _number(v):
    return v if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def record_lines(r: dict) -> list[str]:
    """The summary's lines on the record; none for a whole one."""
    rec = r.get("record") or {}
    out = []
    cut = rec.get("flown_cut")
    if cut:
        nul = f", {cut['nul_bytes']} of them NUL" if cut["nul_bytes"] else ""
        out.append(f"record CUT SHORT: flown.csv was cut off at line {cut['line']} ({cut['bytes']} bytes{nul}: "
                   f"{cut['text']!r}), not judged; judged: the {r['samples']['total']} complete samples to "
                   f"t {cut['last_complete_t']:.1f} s")
    if rec.get("abandoned"):
        ran = rec.get("run_json_vehicle_s")
        went = f"; its last write counted {rec.get('run_json_samples')} samples to t {ran:.1f} s" if ran is not None else ""
        after = ("the flight phase had ended, so the flight's record is whole" if rec.get("flight_ended")
                 else "the flight's end is not in the record")
        out.append(f"run.json still says 'running' (phase {r.get('run', {}).get('phase') or '?'}): the process that flew "
                   f"ended without finishing its record{went}; {after}")
    return out


def record_markdown(r: dict) -> str:
    """report.md's section, empty for a whole record."""
    lines = record_lines(r)
    if not lines:
        return ""
    verdict = ("the record does not cover the whole flight: check `record_complete` fails" if not r["record"]["complete"]
               else "the flight's own record is whole: check `record_complete` passes")
    return ("## Record cut short\n\n" + "\n".join(f"- {s}" for s in lines)
            + f"\n\nEverything in this report is measured on the complete lines only; {verdict}.\n")
