"""``plan-and-fly --sitl | --udp | --connect``: plan (or load a plan), check, upload, verify, fly, record.

Order, so that nothing unsafe reaches a vehicle: the plan is checked before connecting; readiness,
the home check and (for a real vehicle) a person's 'yes' come before any upload; the mission flies
only once its read-back matches what was sent. run.json is written on every exit path; a local
SITL is stopped on every exit path and its dataflash log kept in the run directory.
"""
from __future__ import annotations

import asyncio
import os
import shutil
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

from mstlbo.world.scenario import ScenarioError

from ..items import (DEFAULT_MOUNT, DEFAULT_SPEED_M_S, DO_CHANGE_SPEED, NAV_WAYPOINT, build_mission, hold_s,
                     ScanError, mission_size_refusal, mission_size_warning, photo_seqs, scan_ranges, waypoint_seqs)
from ..vehicle.fence import describe_fence, flight_fence_action, install_fence, restore_fence
from ..vehicle.connect import open_link
from ..vehicle.firmware import refusal
from ..vehicle.fly import AIRBORNE_M, FlightError, configure_streams, fly, flight_limit_s, new_state, return_to_launch
from ..vehicle.link import Link, LinkError, connection_url
from ..vehicle.mavsdk_link import mavsdk_log_lines
from ..vehicle.readiness import ReadinessError, wait_ready
from ..vehicle.recorder import Recorder
from ..vehicle.safety import (SafetyError, check_home, check_plan, check_rtl, check_takeoff, confirm_async,
                              cornering, failsafe_returns, flight_summary, path_length, rtl_altitude)
from ..vehicle.upload import UploadError, upload_verified
from .common import (EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, UsageError, check_gimbal_args, die, plan_figure_of,
                     plan_from_args, run_dir_for, say, write_mission_files, write_plan_files)
from .rundir import RunRecord

READY_TIMEOUT_S = 120.0
FAILURES = (LinkError, ReadinessError, SafetyError, UploadError, FlightError)


@dataclass
class Job:
    """Everything one flight run needs and produces."""

    args: object
    run_dir: Path
    scenario: object
    doc: dict
    path_enu: object
    items: list
    record: RunRecord
    sitl: bool
    link: Link | None = None
    sitl_proc: object = None
    state: object = None
    recorder: Recorder | None = None
    interrupts: int = 0
    t0: float = field(default_factory=time.monotonic)
    main_task: asyncio.Task | None = None
    cancellable: bool = True  # a first Ctrl-C cancels the session (not the analysis after it)
    tasks: list = field(default_factory=list)  # started by the signal handler; all awaited before exit
    live: object = None  # the --live stream (mission.analysis.live.LiveStream) and the task feeding it
    live_task: asyncio.Task | None = None
    speed: float = DEFAULT_SPEED_M_S  # the mission's (m/s): --speed, else chosen for the vehicle (safety.cornering)
    photos: list = field(default_factory=list)  # an inspection's (plan.json's inspection.photos)
    mount: str = DEFAULT_MOUNT  # the gimbal item its photos point the camera with (mission.items.MOUNTS)
    scans: list = field(default_factory=list)  # its scans' waypoint ranges, flown slower (mission.items.scan_ranges)


def fly_command(args, plan_first=None) -> int:
    """``plan_first``: an inspection's planning (mission.cli.inspection.inspect_only), which writes its plan.json
    in the run directory; that plan is then flown as --plan flies one."""
    _check_args(args)
    claim = _claim_gimbal_instance(args)  # before planning: a taken instance 0 should not cost a plan first
    try:
        return _fly_command(args, plan_first)
    finally:
        if claim is not None:
            claim.release()


