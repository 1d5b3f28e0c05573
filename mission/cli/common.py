"""What every command shares: exit codes, the one-line usage error, planning from the arguments, and
the plan files a run directory starts with."""
from __future__ import annotations

import os
import re
import sys
import time
from pathlib import Path

from mstlbo.world.scenario import load_scenario

from ..items import Item, area_corners, to_wpl

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    """Bad input or a missing prerequisite: printed as one line, exit code 2."""


def check_gimbal_args(args) -> None:
    """--sitl-gimbal mavlink: only with --sitl (the flight checks it, and the command line before an inspection is
    planned, which --plan-only never flies)."""
    if getattr(args, "sitl_gimbal", None) == "mavlink" and not args.sitl:
        raise UsageError("--sitl-gimbal mavlink: only with --sitl (it is SITL's simulated gimbal)")


def die(message: str, code: int = EXIT_USAGE) -> int:
    print(f"plan-and-fly: {message}", file=sys.stderr)
    return code


_stdout_closed = False


def stdout_to_devnull() -> None:
    """After a closed pipe: what is still buffered for stdout, and anything printed later (Python's own
    flush at exit included), goes nowhere instead of failing again."""
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def say(text: str) -> None:
    """A line of a flight's or a campaign's output. Where nothing reads stdout any more (`| head`), the
    line is dropped, not raised: a flight goes on, watched to the end and recorded, whoever stopped
    reading about it (said once on stderr). A plan-only run, which has nothing left to do at its one
    print, ends on the closed pipe instead (mission.cli.main)."""
    global _stdout_closed
    if _stdout_closed:
        return
    try:
        print(text, flush=True)
    except BrokenPipeError:
        _stdout_closed = True
        stdout_to_devnull()
        try:
            print("plan-and-fly: standard output was closed; carrying on: the files written to the run's directory hold "
                  "what would have been printed", file=sys.stderr, flush=True)
        except OSError:
            pass


def default_run_dir(name: str) -> Path:
    return Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{name}"


# The planning door's options (mstlbo.planning.plan.PlanOptions) as this command line names them.
PLAN_FLAGS = {"algorithm": "--algorithm", "seed": "--seed", "max_fes": "--max-fes", "collision": "--collision",
              "allowance": "--flight-allowance", "restarts": "--restarts", "workers": "--workers", "waypoints": "--waypoints"}


def plan_options(args):
    """The planning door's options from the arguments (--workers 0: one run per core this process may use)."""
    from mstlbo.planning.plan import PlanOptions

    return PlanOptions(algorithm=args.algorithm, seed=args.seed, max_fes=args.max_fes, collision=args.collision,
                       allowance=args.flight_allowance, restarts=args.restarts,
                       routes=False if getattr(args, "no_routes", False) else None, workers=plan_workers(args),
                       waypoints=getattr(args, "waypoints", None), progress=not args.no_progress)


def plan_from_args(args, loaded=None):
    """Load the scenario and plan it as the command line says, in one call to the planning door
    (mstlbo.planning.plan.plan_scenario): its Plan (the scenario with its waypoints resolved, the plan
    document, the optimiser's result, the reference Optimum, for write_plan_files). ``loaded``: --scenario's
    file already loaded (plan_only hands it to plan.png's process first), with its waypoints still to
    resolve. An option the door refuses is a UsageError naming the flag."""
    from mstlbo.planning.plan import PlanOptionError, plan_scenario

    if loaded is None:
        loaded = load_scenario(args.scenario)
    try:
        return plan_scenario(loaded, plan_options(args))
    except PlanOptionError as exc:
        # the other options it names, as flags ("--restarts must be between 1 and --max-fes, got 0")
        why = re.sub(r"\b(%s)\b" % "|".join(PLAN_FLAGS), lambda m: PLAN_FLAGS[m.group(1)], exc.why)
        flag = PLAN_FLAGS.get(exc.option, exc.option)
        # "--waypoints: expected a number ..." names the value it read; "--max-fes must be >= 1, got 0" a bound
        raise UsageError(f"{flag}: {why}" if exc.option == "waypoints" else f"{flag} {why}") from None


def plan_workers(args) -> int:
    """--workers: the runs planned at once (0, the default: one per core this process may use)."""
    from mstlbo.study.batch import default_jobs

    workers = getattr(args, "workers", 1)
    if workers < 0:
        raise UsageError(f"--workers must be >= 0, got {workers}")
    return workers or default_jobs()


def run_dir_for(args, name: str) -> Path:
    """--out, or runs/TIMESTAMP-NAME; refused up front if it cannot be a directory."""
    out = Path(args.out) if args.out else default_run_dir(name)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} exists and is not a directory")
    return out


