"""The ``plan-and-fly`` command line.

    plan-and-fly --plan-only [--scenario FILE] [--algorithm A] [--seed N] [--max-fes N] [--out DIR]
    plan-and-fly --sitl [--scenario FILE] [--speedup N] [--out DIR]
    plan-and-fly --udp solo|HOST:PORT | --connect URL [--plan FILE] [--yes]
    plan-and-fly verify [--plan FILE | --scenario FILE] --runs N [--jobs J] [--seed S] [disturbances] [--out DIR]
    plan-and-fly analyze RUN_DIR
    plan-and-fly analyze --plan plan.json --log FLIGHT.BIN|FLIGHT.tlog [--out DIR]
    plan-and-fly view RUN_DIR
    plan-and-fly fetch-log RUN_DIR [--connect URL | --udp solo|HOST:PORT]
    plan-and-fly sitl install|find
    plan-and-fly scenario import FILE... --start LAT,LON --goal LAT,LON [--area ...] [--out scenario.json]

Exit codes: 0 done, 1 the job failed (a flight aborted, a check failed), 2 bad input or a missing
prerequisite (one line on stderr, no traceback), 130 interrupted.
"""
from __future__ import annotations

import argparse
import contextlib
import gc
import os
import signal
import sys
import threading

from mstlbo.optimise.algorithms import ALGORITHMS
from mstlbo.optimise.budget import DEFAULT_MAX_FES
from mstlbo.planning.plan import DEFAULT_FLIGHT_ALLOWANCE, DEFAULT_POLISH, DEFAULT_RESTARTS
from mstlbo.cost.problem import COLLISION_MODELS
from mstlbo.world.scenario import ScenarioError, load_scenario

from ..items import DEFAULT_END, DEFAULT_SPEED_M_S, END_ACTIONS, build_mission
from .common import (EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, UsageError, check_gimbal_args, die, plan_from_args, run_dir_for,
                     stdout_to_devnull, write_plan_files)

# The subcommands, each with the one line `plan-and-fly --help` gives it (each has its own --help).
SUBCOMMANDS = {
    "verify": "fly one plan N times in SITL under seeded disturbances and judge the campaign",
    "analyze": "judge a flown run against its plan, or a vehicle's own log (--plan plan.json --log FILE)",
    "view": "open the rerun viewer on a run's recording (recording.rrd)",
    "fetch-log": "download the vehicle's DataFlash log of a run into its directory (resumes), then analyse it again",
    "scenario": "scenario import FILE...: write a scenario from GeoJSON, KML or OpenStreetMap obstacle files",
    "sitl": "sitl find|install: say which ArduCopter SITL binary --sitl uses, or install one",
}


def _epilog() -> str:
    width = max(map(len, SUBCOMMANDS))
    lines = [f"  {name:<{width}}  {text}" for name, text in SUBCOMMANDS.items()]
    return ("subcommands (plan-and-fly SUBCOMMAND --help for each):\n" + "\n".join(lines) +
            "\n\nexit codes: 0 done; 1 the job failed (no feasible plan, a refused or failed flight, a failed check);\n"
            "2 bad input or a missing prerequisite (one line on stderr); 130 interrupted")