def _fly_command(args, plan_first) -> int:
    if plan_first is not None:
        code = plan_first(args)
        if code != EXIT_OK:  # an infeasible scan is not flown (its files say why)
            return code
        args.plan, args.out = str(args.inspection_plan), str(args.inspection_plan.parent)
    job = _prepare(args)
    try:
        check_plan(job.scenario, job.path_enu)  # before any connection: an infeasible plan never leaves here
    except SafetyError as exc:
        return _end(job, "refused", EXIT_FAILED, str(exc))
    up = [k for k, p in enumerate(job.photos) if float(p["gimbal_pitch_deg"]) > 0.0]
    if up and job.sitl and getattr(args, "sitl_gimbal", None) == "mavlink":  # a plan.json made for another gimbal
        k = up[0]
        return _end(job, "refused", EXIT_USAGE,
                    f"{args.plan}: inspection.photos[{k}]: gimbal_pitch_deg {float(job.photos[k]['gimbal_pitch_deg']):+g} "
                    f"(and {len(up) - 1} more above level): the Solo's gimbal stops at level (ArduPilot holds its pitch "
                    "in [-90, 0]); plan it again with --gimbal-up 0, or fly --sitl-gimbal servo")
    try:
        return asyncio.run(_run(job))
    except KeyboardInterrupt:  # a Ctrl-C outside the flight's own handling
        return _end(job, "interrupted", EXIT_INTERRUPTED, "interrupted")


def _check_args(args) -> None:
    for name, ok in (("speed", args.speed is None or 0 < args.speed <= 20), ("speedup", 0 < args.speedup <= 100),
                     ("max_home_distance", args.max_home_distance > 0), ("instance", 0 <= args.instance <= 100),
                     ("link_loss_wait", 0 < args.link_loss_wait <= 3600),
                     ("connect_timeout", 0 < args.connect_timeout <= 3600),
                     ("fence_probe_wait", 0 < args.fence_probe_wait <= 3600)):
        if not ok:
            raise UsageError(f"--{name.replace('_', '-')}: {getattr(args, name)} is out of range")
    from .live import live_target

    args.live_target = live_target(args)
    if args.udp:
        try:
            connection_url(args)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    from .disturb import disturbance_from_args

    # Bad values: one line, before planning. Kept as its JSON (run.json copies the arguments).
    args.disturbance = disturbance_from_args(args).to_dict()
    if args.sitl:  # before planning: a missing binary should not cost a plan first
        from sitl import SitlNotFound, find_binary

        try:
            args.found_sitl_binary = find_binary(args.sitl_binary)
        except SitlNotFound as exc:
            raise UsageError(str(exc)) from None
    check_gimbal_args(args)


def _claim_gimbal_instance(args):
    """With --sitl-gimbal mavlink, TCP 5762 (where SITL's simulated gimbal connects, whatever the instance:
    sitl/solo_gimbal.py) claimed for the whole command, and SITL instance 0 too where the flight's own SITL runs
    elsewhere (5762 is instance 0's SERIAL1), or one line, exit 2: nobody else who claims (the tests, verify --ray,
    another such flight) can start a SITL there meanwhile, and one already there (its ports bound) is not collided
    with."""
    if getattr(args, "sitl_gimbal", None) != "mavlink":
        return None
    from sitl.slots import LOCK_DIR, Claim, claim_instances, claim_port
    from sitl.solo_gimbal import GIMBAL_INSTANCE, GIMBAL_PORT

    port = claim_port([GIMBAL_PORT])
    if port is None:
        raise UsageError(f"--sitl-gimbal mavlink: TCP {GIMBAL_PORT}, where SITL's simulated gimbal connects whatever the "
                         f"instance, is taken (claimed in {LOCK_DIR}, or in use: SITL instance {GIMBAL_INSTANCE}'s SERIAL1 "
                         "is there); try again once it is free")
    if args.instance == GIMBAL_INSTANCE:
        return port
    inst = claim_instances(1, candidates=[GIMBAL_INSTANCE])
    if inst is None:
        port.release()
        raise UsageError(f"--sitl-gimbal mavlink: SITL instance {GIMBAL_INSTANCE} is taken (claimed in {LOCK_DIR}, or its "
                         f"TCP ports in use), and its SERIAL1 is TCP {GIMBAL_PORT}, where the simulated gimbal connects; "
                         "try again once it is free")
    return Claim(port.values + inst.values, port._fds + inst._fds)


# ---------------------------------------------------------------- the plan

