"""``plan-and-fly --plan-only --inspect FILE``: a structure scan planned round every obstacle (mstlbo.inspection),
written as plan.json (with its ``inspection`` object), plan.png, mission.waypoints, mission.plan, plan.geojson
and plan.kml; with --sitl, --udp or --connect the plan is then flown (mission.cli.flight: the photos' camera and
gimbal items, mission.items.PHOTO_ITEMS; SITL's gimbal and camera, sitl/gimbal.py)."""
from __future__ import annotations

import math
from pathlib import Path

from .common import EXIT_FAILED, EXIT_OK, UsageError, plan_options, run_dir_for, write_mission_files

FLAGS = ("inspect", "camera", "gsd", "standoff", "overlap", "roof", "gimbal_up")


def add_options(group) -> None:
    from mstlbo.inspection.camera import PRESETS

    group.add_argument("--inspect", metavar="FILE", action="append",
                       help="inspect every structure in FILE (GeoJSON, KML or OSM, read as the obstacle files are: buildings, "
                            "masts, trees), which join the scenario's obstacles; repeat for more files "
                            "(a scenario's own 'inspect' section names targets too)")
    group.add_argument("--camera", metavar="NAME|SW,SH,F,IW,IH",
                       help=f"the inspection camera: a preset ({', '.join(PRESETS)}) or sensor width, height and focal length "
                            "in mm, image width and height in px (default: the scenario's, else gopro-hero4)")
    group.add_argument("--gsd", type=float, metavar="CM", help="the ground sample distance asked, cm per pixel (default: 1.0)")
    group.add_argument("--standoff", type=float, metavar="M", help="the distance from the faces instead of --gsd, m")
    group.add_argument("--overlap", metavar="FRONT,SIDE", help="front (along a layer) and side (between layers) overlap, "
                                                                "percent (default: 70,60)")
    group.add_argument("--roof", action="store_true", help="photograph the targets' roofs too, looking down")
    from mstlbo.inspection.camera import GIMBAL_UP_MAX_DEG

    group.add_argument("--gimbal-up", type=float, metavar="DEG",
                       help=f"the most the gimbal may pitch a photo up, whole degrees 0-{GIMBAL_UP_MAX_DEG:g} (default: "
                            f"{GIMBAL_UP_MAX_DEG:g}, the SITL servo gimbal's; 0 with --sitl-gimbal mavlink: the Solo's "
                            "gimbal stops at level)")
    from sitl.gimbal import GIMBALS

    group.add_argument("--sitl-gimbal", choices=GIMBALS, default=None,
                       help="with --sitl, the simulated gimbal an inspection's camera is pointed with: 'servo', ArduPilot's "
                            "servo gimbal (default), or 'mavlink', the Solo's own MAVLink gimbal simulation (SITL's --gimbal, "
                            "AP_Mount's SoloGimbal; its angles judged from the log's GMB1), wired through a relay on TCP "
                            "5762, where it connects whatever the instance: one such flight per machine at a time, "
                            "5762 and instance 0 claimed for it")


def asked(args) -> bool:
    """Whether this command plans an inspection: an inspection flag, or a scenario file with an 'inspect' section."""
    if any(getattr(args, f, None) not in (None, False) for f in FLAGS):
        return True
    if getattr(args, "scenario", None) is None:  # the built-in scenario names nothing to inspect
        return False
    from mstlbo.inspection.targets import scenario_section

    return scenario_section(args.scenario) is not None


def section_from_args(args) -> dict:
    """The scenario's 'inspect' section with the flags given written over it (each flag checked here, so that a
    refusal names the flag)."""
    from mstlbo.inspection.camera import camera_from
    from mstlbo.inspection.targets import scenario_section
    from mstlbo.world.scenario import ScenarioError

    section = dict(scenario_section(args.scenario) or {})
    if args.camera is not None:
        try:
            camera = camera_from(args.camera, "--camera", "--camera")
        except ScenarioError as exc:
            raise UsageError(f"--camera: {exc.why}") from None
        section["camera"] = camera.to_dict()
    if args.gsd is not None and args.standoff is not None:
        raise UsageError("--gsd and --standoff together: give one of the two")
    for flag, key, value in (("--gsd", "gsd_cm", args.gsd), ("--standoff", "standoff_m", args.standoff)):
        if value is not None:
            if not (math.isfinite(value) and value > 0):
                raise UsageError(f"{flag} must be > 0, got {value:g}")
            section.pop("gsd_cm", None)
            section.pop("standoff_m", None)
            section[key] = value
    if args.overlap is not None:
        parts = args.overlap.split(",")
        try:
            front, side = (float(p) for p in parts)
        except ValueError:
            raise UsageError(f"--overlap: expected FRONT,SIDE in percent (e.g. 70,60), got {args.overlap!r}") from None
        for name, v in (("front", front), ("side", side)):
            if not (math.isfinite(v) and 0 <= v < 100):
                raise UsageError(f"--overlap: the {name} overlap must be in [0, 100) percent, got {v:g}")
        section["overlap"] = {"front": front, "side": side}
    if args.roof:
        section["roof"] = True
    if args.gimbal_up is not None:
        from mstlbo.inspection.camera import GIMBAL_UP_MAX_DEG

        if not (math.isfinite(args.gimbal_up) and 0 <= args.gimbal_up <= GIMBAL_UP_MAX_DEG and args.gimbal_up.is_integer()):
            raise UsageError(f"--gimbal-up: a whole number of degrees in [0, {GIMBAL_UP_MAX_DEG:g}], got {args.gimbal_up:g}")
        section["gimbal_up_deg"] = args.gimbal_up
    if getattr(args, "sitl_gimbal", None) == "mavlink":
        # ArduPilot's SoloGimbal::update_target holds the Solo gimbal's pitch in [-90, 0] (every generation read)
        up = section.get("gimbal_up_deg")
        if up is None:
            section["gimbal_up_deg"] = 0.0
        elif isinstance(up, (int, float)) and not isinstance(up, bool) and up > 0:
            where = "--gimbal-up" if args.gimbal_up is not None else f"{args.scenario}: inspect.gimbal_up_deg"
            raise UsageError(f"{where}: {up:g} with --sitl-gimbal mavlink: the Solo's gimbal stops at level "
                             "(ArduPilot holds its pitch in [-90, 0]); give 0")
    return section