def write_plan_files(out: Path, doc, scenario, items: list[Item], result=None, reference=None, figure=None,
                     figure_source: Path | None = None) -> list[Path]:
    """plan.json and plan.png (mstlbo); mission.waypoints and mission.plan (QGroundControl) written
    from the items that are uploaded; plan.geojson and plan.kml (the flown track is added to both
    after a flight, by the analysis). ``reference``: the Plan's reference Optimum (else computed again).
    ``figure``: a figure_process.FigureProcess to draw plan.png while the rest is written (and whose
    geo parts, computed ahead from the scenario, go into the geo files where they are this scenario's);
    ``figure_source``: the plan's own plan.png, copied instead (plan_figure_of)."""
    from mstlbo.world.geofiles import write_geo_files
    from mstlbo.planning.plan import write_outputs

    try:
        files = write_outputs(out, doc, scenario, result, reference, draw=figure and figure.draw, figure_source=figure_source)
        missions = write_mission_files(out, scenario, items)
        geo = write_geo_files(out, scenario, doc["waypoints"], parts=None if figure is None else figure.geo_parts())
        if figure is not None:
            figure.finish()
        return [*files, *missions, *geo]
    except OSError as exc:
        raise UsageError(f"--out: cannot write {exc.filename or out}: {exc.strerror or exc}") from None


def plan_figure_of(plan_path) -> Path | None:
    """The plan.png that plan-and-fly wrote beside a plan.json, where it is at least as new as the plan.json (so
    drawn from it, not from an earlier version); else None."""
    plan_path = Path(plan_path)
    png = plan_path.with_name("plan.png")
    try:
        return png if plan_path.name == "plan.json" and png.stat().st_mtime >= plan_path.stat().st_mtime else None
    except OSError:
        return None


def write_mission_files(out: Path, scenario, items: list[Item]) -> list[Path]:
    """mission.waypoints (Mission Planner) and mission.plan (QGroundControl), from the items uploaded."""
    from mstlbo.world.export import atomic_write, write_plan

    from ..qgc import to_qgc_plan

    atomic_write(out / "mission.waypoints", to_wpl(items))
    write_plan(out / "mission.plan", to_qgc_plan(items, area_corners(scenario)))
    return [out / "mission.waypoints", out / "mission.plan"]


# Where a QGroundControl plan's home and last waypoint may lie from the scenario's start and goal (m).
QGC_PLAN_END_TOLERANCE_M = 1.0


def load_qgc_job(args):
    """A QGroundControl .plan checked against the scenario (--scenario, default the built-in):
    (a plan document as plan.json has it, the scenario, the (M, 3) ENU path). Its speed and end
    action replace --speed and --end, so that what flies is the plan's mission."""
    import numpy as np

    from mstlbo.world.export import PLAN_FORMAT
    from mstlbo.cost.problem import check_path
    from mstlbo.world.scenario import ScenarioError

    from ..qgc import load_qgc_plan, waypoints_from_items

    items = load_qgc_plan(args.plan)
    wps, end, speed = waypoints_from_items(items, str(args.plan))
    scenario = load_scenario(args.scenario)
    pts = np.array([[w["lat"], w["lon"], w["alt"]] for w in wps])
    path = np.column_stack(scenario.frame.to_enu(pts[:, 0], pts[:, 1], pts[:, 2]))
    for label, p, want, name in (("mission.plannedHomePosition", path[0], scenario.start, "start"),
                                 ("the last waypoint", path[-1], scenario.goal, "goal")):
        d = float(np.hypot(*(p[:2] - want[:2])))
        if d > QGC_PLAN_END_TOLERANCE_M:
            raise ScenarioError(str(args.plan), label, f"is {d:.1f} m from the scenario's {name} "
                                f"({scenario.source}); it must be within {QGC_PLAN_END_TOLERANCE_M:g} m")
    args.end = end
    if speed is not None:
        args.speed = speed
    feas = check_path(scenario, path)
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    doc = {"format": PLAN_FORMAT, "scenario": scenario.to_dict(), "algorithm": "QGroundControl", "source": str(args.plan),
           "seed": None, "max_fes": None, "fes_used": 0, "iterations": 0, "wall_time_s": 0.0, "collision_model": None,
           "weights": None, "cost": {"total": None, "length": length}, "feasible": feas.feasible,
           "min_clearance_m": feas.min_clearance if np.isfinite(feas.min_clearance) else None, "optimum": None,
           "gap_percent": None, "waypoints": wps, "path_enu": path.round(6).tolist(), "history": [],
           "flight_allowance_m": 0.0}
    return doc, scenario, path