def _prepare(args) -> Job:
    """Plan (or load --plan), build the mission items, write plan.json, plan.png and mission.waypoints."""
    from mstlbo.world.export import load_plan

    t_plan = time.monotonic()
    result = reference = None
    if args.plan and str(args.plan).lower().endswith(".plan"):
        from .common import load_qgc_job

        doc, scenario, path_enu = load_qgc_job(args)
    elif args.plan:
        doc, scenario, path_enu = load_plan(args.plan)
    else:
        planned = plan_from_args(args)
        scenario, doc, result, reference = planned.scenario, planned.document, planned.result, planned.reference
        path_enu = result.path
    run_dir = run_dir_for(args, scenario.name)
    speed = DEFAULT_SPEED_M_S if args.speed is None else args.speed  # until the vehicle's WPNAV_ACCEL is read
    photos = _photos_of(args, doc)
    try:
        scans = scan_ranges(doc.get("inspection"))
        items = build_mission(doc["waypoints"], speed, args.end, photos=photos, scans=scans)
    except ValueError as exc:  # a photo or scan plan.json got wrong: one line naming the file and the photo or scan
        if not photos:
            raise
        raise UsageError(f"{args.plan}: inspection.{'legs' if isinstance(exc, ScanError) else 'photos'}: {exc}") from None
    too_many = mission_size_refusal(len(items), len(photos))
    if too_many:  # before anything is written or sent
        raise UsageError(f"{args.plan or 'plan'}: inspection: {too_many}" if photos else f"plan: {too_many}")
    if photos and args.plan and Path(args.plan).parent.resolve() == run_dir.resolve():
        write_mission_files(run_dir, scenario, items)  # the inspection's own plan.json, plan.png and geo files stay
    else:
        write_plan_files(run_dir, doc, scenario, items, result, reference,
                         figure_source=plan_figure_of(args.plan) if args.plan else None)
        if photos:
            from mstlbo.inspection.files import add_photos_to_geo_files

            add_photos_to_geo_files(run_dir, doc)
    first, goal = waypoint_seqs(items)
    record = RunRecord(run_dir, getattr(args, "argv", None), args)
    record["phases"]["plan"] = round(time.monotonic() - t_plan, 3)
    record.data.update(plan={"source": args.plan or "planned", "algorithm": doc.get("algorithm"), "feasible": doc.get("feasible"),
                             "length_m": path_length(path_enu), "waypoints": len(doc["waypoints"])},
                       mission_items=[i.to_dict() for i in items], first_waypoint_seq=first, goal_seq=goal,
                       end_action=args.end, speed_m_s=speed, vehicle="sitl" if args.sitl else None)
    if photos:
        record.data["inspection"] = {"photos": len(photos), "photo_seqs": photo_seqs(items), "mount": DEFAULT_MOUNT}
    if args.sitl:
        record.data.update(disturbance=dict(args.disturbance), vehicle_profile=args.vehicle)
    return Job(args, run_dir, scenario, doc, path_enu, items, record, bool(args.sitl), speed=speed, photos=photos,
               scans=scans)


def _photos_of(args, doc: dict) -> list:
    """plan.json's inspection photos (none for a plain plan); a malformed inspection object is one line."""
    inspection = doc.get("inspection")
    if not inspection:
        return []
    photos = inspection.get("photos") if isinstance(inspection, dict) else None
    if not isinstance(photos, list) or not all(isinstance(p, dict) for p in photos):
        raise UsageError(f"{args.plan}: inspection.photos: must be a list of photos")
    for k, p in enumerate(photos):  # what the items and the geo files are made of (plan.json's photos all have it)
        missing = [f for f in PHOTO_FIELDS if f not in p]
        if missing:
            raise UsageError(f"{args.plan}: inspection.photos[{k}]: lacks {', '.join(missing)}")
    return photos


PHOTO_FIELDS = ("waypoint", "lat", "lon", "alt", "gimbal_pitch_deg", "gimbal_yaw_deg", "target", "face", "layer",
                "expected_gsd_cm_px")


def _mount_for(fw) -> str:
    """The gimbal item this generation takes (mission.items.PHOTO_ITEMS): 4.3's gimbal manager item; DO_SET_ROI on
    4.0 to 4.2 (4.0.7's SITL panics on DO_MOUNT_CONTROL, mission.items.MOUNTS; 4.1 and 4.2 not read here, so taken
    as 4.0); DO_MOUNT_CONTROL before 4.0. A firmware of unknown age is taken as today's."""
    if fw is None or not fw.lacks("gimbal_manager"):
        return "gimbal_manager"
    return "roi" if fw.version >= (4, 0) else "mount_control"


def _end(job: Job, status: str, code: int, error: str | None = None) -> int:
    job.record["wall_s"] = round(time.monotonic() - job.t0, 3)
    job.record.finish(status, code, error)
    if error:
        die(error)
    return code


# ---------------------------------------------------------------- the session