def main_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="plan-and-fly", usage="plan-and-fly (--plan-only | --sitl | --udp solo|HOST:PORT | --connect URL) "
                                "[options]\n       plan-and-fly SUBCOMMAND ...",
                                description="Plan a multicopter path with MS-TLBO and fly it over MAVLink: plan only, or plan "
                                "and fly in ArduCopter SITL, on a 3DR Solo or on any ArduPilot vehicle.",
                                epilog=_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--plan-only", action="store_true", help="plan and write plan.json, mission.waypoints, plan.png; fly nothing")
    mode.add_argument("--sitl", action="store_true", help="fly in a local ArduCopter SITL started at the scenario's start")
    mode.add_argument("--udp", metavar="solo|HOST:PORT", help="fly a real vehicle over UDP: listen on PORT here for the vehicle at HOST ('solo': the 3DR Solo, "
                                                                 "whose controller 10.1.1.1 sends to port 14550)")
    mode.add_argument("--connect", metavar="URL", help="fly the vehicle at a MAVSDK connection URL (e.g. tcpout://127.0.0.1:5760)")
    p.add_argument("--scenario", metavar="FILE", help="scenario JSON (default: the built-in paper scenario)")
    p.add_argument("--plan", metavar="FILE", help="fly an existing plan.json instead of planning again, or a QGroundControl "
                   ".plan (checked against --scenario, default the built-in one; its speed and end action are flown)")
    p.add_argument("--algorithm", choices=list(ALGORITHMS), default="mstlbo", help="optimiser (default: mstlbo)")
    p.add_argument("--seed", type=int, default=1, help="random seed (default: 1)")
    p.add_argument("--max-fes", type=int, default=DEFAULT_MAX_FES, help=f"evaluation budget (default: {DEFAULT_MAX_FES})")
    p.add_argument("--collision", choices=COLLISION_MODELS, default="segment", help="collision model for the cost (default: segment)")
    p.add_argument("--flight-allowance", type=float, default=DEFAULT_FLIGHT_ALLOWANCE, metavar="M",
                   help="plan with every safe range grown by M metres, so that corner rounding and tracking error "
                        f"stay outside the scenario's safety margin (default: {DEFAULT_FLIGHT_ALLOWANCE})")
    p.add_argument("--restarts", type=int, default=DEFAULT_RESTARTS, metavar="R",
                   help=f"spend {100 - 100 * DEFAULT_POLISH:.0f}%% of the budget on R short independent runs, then polish the best "
                        f"with the rest (default: {DEFAULT_RESTARTS}; 1 = the paper's single run, no polish)")
    p.add_argument("--no-routes", action="store_true",
                   help="with --restarts > 1, start every run from random paths only (default: half of them start "
                        "from a route of a roadmap round the obstacles; docs: Planning, 'The default plan')")
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="plan N of the runs at once, in forked processes (the same plan as one after another; default 0: "
                        "one per core this process may use; 1: all here)")
    p.add_argument("--waypoints", metavar="N|auto",
                   help="interior waypoints to plan with instead of the scenario's: N (1-100), or 'auto': one per turn "
                        "of the shortest way round every obstacle (for maps; written to plan.json's scenario)")
    p.add_argument("--out", metavar="DIR", help="output/run directory (default: runs/TIMESTAMP-SCENARIO)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    fly = p.add_argument_group("flight")
    fly.add_argument("--speedup", type=float, default=5.0, help="SITL speed-up factor (default: 5)")
    fly.add_argument("--instance", type=int, default=0, help="SITL instance I: MAVLink on TCP 5760+10*I (default: 0)")
    fly.add_argument("--sitl-binary", metavar="PATH", help="ArduCopter SITL binary (else $ARDUCOPTER_SITL, PATH, the cache)")
    fly.add_argument("--speed", type=float, default=None,
                     help=f"horizontal speed in m/s (default: {DEFAULT_SPEED_M_S:g}, lowered to 5*sqrt(WPNAV_ACCEL/250) where the "
                     "vehicle's WPNAV_ACCEL is below 250 cm/s/s, so that it rounds corners no wider: 3.1 m/s at 100)")
    fly.add_argument("--end", choices=END_ACTIONS, default=DEFAULT_END, help=f"end action at the goal (default: {DEFAULT_END})")
    fly.add_argument("--yes", action="store_true", help="skip the confirmation before arming a real vehicle")
    fly.add_argument("--max-home-distance", type=float, default=10.0,
                     help="refuse to fly if the vehicle's home is farther than this from the scenario's start, m (default: 10)")
    fly.add_argument("--no-viewer", action="store_true", help="never open the rerun viewer (and no --live stream)")
    from .live import add_options as live_options

    live_options(fly)
    from .fetchlog import add_options as log_options

    log_options(fly)
    fly.add_argument("--mavlink", choices=("auto", "1", "2"), default="auto",
                     help="MAVLink version: 1 (pymavlink; a 3DR Solo's link), 2 (MAVSDK), or auto: over UDP from the framing "
                          "of the vehicle's heartbeats, otherwise 2 (default: auto)")
    fly.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                     help="wait this long for the first heartbeat of an autopilot at the connection before giving up "
                          "(default: 30)")
    fly.add_argument("--link-loss-wait", type=float, default=120.0, metavar="S",
                     help="while the vehicle may be flying, keep listening this long after its telemetry stops before "
                          "leaving it unwatched (default: 120)")
    fly.add_argument("--fence-probe-wait", type=float, default=5.0, metavar="S",
                     help="over MAVLink 1 (or before 4.0), wait this long for FENCE_TOTAL, which tells whether the vehicle "
                          "takes a FENCE_POINT polygon; a firmware without FENCE_POINT (ArduCopter 4.5 on) never answers, "
                          "and the fence is then the altitude and a circle (default: 5)")
    from .disturb import add_options

    add_options(p.add_argument_group("SITL vehicle and disturbances"))
    from .inspection import add_options as inspect_options

    inspect_options(p.add_argument_group("inspection (a structure scan: planned, and flown with --sitl, --udp or --connect)"))
    return p


