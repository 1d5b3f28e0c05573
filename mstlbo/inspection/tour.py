"""The whole inspection flight: from the start to each structure's scan in the best order, between them, and to the
goal, as one path with its photos.

Transits are planned through the planning door (mstlbo.planning.plan.plan_scenario: MS-TLBO as for any plan, the
same options), each on the scenario flown from where the last part ended to where the next begins. A scan's legs
(photo to photo, corner points, climbs) are straight; each is checked against every safe range (the margin plus
the flight allowance) with the project's clearance check (mstlbo.cost.problem.clearance_check), and one that cuts
into a safe range is planned round through the same door; where that finds no collision-free way, the point it
led to is dropped, and a dropped photo is said. The whole path is judged at the end with check_path, as a plan is.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..cost.problem import check_path, clearance_check
from ..planning.plan import PlanOptions, plan_scenario, with_allowance
from ..world.errors import ScenarioError
from ..world.export import PLAN_FORMAT, path_to_geodetic
from ..world.scenario import Scenario
from .order import best_order, between, distance_matrix, tour_length
from .scan import asked_faces, check_standoff, horizontally_clear, scan_target, with_band_inset, with_fills
from .targets import Inspection


@dataclass(frozen=True)
class InspectionPlan:
    """scenario: as planned (the targets from files among its obstacles); document: plan.json's, with its
    ``inspection`` object; path: (M, 3) ENU; notes: what was left out or assumed, one line each."""

    scenario: Scenario
    document: dict
    path: np.ndarray
    notes: tuple[str, ...]


def _length(points) -> float:
    p = np.asarray(points, float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def _detour(plan_between, planning: Scenario, points: list, first: int, p: np.ndarray) -> list | None:
    """The points to fly between ``points[-1]`` and ``p`` where the straight leg cuts into a safe range: a path
    planned round through the planning door; where none can start there (a point over a lower tree's safe range, seen
    from above inside it: a plan's start must be clear), back along the scan's own flown points (each leg already
    clear) to the last one clear seen from above, and round from there. None: no way (the point is dropped; every
    later point is tried from the same place, so without the retrace one stuck point dropped all that followed)."""
    def round_from(a):
        try:
            planned = plan_between(a, p)
        except ScenarioError:  # an end inside a safe range seen from above: no plan starts or ends there
            return None
        return np.asarray(planned.result.path, float)[1:-1] if planned.document["feasible"] else None

    way = round_from(points[-1])
    if way is not None:
        return list(way)
    for k in range(len(points) - 2, first - 1, -1):
        if horizontally_clear(planning, points[k]):
            way = round_from(points[k])
            return None if way is None else [*points[k:-1][::-1], *way]
    return None


@dataclass(frozen=True)
class ItemBudget:
    """The most mission items the flight may take (``limit``, seq 0 included) and how many a plan.json document's
    mission is (``count``: mission.items.build_mission's, which this package may not import): the fill of what the
    layers leave unseen keeps its best photos within it (plan_inspection)."""

    limit: int
    count: Callable[[dict], int]


def plan_inspection(scenario: Scenario, inspection: Inspection, options: PlanOptions = PlanOptions(), scans=None,
                    order=None, items: ItemBudget | None = None) -> InspectionPlan:
    """The inspection flight of ``scenario`` (with its targets among its obstacles: targets.inspection_for) planned
    with ``options`` (the planning door's; PlanOptionError for one it refuses). Raises ScenarioError, one line, for
    a standoff inside the margin, a target with no position to photograph it from, or no way between the parts.
    ``scans`` and ``order``: scans made elsewhere and the order to fly them in, assembled and repaired the same way
    (scripts/inspection_benchmark.py's Structure-Scan-like baseline); then no distances are computed. ``items``:
    where the whole mission would pass its limit, the fill's photos (scan._fill_unseen: what the layers leave
    unseen) are kept best first, as many as fit (_within_budget), and one note says what was left and what it
    costs; a plan within it is the same as without a budget."""
    options.check()
    planning = with_allowance(scenario, options.allowance)
    space = inspection.spacing
    check_standoff(space, scenario.safety_margin, options.allowance, inspection.source)
    if scans is None:  # photos held inside the band by the allowance too (scan.with_band_inset)
        scans = [scan_target(t, space, planning, inset=options.allowance) for t in inspection.targets]
    if order is not None:
        n = len(scans)
        d = np.full((n + 2, n + 2), np.nan)
        order, method = list(order), "given"
    else:
        d = distance_matrix(planning, planning.start, planning.goal, [s.entry for s in scans], [s.exit for s in scans])
        order, method = best_order(d)
    if method != "given" and not math.isfinite(tour_length(d, order)):
        raise ScenarioError(inspection.source, "inspect.targets", "no collision-free way links the start, every scan and "
                            "the goal (the exact search finds none)")
    planned: dict = {}  # each transit or detour planned once, by its ends: an assembly again plans nothing again

    def assemble(scans):
        return _assemble(scenario, planning, inspection, options, scans, order, method, d, planned)

    plan = assemble(scans)
    if items is not None:
        plan = _within_budget(plan, scans, items, assemble, scenario, planning)
    return plan


def _within_budget(plan: InspectionPlan, scans: list, items: ItemBudget, assemble, scenario: Scenario,
                   planning: Scenario) -> InspectionPlan:
    """``plan`` where its mission is within ``items``' limit or has no fill photo to leave out; else the same scans
    with the most of their fill's photos that fit, taken best first across all targets (each target's in the order
    its fill chose them, so the photos kept are the ones each fill would have stopped at; between targets, the one
    that adds the more asked area first), found by bisection on how many (the mission grows with each photo: at
    least its yaw, hold and shutter), with one note: how many were left out and where, the mission's items with and
    without them, the asked area they add (the fill's own measure, with the flight's margin) and the asked coverage
    as planned (mstlbo.inspection.coverage, the judgement's measure) with and without them, and per face that loses."""
    full = items.count(plan.document)
    if full <= items.limit or not any(s.fills for s in scans):
        return plan
    heads = [0] * len(scans)
    ranked = []  # (scan, its fill's index), best first, each scan's own order kept
    while True:
        best = max((k for k in range(len(scans)) if heads[k] < len(scans[k].fills)),
                   key=lambda k: scans[k].fills[heads[k]][1], default=None)
        if best is None:
            break
        ranked.append((best, heads[best]))
        heads[best] += 1

    def kept(n):
        counts = [0] * len(scans)
        for k, _ in ranked[:n]:
            counts[k] += 1
        return counts

    def planned_with(n):
        return assemble([with_fills(s, c) for s, c in zip(scans, kept(n))])

    lo, hi = 0, len(ranked)  # the count at hi is above the limit; find the most that fit
    fits = {}
    while lo < hi:
        mid = (lo + hi + 1) // 2
        got = planned_with(mid)
        fits[mid] = got
        if items.count(got.document) <= items.limit:
            lo = mid
        else:
            hi = mid - 1
    best = fits.get(lo) or planned_with(lo)
    now = items.count(best.document)
    counts = kept(lo)
    left = [(scans[k].target.name, len(scans[k].fills) - counts[k]) for k in range(len(scans)) if len(scans[k].fills) > counts[k]]
    area = sum(scans[k].fills[j][1] for k, j in ranked[lo:])
    from .coverage import asked_share, plan_coverage

    faces_all = plan_coverage(plan.document, scenario, planning)
    faces_now = plan_coverage(best.document, scenario, planning)
    with_all, without = asked_share(faces_all), asked_share(faces_now)
    # the faces that lose, most first: where the photos left out were needed
    lost = sorted(((a.asked_share - b.asked_share, a, b) for a, b in zip(faces_all, faces_now)
                   if a.asked and a.asked_share - b.asked_share >= 0.0005), key=lambda x: -x[0])
    costs = ", ".join(f"{a.target} {a.face} {100 * a.asked_share:.1f} -> {100 * b.asked_share:.1f} %" for _, a, b in lost)
    where = ", ".join(f"{name} {n}" for name, n in left)
    which = (f"all {len(ranked)} of the fill's photo(s) left out ({where})" if lo == 0 else
             f"{len(ranked) - lo} of the fill's {len(ranked)} photo(s) left out ({where}), those that add the least,")
    note = (f"mission size: {which} to keep the mission within {items.limit} items ({full} with them, {now} now"
            + ("" if now <= items.limit else ": still above it without any") + f"): they add {area:.1f} m2 of the asked "
            f"faces at the asked GSD (the fill's measure, with the flight's margin); the asked coverage as planned "
            f"{100 * without:.2f} % ({100 * with_all:.2f} % with them" + (f"; {costs}" if costs else "") + ")")
    doc = best.document
    doc["inspection"]["notes"].append(note)
    return InspectionPlan(best.scenario, doc, best.path, (*best.notes, note))


def _assemble(scenario: Scenario, planning: Scenario, inspection: Inspection, options: PlanOptions, scans: list, order,
              method: str, d: np.ndarray, planned: dict) -> InspectionPlan:
    """The flight of ``scans`` in ``order`` (their transits planned, their legs repaired) as plan.json's document.
    ``planned``: the plans made so far, by their ends (filled here)."""
    space = inspection.spacing
    notes = [n for s in scans for n in s.notes]
    points = [np.asarray(scenario.start, float)]
    photos, legs = [], []
    fes = iterations = 0
    wall = 0.0
    collides = False

    def plan_between(a, b):
        nonlocal fes, iterations, wall, collides
        key = (np.asarray(a, float).tobytes(), np.asarray(b, float).tobytes())
        if key not in planned:
            planned[key] = plan_scenario(between(scenario, a, b), options)
        planned_ab = planned[key]
        fes += planned_ab.document["fes_used"]
        iterations += planned_ab.document["iterations"]
        wall += planned_ab.document["wall_time_s"]
        collides = collides or planned_ab.document["least_cost_collides"]
        return planned_ab

    def transit(b, label_from, label_to):
        a = points[-1]
        first = len(points) - 1
        try:
            planned = plan_between(a, b)
        except ScenarioError as exc:  # a scan whose exit leg was dropped ends over a safe range: say which
            raise ScenarioError(inspection.source, "inspect.targets", f"no transit from {label_from} to {label_to} can be "
                                f"planned: {exc.why}") from None
        points.extend(np.asarray(planned.result.path, float)[1:])
        legs.append({"kind": "transit", "from": label_from, "to": label_to, "waypoints": [first, len(points) - 1],
                     "length_m": _length(points[first:]), "feasible": bool(planned.document["feasible"]),
                     "planned_by": f"{options.algorithm} (the planning door)", "fes_used": planned.document["fes_used"]})

    previous = "start"
    for k in order:
        scan = scans[k]
        name = scan.target.name
        transit(scan.entry, previous, name)
        first = len(points) - 1
        if scan.points[0][1] is not None:
            photos.append((first, scan.points[0][1]))
        detours = dropped = 0
        for p, photo in scan.points[1:]:
            p = np.asarray(p, float)
            _, reasons = clearance_check(planning, np.array([points[-1], p]))
            if reasons:
                way = _detour(plan_between, planning, points, first, p)
                if way is None:
                    if photo is not None:
                        dropped += 1
                    continue
                points.extend(way)
                detours += 1
            points.append(p)
            if photo is not None:
                photos.append((len(points) - 1, photo))
        if dropped:
            notes.append(f"{name}: {dropped} photo(s) dropped: no collision-free way to them from the last photo")
        if detours:
            notes.append(f"{name}: {detours} scan leg(s) cut into a safe range and were planned round")
        legs.append({"kind": "scan", "target": name, "waypoints": [first, len(points) - 1], "length_m": _length(points[first:]),
                     "photos": sum(1 for i, _ in photos if i >= first), "layers_m": scan.layers, "detours": detours,
                     "photos_dropped": dropped})
        previous = name
    transit(np.asarray(scenario.goal, float), previous, "goal")
    path = np.asarray(points, float)
    feas = check_path(planning, path)
    asked = check_path(scenario, path)
    names = [scans[k].target.name for k in order]
    geo = path_to_geodetic(scenario, path)
    described = inspection.to_dict()
    held = with_band_inset(planning, options.allowance)
    for t, target in zip(described["targets"], inspection.targets):
        # the part of its faces asked (scan.asked_faces: the band, the camera and the GSD alone), which the judgement
        # and the planned coverage read rather than work out again (mstlbo.inspection.coverage.asked_parts)
        t["faces_asked_m"] = [round(v, 6) for v in asked_faces(target.height, space, held.z_min, held.z_max)]
    doc = {
        "format": PLAN_FORMAT, "scenario": scenario.to_dict(), "algorithm": options.algorithm, "seed": options.seed,
        "max_fes": options.max_fes, "fes_used": fes, "iterations": iterations, "wall_time_s": wall,
        "collision_model": options.collision, "weights": None, "cost": {"total": None, "length": _length(path)},
        "feasible": feas.feasible, "min_clearance_m": asked.min_clearance if math.isfinite(asked.min_clearance) else None,
        "optimum": None, "gap_percent": None, "gap_upper_percent": None, "waypoints": geo,
        "path_enu": path.round(6).tolist(), "history": [], "least_cost_collides": collides,
        "flight_allowance_m": options.allowance, "restarts": options.restarts,
        "inspection": {
            **described,
            "order": names, "order_method": method, "order_length_m": None if method == "given" else tour_length(d, order),
            "distances_m": {"nodes": ["start", *(s.target.name for s in scans), "goal"],
                            "matrix": [[v if math.isfinite(v) else None for v in row] for row in d.tolist()]},  # nan: not computed
            "legs": legs,
            "photos": [_photo_dict(i, ph, geo[i]) for i, ph in photos],
            "photo_count": len(photos),
            "problems": list(feas.reasons),
            "notes": notes,
        },
    }
    return InspectionPlan(scenario, doc, path, tuple(notes))


def _photo_dict(index: int, photo, geo: dict) -> dict:
    """A photo as plan.json holds it: the waypoint it is taken at (an index into ``waypoints``; 0 is the start)
    and everything a camera and gimbal item needs (mission items: issue 31's item 3)."""
    return {"waypoint": index, "lat": geo["lat"], "lon": geo["lon"], "alt": geo["alt"],
            "enu": [round(float(v), 6) for v in photo.position], "gimbal_pitch_deg": photo.pitch_deg,
            "gimbal_yaw_deg": round(photo.yaw_deg, 6) % 360.0, "target": photo.target, "face": photo.face, "layer": photo.layer,
            "distance_m": photo.distance_m, "expected_gsd_cm_px": photo.gsd_cm}