async def _run(job: Job) -> int:
    loop = asyncio.get_running_loop()
    job.main_task = asyncio.current_task()
    loop.add_signal_handler(signal.SIGINT, _on_interrupt, job, loop)
    try:
        try:
            if job.sitl:
                code, status, error = await _with_sitl(job)
            else:
                url = connection_url(job.args)
                job.record["vehicle"] = url
                code, status, error = await _session(job, url)
                from .fetchlog import download_after_landing

                await download_after_landing(job)  # the link still open; a Ctrl-C here stops only the download
        except asyncio.CancelledError:
            job.main_task.uncancel()
            code, status, error = EXIT_INTERRUPTED, "interrupted", "interrupted"
        except UsageError as exc:  # e.g. no SITL binary: one line, exit 2, run.json still written
            code, status, error = EXIT_USAGE, "error", str(exc)
        except Exception as exc:  # a bug or an unforeseen failure: still one line, still a run.json
            code, status, error = EXIT_FAILED, "failed", f"unexpected {type(exc).__name__}: {exc}"
        job.cancellable = False  # from here a Ctrl-C no longer cuts anything short
        if job.interrupts and code == EXIT_OK:
            code, status, error = EXIT_INTERRUPTED, "interrupted", "interrupted"
        if job.recorder is not None and job.recorder.samples:  # a flight, finished or not, is always measured
            # On a worker thread, so that a second Ctrl-C is still handled (and sent) meanwhile.
            passed = await asyncio.to_thread(_analyse, job)
            if code == EXIT_OK and not passed:
                code, status, error = EXIT_FAILED, "check failed", "the flight was completed but failed the analysis: see report.md"
        await _close(job)
    finally:
        loop.remove_signal_handler(signal.SIGINT)
        # The vehicle is as safe as we leave it: a Ctrl-C from here on must neither cut the records short nor,
        # once main has returned, kill the process by SIGINT (exit -2 instead of the run's code).
        signal.signal(signal.SIGINT, _after_the_flight)
        _save_mavsdk_log(job)
    code = _end(job, status, code, error)
    _summary(job)
    return code


async def _close(job: Job) -> None:
    """Every task the signal handler started is awaited; then, with the link still open, whether we
    leave a flying vehicle is said plainly; then the link closes."""
    while job.tasks:
        await asyncio.gather(job.tasks.pop(), return_exceptions=True)
    from .live import stop_live

    await stop_live(job, job.live, job.live_task)
    job.live = None
    link = job.link
    if link is None:
        return
    gpi = link.heard.latest.get("GLOBAL_POSITION_INT")
    alt = None if gpi is None else gpi["relative_alt"] / 1000.0
    flying = link.armed is not False and job.state is not None and job.state.armed and (alt is None or alt > AIRBORNE_M)
    if flying:
        fresh = link.fresh_mode() is not None
        say(f"WARNING: plan-and-fly exits with the vehicle still flying ({'' if fresh else 'last seen '}"
            f"{'?' if alt is None else f'{alt:.1f}'} m above home, {link.mode_name()}): it is no longer watched")
    if job.state is not None and "flight" in job.record.data:
        job.record["flight"].update(safe_action=job.state.safe_action, rtl_requested=job.state.rtl_requested,
                                    left_flying=bool(flying) or bool(job.state.left_flying), final_mode=link.mode_name())
    if "vehicle_lock" in job.record.data:
        job.record["vehicle_lock"]["ignored"] = link.transport_report()
    job.link = None
    await link.close()


def _after_the_flight(signum, frame) -> None:
    """SIGINT once the flight's own handler is gone: said once, otherwise ignored (the records are being
    written). os.write, not print: a handler that prints while stdout is mid-write raises on re-entry."""
    if not getattr(_after_the_flight, "said", False):
        _after_the_flight.said = True
        os.write(2, b"interrupted: the flight is over; writing its records and exiting\n")


def _on_interrupt(job: Job, loop) -> None:
    """First Ctrl-C: cancel the session (the flight makes the vehicle LOITER, if it is ours to command);
    second, while armed: SMART_RTL, else LAND, awaited before the link closes."""
    job.interrupts += 1
    if job.interrupts == 1:
        if job.cancellable:
            say("\ninterrupted: making the vehicle safe (LOITER if flying in a mode we set); Ctrl-C again for SMART_RTL "
                "(else LAND)")
            job.main_task.cancel()
        else:
            say("\ninterrupted: the flight is over; finishing the records (Ctrl-C again for SMART_RTL, else LAND, if still flying)")
    elif job.link is not None and job.state is not None and job.state.armed:
        job.tasks.append(loop.create_task(return_to_launch(job.link, job.state, say)))
    else:
        say("interrupted again: nothing to send (no flight, or the link is closed)")