def inspect_only(args) -> int:
    """Plan the inspection and write its files; print what it made. Every input is checked before anything is
    written (a refusal is one line, exit 2)."""
    from mission.items import MISSION_ITEMS_WARN, build_mission, mission_size_refusal, mission_size_warning, scan_ranges
    from mstlbo.inspection.files import add_photos_to_geo_files, inspection_figure, summary_lines
    from mstlbo.inspection.targets import inspection_for
    from mstlbo.inspection.tour import ItemBudget, plan_inspection
    from mstlbo.planning.plan import PlanOptionError
    from mstlbo.world.export import write_plan
    from mstlbo.world.geofiles import write_geo_files
    from mstlbo.world.scenario import ScenarioError, load_scenario

    from .common import PLAN_FLAGS

    section = section_from_args(args)
    base = None if args.scenario is None else Path(args.scenario).parent
    loaded = load_scenario(args.scenario)
    scenario, inspection = inspection_for(loaded, section, loaded.source, base_dir=base, files=args.inspect or ())
    options = plan_options(args)

    def mission_items(doc) -> int:  # the mission as --plan-only writes it (and warns of) from this plan
        return len(build_mission(doc["waypoints"], args.speed, args.end, photos=doc["inspection"]["photos"],
                                 scans=scan_ranges(doc["inspection"])))

    try:
        # the fill of what the layers leave unseen kept within what a 16 KB 4.x board keeps (its best photos first)
        planned = plan_inspection(scenario, inspection, options, items=ItemBudget(MISSION_ITEMS_WARN, mission_items))
    except PlanOptionError as exc:
        raise UsageError(f"{PLAN_FLAGS.get(exc.option, exc.option)}: {exc.why}") from None
    except ScenarioError as exc:
        if exc.field == "inspect.gsd_cm" and (args.gsd is not None or args.standoff is not None):
            raise UsageError(f"{'--gsd' if args.gsd is not None else '--standoff'}: {exc.why}") from None
        raise
    doc = planned.document
    out = run_dir_for(args, scenario.name)
    items = build_mission(doc["waypoints"], args.speed, args.end, photos=doc["inspection"]["photos"],
                          scans=scan_ranges(doc["inspection"]))
    too_many = mission_size_refusal(len(items), len(doc["inspection"]["photos"]))
    if too_many and not args.plan_only:  # to be flown: refused before anything is written
        raise UsageError(f"inspection: {too_many}")
    size_warning = mission_size_warning(len(items)) if args.plan_only else None  # a flight warns before its upload
    try:
        out.mkdir(parents=True, exist_ok=True)
        write_plan(out / "plan.json", doc)
        inspection_figure(out / "plan.png", scenario, doc)
        files = [out / "plan.json", out / "plan.png", *write_mission_files(out, scenario, items),
                 *write_geo_files(out, scenario, doc["waypoints"])]
        add_photos_to_geo_files(out, doc)
    except OSError as exc:
        raise UsageError(f"--out: cannot write {exc.filename or out}: {exc.strerror or exc}") from None
    for line in summary_lines(doc):
        print(line)
    clearance = doc["min_clearance_m"]
    print(f"{args.algorithm} seed {args.seed}: length {doc['cost']['length']:.2f} m, "
          f"{'feasible' if doc['feasible'] else 'NOT FEASIBLE'}"
          + ("" if clearance is None else f" (least clearance {clearance:.2f} m beyond the safety margin)")
          + f", {sum(1 for leg in doc['inspection']['legs'] if leg['kind'] == 'transit')} transits planned, "
          f"{doc['fes_used']} evaluations, {doc['wall_time_s']:.2f} s")
    for note in planned.notes:
        print(f"note: {note}")
    for problem in doc["inspection"]["problems"]:
        print(f"problem: {problem}")
    if too_many:
        print(f"note: {too_many}: flying it would be refused")
    elif size_warning:
        print(f"WARNING: {size_warning}")
    print("wrote " + ", ".join(str(f) for f in files))
    args.inspection_plan = out / "plan.json"  # what a flight of it flies (mission.cli.flight.fly_command)
    return EXIT_OK if doc["feasible"] else EXIT_FAILED