# From this many obstacles plan_only has plan.png's process compute the geo files' scenario part (a map's
# takes 0.5-0.7 s, and that process waits idle while the map is planned). Below, it would lengthen what
# finishes last: on the built-in scenario that process's matplotlib and drawing outlast the plan, and
# the parts (0.01 s here, with 0.1 s of imports there) made the command 0.1 s slower (docs/benchmarks.md).
GEO_PARTS_FROM = 60


def plan_only(args) -> int:
    from mstlbo.search.optimum import optimum_label

    from .figure_process import FigureProcess

    with FigureProcess.start() as figure:  # plan.png's process imports matplotlib while this one plans
        loaded = load_scenario(args.scenario)
        if loaded.n_obstacles >= GEO_PARTS_FROM:
            figure.prepare(loaded)  # and computes the geo files' scenario part while --waypoints auto is resolved here
        planned = plan_from_args(args, loaded)
        scenario, doc, result, reference = planned.scenario, planned.document, planned.result, planned.reference
        out = run_dir_for(args, scenario.name)
        files = write_plan_files(out, doc, scenario, build_mission(doc["waypoints"], args.speed, args.end), result, reference,
                                 figure)
    gap = doc["gap_percent"]
    if doc["optimum"] is None:
        gap_txt = "no collision-free path exists here: the reference optimum finds none"
    elif gap is None:
        gap_txt = f"the optimum is {doc['optimum']['length']:.2f} m"
    else:
        gap_txt = f"{gap:+.2f}% vs the {optimum_label(doc['optimum']['exact'])} {doc['optimum']['length']:.2f} m"
        upper = doc["optimum"].get("upper_bound")
        if not doc["optimum"]["exact"] and upper is not None:
            gap_txt += f", {doc['gap_upper_percent']:+.2f}% vs a feasible 3D path of {upper:.2f} m"
    fes = f"{doc['fes_used']} evaluations"
    why, known = ("runs from random paths that found no collision-free path in half their share stopped there", [])
    if doc.get("known_path"):  # a map's corridor (mstlbo.search.corridor): the best feasible path known, and MS-TLBO's part
        from mstlbo.search.corridor import summary

        why, known = summary(doc)
    if doc["fes_used"] < doc["max_fes"]:  # (mstlbo.optimise.restarts.GIVE_UP_SHARE, mstlbo.search.corridor)
        fes = f"{doc['fes_used']} of {doc['max_fes']} evaluations ({why})"
    print(f"{args.algorithm} seed {args.seed}: cost {doc['cost']['total']:.3f}, length {doc['cost']['length']:.2f} m ({gap_txt}), "
          f"{'feasible' if doc['feasible'] else 'NOT FEASIBLE'}, {fes}, {result.wall_time:.2f} s")
    for line in known:
        print(line)
    if doc["least_cost_collides"]:
        print("the least cost found cut through a safe range (overlapping safe ranges make that cheaper than "
              "the detour): this plan is the best collision-free path evaluated")
    print("wrote " + ", ".join(str(f) for f in files))
    return EXIT_OK if doc["feasible"] else EXIT_FAILED