async def _with_sitl(job: Job):
    from sitl import SitlError, SitlProcess

    from .disturb import sitl_setup

    binary = job.args.found_sitl_binary  # found by _check_args, before planning
    lat, lon, _ = job.scenario.start_geo
    model, params, setup = sitl_setup(job.args, job.args.disturbance, job.run_dir, lat, job.items[-1].seq)
    extra, relay = [], None
    if job.photos:  # the photos need a gimbal and a camera: SITL's servo (or MAVLink) gimbal, servo trigger (sitl/gimbal.py)
        from sitl import gimbal
        from sitl.generations import binary_version

        kind = job.args.sitl_gimbal or "servo"
        path, source = gimbal.write_params(job.run_dir / "sitl", binary_version(binary), binary, kind)
        params = [*params, path]
        setup["camera_gimbal"] = {"gimbal": kind, "params": str(path.relative_to(job.run_dir)), "mount_lines_from": source}
        if kind == "mavlink":  # the gimbal reaches its vehicle through our relay, which sets its GMB_K_RATE
            from sitl.solo_gimbal import RelayProcess, serial1_args, serves_params

            try:  # TCP 5762 was claimed before planning (_claim_gimbal_instance)
                relay = RelayProcess(job.run_dir / "sitl" / "gimbal-relay.json",
                                     serve_params=serves_params(binary_version(binary))).start()
            except OSError as exc:
                return EXIT_FAILED, "failed", f"--sitl-gimbal mavlink: the gimbal's relay did not start: {exc}"
            extra = [gimbal.MAVLINK_GIMBAL_ARG, *serial1_args(binary_version(binary), relay.vehicle_port)]
    sitl = SitlProcess(binary, home=(lat, lon, 0.0, 0.0), instance=job.args.instance, speedup=job.args.speedup,
                       workdir=job.run_dir / "sitl", model=model, params=params, extra_args=extra)
    job.record["sitl"] = {"binary": str(binary), "instance": job.args.instance, "speedup": job.args.speedup,
                          "command": sitl.command, **setup}
    try:
        with job.record.phase("sitl_start"):
            await sitl.start_async()
        job.sitl_proc = sitl
        return await _session(job, sitl.url)
    except SitlError as exc:
        return EXIT_FAILED, "failed", str(exc)
    finally:
        sitl.stop()
        if relay is not None:
            relay.stop()
            job.record["sitl"]["camera_gimbal"]["relay"] = relay.report()
        _keep_sitl_files(job, sitl)


def _keep_sitl_files(job: Job, sitl) -> None:
    """SITL's output as sitl.log and its newest dataflash log, in the run directory."""
    kept = {}
    if sitl.stdout_path.exists():
        shutil.copyfile(sitl.stdout_path, job.run_dir / "sitl.log")
        kept["output"] = "sitl.log"
    logs = sitl.log_files()
    if logs:
        dest = job.run_dir / logs[-1].name
        shutil.move(str(logs[-1]), dest)
        kept["dataflash_log"] = dest.name
    job.record["sitl"]["files"] = kept
    job.record["sitl"]["exit_status"] = sitl.returncode


async def _session(job: Job, url: str):
    """Connect, get ready, check, upload, verify, fly. Returns (exit code, status, error)."""
    rec = job.record
    try:
        with rec.phase("connect"):
            job.link = await open_link(url, job.args.connect_timeout, mavlink=job.args.mavlink, solo=job.args.udp == "solo", say=say)
        from .live import start_live

        job.live, job.live_task = start_live(job, job.link)  # from the first heartbeat: open_link has heard it
        from .disturb import gps_error_running

        async with gps_error_running(job.link, job.args.disturbance if job.sitl else None,
                                     job.scenario.start_geo[0], job.run_dir, rec.get("disturbance") or {},
                                     job.items[-1].seq):
            return await _mission(job, job.link)  # the link stays open until _close, after the analysis
    except SafetyError as exc:  # every check that raises it runs before arming: nothing took off
        return EXIT_FAILED, "refused", str(exc)
    except FAILURES as exc:
        return EXIT_FAILED, "failed", str(exc)


