"""The vehicle's DataFlash log into the run directory: after landing (``--no-log-download`` skips it), or
later with ``plan-and-fly fetch-log RUN_DIR`` for a run that skipped it or was cut off (it resumes a
partial download). Only from a vehicle a fresh heartbeat shows disarmed (mission.vehicle.logdownload).
The analysis then checks the flight against it (report.json ``dataflash_check``: the mission in the log
against the upload, the log's track against flown.csv)."""
from __future__ import annotations

import argparse
import asyncio
import json
from pathlib import Path

from mstlbo.world.scenario import ScenarioError

from .common import EXIT_FAILED, EXIT_OK, die, say

BUDGET_S = 60.0  # after landing, the log download's time before the report is written (the rest: fetch-log)


def add_options(group) -> None:
    group.add_argument("--no-log-download", action="store_true",
                       help="after landing, do not download the vehicle's DataFlash log into the run directory "
                            "(plan-and-fly fetch-log RUN_DIR gets it later)")
    group.add_argument("--log-budget", type=_seconds, default=BUDGET_S, metavar="SECONDS",
                       help="after landing, at most this long for the log download (the parts covering flown.csv's "
                            "telemetry gaps first, from which the report fills them) before the report is written; "
                            "what is not in by then is kept and `plan-and-fly fetch-log RUN_DIR` goes on from there "
                            f"(default: {BUDGET_S:g}; a Solo at range streams a few tens of kB/s)")


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be more than 0 s, got {text}")
    return value


async def vehicle_log(link, run_dir: Path, log_id: int | None = None, budget_s: float | None = None, gaps=None) -> dict:
    """Download the newest log (or ``log_id``) of a disarmed vehicle into ``run_dir``, pausing after
    ``budget_s``; ``gaps``: flown.csv's telemetry gaps on the vehicle's boot clock (:func:`telemetry_gaps_boot_s`),
    whose parts of the log come first. Returns run.json's ``log_download`` (``complete`` False with ``error``
    when it could not)."""
    from ..vehicle.link import LinkError
    from ..vehicle.logdownload import LIST_WITHIN_S, download_log, settled_logs

    if link.fresh_mode() is None:  # a link just opened: its next heartbeat tells
        try:
            await link.wait_message("HEARTBEAT", timeout=5.0, fresh=True)
        except TimeoutError:
            pass
    if link.armed is not False or link.fresh_mode() is None:
        return _failed("the vehicle is not seen disarmed (ArduPilot serves its logs on the ground, disarmed)")
    try:
        # the listing may take as long as the budget: over a poor link a listing lost is not a log lost
        entries = await settled_logs(link, within_s=max(LIST_WITHIN_S, budget_s or 0.0))
        if not entries:
            return _failed("the vehicle offered no log (no LOG_ENTRY answered LOG_REQUEST_LIST)")
        chosen = [e for e in entries if log_id is None or e["id"] == log_id]
        if not chosen:
            return _failed(f"the vehicle has no log {log_id} (it has {', '.join(str(e['id']) for e in entries)})")
        entry = chosen[-1]  # the newest: ArduPilot starts a log at arming, so the flight's own
        say(f"log download: log {entry['id']} of {len(entries)}, {entry['size'] / 1e6:.2f} MB, into {run_dir}")
        return await download_log(link, entry, run_dir, say, budget_s=budget_s, gaps=gaps)
    except LinkError as exc:  # LogDownloadError too: the partial file stays for fetch-log
        return _failed(str(exc))


def _failed(why: str) -> dict:
    return {"complete": False, "error": why}


async def download_after_landing(job) -> None:
    """The flight's log, with the link still open; a Ctrl-C stops the download (the partial file stays)."""
    if job.args.no_log_download or job.sitl or job.link is None or job.recorder is None or not job.recorder.samples:
        return  # SITL's log is copied from its directory; no flight, no log of it
    gaps = telemetry_gaps_boot_s(job.run_dir / "flown.csv", job.recorder.t0_ms)
    if gaps:
        say(f"log download: flown.csv has {len(gaps)} telemetry gap(s) longer than {_max_gap_s():g} s: "
            "the parts of the log that cover them come first")
    try:
        found = await vehicle_log(job.link, job.run_dir, budget_s=job.args.log_budget, gaps=gaps)
    except asyncio.CancelledError:
        asyncio.current_task().uncancel()
        found = _failed("interrupted (Ctrl-C)")
    job.record["log_download"] = found
    if not found["complete"]:
        say(f"log download: not done: {found['error']}; `plan-and-fly fetch-log {job.run_dir}` gets it later")


def _max_gap_s() -> float:
    from ..analysis.measure import Thresholds

    return Thresholds().max_sample_gap_s