def run_main(argv) -> int:
    args = main_parser().parse_args(argv)
    args.argv = list(argv)  # run.json records the command line as given
    if args.plan and args.scenario and not str(args.plan).lower().endswith(".plan"):
        raise UsageError("--plan and --scenario together: a plan.json carries its own scenario, which would be flown")
    from .inspection import asked, inspect_only

    check_gimbal_args(args)  # here too: --plan-only never reaches the flight's own check
    if asked(args):  # a structure scan (mstlbo.inspection): planned, then flown unless --plan-only
        if args.plan:
            raise UsageError("--plan with an inspection's flags (--inspect, --camera, --gsd, ... or the scenario's 'inspect' "
                             "section): a plan.json of an inspection is flown with --plan alone")
        if args.plan_only:
            return inspect_only(args)
        from .flight import fly_command

        return fly_command(args, plan_first=inspect_only)
    if args.plan_only:
        if args.plan:
            raise UsageError("--plan and --plan-only together: there is nothing to do")
        return plan_only(args)
    from .flight import fly_command  # the MAVLink layer loads only when flying

    return fly_command(args)


def subcommand(argv) -> int:
    name, rest = argv[0], argv[1:]
    if name == "analyze":
        from .analyze import analyze_command

        return analyze_command(rest)
    if name == "view":
        from .view import view_command

        return view_command(rest)
    if name == "verify":
        from .verify import verify_command

        return verify_command(rest, main_parser)  # passed in: verify must not import main (a circle)
    if name == "fetch-log":
        from .fetchlog import fetch_log_command

        return fetch_log_command(rest)
    if name == "scenario":
        from .scenario import scenario_command

        return scenario_command(rest)
    from sitl.install import sitl_command

    return sitl_command(rest)


@contextlib.contextmanager
def batch_collector(active: bool):
    """For `plan-and-fly --plan-only` run as a command: a batch job of about a second that makes no
    garbage cycles worth collecting (numpy arrays, freed by reference counting), while the cyclic
    collector would scan matplotlib's and numba's hundreds of thousands of objects again and again,
    and once more at shutdown: 0.3-0.5 s of CPU time (docs/profile.md). So the collector is paused for
    the command and everything is frozen at its end (gc.freeze: the shutdown collection skips it).
    Not for flights (long asyncio runs make cycles) and not when main() is called from Python."""
    if not active:
        yield
        return
    collecting = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        if collecting:
            gc.enable()


def _exit_past_a_live_stream(code: int) -> None:
    """Where a --live stream's thread is still inside rerun (mission.analysis.live.left_running), exit now
    with the run's code: finalizing the interpreter would kill that thread there and abort the process
    (exit -6 after "run ok"). Everything the run writes is written by now; stderr is flushed here."""
    live = sys.modules.get("mission.analysis.live")
    if live is not None and live.left_running():
        sys.stderr.flush()
        os._exit(code)


def main(argv=None) -> int:
    command_line = argv is None
    argv = sys.argv[1:] if argv is None else list(argv)
    previous = signal.getsignal(signal.SIGINT)
    try:
        return _main(argv, command_line)
    finally:
        # A flight leaves Ctrl-C quiet for the rest of its run (mission.cli.flight._after_the_flight);
        # called in-process (tests, scripts), the caller gets its own handler back.
        if threading.current_thread() is threading.main_thread():
            # From the command line, the run is over and said: a Ctrl-C while the interpreter shuts down
            # would otherwise kill it by SIGINT (Python puts the default action back as it finalizes).
            signal.signal(signal.SIGINT, signal.SIG_IGN if command_line else previous)


def _main(argv: list, command_line: bool) -> int:
    try:
        if argv and argv[0] in SUBCOMMANDS:
            code = subcommand(argv)
        else:
            with batch_collector(command_line and "--plan-only" in argv):
                code = run_main(argv)
        sys.stdout.flush()  # here, where a closed pipe is caught, not at interpreter exit
        if command_line:
            _exit_past_a_live_stream(code)
        return code
    except (ScenarioError, UsageError) as exc:
        return die(str(exc))
    except KeyboardInterrupt:
        return die("interrupted", EXIT_INTERRUPTED)
    except BrokenPipeError:
        # Whatever read the output stopped reading (`| head`): say nothing more, and keep Python from
        # reporting the same closed pipe again when it flushes stdout on the way out.
        stdout_to_devnull()
        return EXIT_FAILED