async def _mission(job: Job, link: Link):
    rec, args, scenario = job.record, job.args, job.scenario
    with rec.phase("readiness"):
        ready = await wait_ready(link, READY_TIMEOUT_S, need_boot=job.sitl, say=say)
    await _sitl_ground_temperature(job, link)
    fw = ready.firmware
    rec["vehicle_lock"] = {**link.lock.to_dict(), "backend": link.backend}
    rec["autopilot"] = {"version": ready.autopilot, "autopilot_version": ready.version, "home": ready.home,
                        "firmware": None if fw is None else str(fw), "lacks": [] if fw is None else fw.missing()}
    say(f"vehicle ready: {ready.autopilot or 'unknown firmware'}, home {ready.home[0]:.7f}, {ready.home[1]:.7f} "
        f"({link.backend}, MAVLink {link.wire})")
    too_old = refusal(fw)
    if too_old:
        raise SafetyError(too_old)
    if job.photos and _mount_for(fw) != job.mount:  # before consent: what is shown and uploaded is what flies
        job.mount = _mount_for(fw)
        _fly_at(job, job.speed)
        item = {"mount_control": "DO_MOUNT_CONTROL", "roi": "DO_SET_ROI"}.get(job.mount, "DO_GIMBAL_MANAGER_PITCHYAW")
        say(f"inspection: the camera is pointed with {item} on {fw}")
    dist = check_home(scenario, ready.home, args.max_home_distance)
    rec["home_distance_m"] = dist
    check_takeoff(scenario, ready.home, job.path_enu)
    params = await _failsafe_params(link)
    if not params:  # not one read answered: nothing we send reaches the vehicle (before any consent)
        hint = ("; its heartbeats arrive, so its link may carry MAVLink 1 only (a 3DR Solo's does), which MAVSDK "
                "cannot send: use --mavlink 1") if link.backend == "mavsdk" else ""
        raise LinkError(f"the vehicle answered none of our parameter reads: nothing we send reaches it{hint}")
    # The fence about to be installed caps RTL at FENCE_ALT_MAX (the band's top) - FENCE_MARGIN.
    rtl = rtl_altitude(params.get("RTL_ALT", 1500.0), scenario.z_max, params.get("FENCE_MARGIN", 2.0))
    if args.end == "rtl":
        check_rtl(scenario, ready.home, job.path_enu, rtl)
    returns = failsafe_returns(scenario, ready.home, job.path_enu,
                               {**params, "FENCE_ACTION": flight_fence_action(params.get("FENCE_ACTION"))}, rtl)
    rec["failsafe_returns"] = returns
    corners = cornering(args.speed, params.get("WPNAV_ACCEL"))
    rec["cornering"] = corners.to_dict(params.get("WPNAV_ACCEL"))
    if corners.chosen:
        _fly_at(job, corners.speed)
        say(corners.note)
    too_many = mission_size_refusal(len(job.items), len(job.photos))  # the generation's own mount item may add some
    if too_many:
        raise SafetyError(too_many)
    size = mission_size_warning(len(job.items))  # before consent and upload; the vehicle's own N comes at upload
    warnings = returns["warnings"] + ([corners.warning] if corners.warning else []) + ([size] if size else [])
    for w in warnings:
        say(f"WARNING: {w}")
    _link_gate(job, link, "before_consent")
    if not job.sitl:
        summary = flight_summary(rec["vehicle"], ready.home, dist, job.items, job.path_enu, args.end, job.speed,
                                 describe_fence(scenario, link), warnings)
        await confirm_async(summary, args.yes)
        rec["confirmed"] = "--yes" if args.yes else "typed yes"
    rec["fence"] = {}
    try:  # from here on, whatever happens, the fence parameters go back once the vehicle is disarmed
        with rec.phase("fence"):
            await install_fence(link, scenario, say=say, record=rec["fence"], probe_s=args.fence_probe_wait)
        with rec.phase("upload_verify"):
            try:
                rec["verify"] = await upload_verified(link, job.items, say=say)
            except UploadError as exc:
                rec["verify"] = {"verified": False, "error": str(exc)}
                raise
        say(f"mission uploaded and verified: {len(job.items)} items")
        rec["streams"] = await configure_streams(link, say=say)
        # SITL's ground truth, at the position rate (mission.vehicle.truth). Asked of every vehicle: a
        # simulator behind --connect has it too; a real autopilot refuses it and its truth stays empty.
        from ..vehicle.fly import POSITION_RATE_HZ
        from ..vehicle.truth import configure_truth

        rec["streams"]["truth"] = await configure_truth(link, POSITION_RATE_HZ)
        return await _flight(job, link)
    finally:
        if rec["fence"].get("previous"):
            rec["fence"]["restore"] = await restore_fence(link, rec["fence"], say=say)