def telemetry_gaps_boot_s(flown_csv: Path, t0_ms: int | None) -> list[list[float]]:
    """flown.csv's telemetry gaps longer than the analysis's ``max_sample_gap_s`` (the ones it fills from the
    log, mission.analysis.logfill), as [t_from, t_to] on the vehicle's boot clock: flown.csv's t plus its
    t = 0 (run.json's ``flight.t0_boot_ms``, the DataFlash log's TimeUS clock); none without either."""
    import numpy as np

    from ..flown import FlightLogError, read_flown

    if t0_ms is None or not flown_csv.exists():
        return []
    try:
        t = read_flown(flown_csv).t
    except FlightLogError:
        return []
    at = np.nonzero(np.diff(t) > _max_gap_s())[0]
    return [[t0_ms / 1000.0 + float(t[i]), t0_ms / 1000.0 + float(t[i + 1])] for i in at]


def fetch_log_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="plan-and-fly fetch-log", description="Download the vehicle's DataFlash log of a run "
                                "into RUN_DIR (resuming a partial download), then analyse the run again with it. "
                                "Exit 0 done, 1 no log or the download stopped, 2 bad input.")
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--connect", metavar="URL", help="the vehicle (default: the one run.json recorded)")
    p.add_argument("--udp", metavar="solo|HOST:PORT", help="the vehicle over UDP, as for a flight")
    p.add_argument("--mavlink", choices=("auto", "1", "2"), default="auto", help="MAVLink version, as for a flight (default: auto)")
    p.add_argument("--id", type=int, help="the log's number on the vehicle (default: the one a paused download of this "
                   "run was fetching, run.json log_download.id; else the newest)")
    return p


def fetch_log_command(argv: list[str]) -> int:
    args = fetch_log_parser().parse_args(argv)
    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        return die(f"{run_dir}: not a run directory")
    run_path = run_dir / "run.json"
    try:
        run = json.loads(run_path.read_text()) if run_path.exists() else {}
    except (OSError, ValueError) as exc:
        return die(f"{run_path}: cannot be read: {exc}")
    from ..vehicle.link import connection_url

    try:
        url = connection_url(args) if (args.connect or args.udp) else run.get("vehicle")
    except ValueError as exc:
        return die(str(exc))
    if not isinstance(url, str) or "://" not in url:
        return die(f"{run_path}: vehicle: no vehicle URL recorded (a SITL run keeps its log already); give --connect URL or --udp")
    solo = args.udp == "solo" or (not args.udp and (run.get("parameters") or {}).get("udp") == "solo")
    log_id = args.id
    earlier = run.get("log_download") if isinstance(run.get("log_download"), dict) else {}
    if log_id is None and isinstance(earlier.get("id"), int) and not earlier.get("complete"):
        # The log a paused download was fetching: the vehicle may have started newer ones since (SITL and ArduPilot
        # with LOG_DISARMED, or a reboot), and the newest would not be this flight's.
        log_id = earlier["id"]
    found = asyncio.run(_fetch(url, args.mavlink, solo, run_dir, log_id))
    if run:
        run["log_download"] = found
        from mstlbo.world.export import write_json

        write_json(run_path, run)
    if not found["complete"]:
        return die(f"log download: {found['error']}", EXIT_FAILED)
    return _analyse_again(run_dir)


async def _fetch(url: str, mavlink: str, solo: bool, run_dir: Path, log_id: int | None) -> dict:
    from ..vehicle.connect import open_link
    from ..vehicle.link import LinkError

    try:
        link = await open_link(url, 30.0, mavlink=mavlink, solo=solo, say=say)
    except LinkError as exc:
        return _failed(str(exc))
    try:
        return await vehicle_log(link, run_dir, log_id)
    finally:
        await link.close()


def _analyse_again(run_dir: Path) -> int:
    """The reports and recording.rrd again, now with the log (its check, the gaps it fills); none without a
    flight to analyse."""
    if not (run_dir / "flown.csv").exists():
        return EXIT_OK
    from ..analysis.recording import write_recording
    from ..analysis.report import summary_lines
    from .analyze import analyze_and_report

    try:
        analysis = analyze_and_report(run_dir)
        write_recording(run_dir, analysis)
    except ScenarioError as exc:
        return die(str(exc))
    report = analysis.report
    for line in summary_lines(report):
        say(f"analysis: {line}")
    check = report.get("dataflash_check") or {}
    if "mission_matches_upload" in check:
        say(f"log check: the mission in {check['file']} {'matches' if check['mission_matches_upload'] else 'DIFFERS from'} the upload")
    return EXIT_OK