async def _sitl_ground_temperature(job: Job, link: Link) -> None:
    """3.5's SITL: its barometer told the simulated air's temperature once booted (sitl.generations.
    ground_temperature_param: else its heights are 5.2 % high). Only the simulator this run started: never a vehicle."""
    from sitl.generations import ground_temperature_param

    sitl = job.sitl_proc
    want = ground_temperature_param(sitl.firmware_version, sitl.home[2]) if job.sitl and sitl is not None else None
    if want is not None:
        got = await link.set_param(*want)
        job.record["sitl"]["ground_temperature"] = {"param": want[0], "set": want[1], "vehicle_holds": got,
                                                    "why": "3.5's simulated barometer reads 30 C: heights 1.052 x the truth"}


def _fly_at(job: Job, speed: float) -> None:
    """The mission rebuilt at the speed the vehicle's WPNAV_ACCEL calls for (before consent and upload):
    its items, the run's mission.waypoints and mission.plan, and run.json say what is flown."""
    job.speed = speed
    job.items = build_mission(job.doc["waypoints"], speed, job.args.end, photos=job.photos, mount=job.mount,
                              scans=job.scans)
    job.record.data.update(mission_items=[i.to_dict() for i in job.items], speed_m_s=speed)
    if job.photos:
        job.record["inspection"].update(photo_seqs=photo_seqs(job.items), mount=job.mount)
    write_mission_files(job.run_dir, job.scenario, job.items)


async def _failsafe_params(link: Link) -> dict:
    """The parameters that decide the vehicle's own returns, and WPNAV_ACCEL (how wide it rounds corners);
    a missing one is left out (unknown). Read all at once (each read matches its own PARAM_VALUE by name and
    is resent on its own): a parameter the vehicle lacks, or a vehicle that hears nothing we send, costs one
    3 s wait, not one per parameter (before: 21 s to refuse a vehicle that hears nothing)."""
    async def read(name: str):
        try:
            return name, await link.get_param(name, timeout=3.0)
        except LinkError:
            return name, None

    names = ("RTL_ALT", "FENCE_MARGIN", "FENCE_ACTION", "BATT_FS_LOW_ACT", "FS_THR_ENABLE", "FS_GCS_ENABLE", "WPNAV_ACCEL")
    return {name: value for name, value in await asyncio.gather(*(read(n) for n in names)) if value is not None}


async def _flight(job: Job, link: Link):
    rec = job.record
    pts = job.path_enu
    # An inspection's holds (a photo's PHOTO_HOLD_S) come on top of the transit, twice over as the rest; the whole
    # path as at the slowest speed the mission sets (its scans': SCAN_SPEED_M_S).
    slowest = min([job.speed] + [i.param2 for i in job.items if i.command == DO_CHANGE_SPEED and i.param2 > 0])
    limit = flight_limit_s(path_length(pts), slowest, float(max(p[2] for p in pts))) + 2.0 * hold_s(job.items)
    from ..vehicle.truth import TruthPairing

    job.recorder = Recorder(job.run_dir / "flown.csv", job.scenario.frame, truth=TruthPairing())
    job.state = new_state(job.items)
    goal = job.doc["waypoints"][-1]
    t0 = time.monotonic()

    def progress():  # run.json on disk during the flight: a SIGKILL or a crash still leaves it
        # wall_s: from the mission start, as vehicle_s; arming and the start's handshake come on top.
        rec["flight"] = {**job.state.to_dict(), "samples": job.recorder.samples, "vehicle_s": job.recorder.duration,
                         "truth_samples": job.recorder.truth_samples,
                         "truth_without_degE7": job.recorder.truth.without_degE7,
                         "truth_reference_amsl": job.recorder.truth.reference_amsl,
                         "limit_vehicle_s": limit, "wall_s_with_arming": round(time.monotonic() - t0, 3),
                         "t0_boot_ms": job.recorder.t0_ms}  # flown.csv's t = 0 on the vehicle clock: aligns the .BIN
        rec["flown"] = "flown.csv" if job.recorder.samples else None
        rec["link_health"] = link.health.to_dict()
        rec.write()

    _link_gate(job, link, "before_arming")
    try:
        with rec.phase("flight"):
            await fly(link, job.items, job.recorder, limit, goal, job.state, say=say, progress=progress,
                      link_loss_wait=job.args.link_loss_wait)
        return EXIT_OK, "ok", None
    finally:
        job.recorder.close()
        progress()


def _link_gate(job: Job, link: Link, when: str) -> None:
    """The link judged as a ground station judges it (mission.vehicle.linkhealth.assess), before consent and
    again before arming: a warning on a poor link, a refusal without --yes on a worse one, and a refusal
    even with it where telemetry could not watch the flight."""
    from ..analysis.text import link_line
    from ..vehicle.linkhealth import assess

    health = link.health.to_dict()
    verdict, why = assess(link.health)
    checks = job.record.get("link_checks") or {}
    job.record["link_checks"] = {**checks, when: {"verdict": verdict, "why": why, **health}}
    if verdict == "ok":
        return
    line = link_line(health)
    if verdict == "never":
        raise SafetyError(f"the link is too poor to fly ({why}; {line}): plan-and-fly will not arm over it; "
                          "come closer to the vehicle or clear the line of sight")
    if verdict == "refuse" and not job.args.yes:
        raise SafetyError(f"the link is too poor to fly without --yes ({why}; {line}); come closer, or give --yes "
                          "to fly anyway")
    say(f"WARNING: a poor link ({why}): {line}")


# ---------------------------------------------------------------- after the flight

def _save_mavsdk_log(job: Job) -> None:
    from mstlbo.world.export import atomic_write

    lines = mavsdk_log_lines()
    if lines:
        atomic_write(job.run_dir / "mavsdk.log", "\n".join(lines) + "\n")


def _analyse(job: Job) -> bool:
    """The report (report.json/md/png) and the rerun recording, from one analysis; False if the flight
    failed a check."""
    from ..analysis.recording import write_recording
    from ..analysis.report import summary_lines
    from .analyze import analyze_and_report

    try:
        with job.record.phase("analysis"):
            analysis = analyze_and_report(job.run_dir, run_info=job.record.data)  # run.json comes at the end
    except (ScenarioError, ValueError, OSError, KeyError) as exc:
        say(f"analysis failed: {exc}")
        job.record["analysis_error"] = str(exc)
        return False
    report = analysis.report
    for line in summary_lines(report):
        say(f"analysis: {line}")
    job.record["analysis"] = {"passed": bool(report["passed"]), "failed_checks": report["failed_checks"]}
    try:
        with job.record.phase("recording"):
            write_recording(job.run_dir, analysis)
    except (ScenarioError, ValueError, OSError, KeyError) as exc:
        say(f"recording failed: {exc}")
        job.record["recording_error"] = str(exc)
    return bool(report["passed"])


def _summary(job: Job) -> None:
    rec, r = job.record, job.recorder
    if r is not None and r.samples:
        rate = (r.samples - 1) / r.duration if r.duration > 0 else 0.0
        flight = rec.get("flight", {})
        first, goal = rec["first_waypoint_seq"], rec["goal_seq"]
        # NAV_WAYPOINTs only (an inspection's photo holds among them): 4.7 says MISSION_ITEM_REACHED for a
        # CONDITION_YAW done too (the yard's flight: 344 "reached" of 249 waypoints), and no DO item is a waypoint
        navs = {i.seq for i in job.items if first <= i.seq <= goal and i.command == NAV_WAYPOINT}
        reached = sum(1 for s in flight.get("reached", []) if s in navs)
        say(f"flight: {r.duration:.1f} s vehicle time, {flight.get('wall_s') or 0:.1f} s wall, {r.samples} samples "
            f"({rate:.1f} Hz vehicle time); waypoints reached {reached}/{len(navs)}, "
            f"last mission item {flight.get('current')}/{job.items[-1].seq}")
    files = sorted(p.name for p in job.run_dir.iterdir() if p.is_file())
    say(f"run {rec['status']} in {rec['wall_s']:.1f} s wall; {job.run_dir}: {', '.join(files)}")
