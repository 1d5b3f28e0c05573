"""The scan planned to the judgement's own measure of "covered at the asked GSD" (mstlbo.inspection.surface: the
pixel's longer side on the surface, x 1.25), with a margin for the flight's errors (photos 0.5 m and 1.5 degrees
off): a thin mast's photos spaced by the surface's GSD at their edge, not the depth; footprints beyond a face's
foot when the band holds the lowest layer above the floor; roof lanes over the roof's edges. Each fails on the
scan as it was before (a 0.5 m mast 90.5 % as planned; a face's foot unseen; a roof's edge lost to a 0.5 m error)."""
import copy
import math

import numpy as np

from mstlbo.inspection.coverage import plan_coverage
from mstlbo.inspection.targets import inspection_for
from mstlbo.inspection.tour import plan_inspection
from mstlbo.planning.plan import PlanOptions, with_allowance
from test_inspection import polygon, scene

FAST = PlanOptions(max_fes=300, restarts=1, workers=1, seed=11)  # the transits' quality is not what is tested here


def _planned(sc, inspect):
    sc, insp = inspection_for(sc, inspect)
    planned = plan_inspection(sc, insp, FAST)
    assert planned.document["feasible"]
    return planned, with_allowance(planned.scenario, FAST.allowance)


def _off(doc, seed, metres=0.5, degrees=1.5):
    """The plan's photos each taken ``metres`` away in a seeded random direction, its axis ``degrees`` off."""
    rng = np.random.default_rng(seed)
    doc = copy.deepcopy(doc)
    for ph in doc["inspection"]["photos"]:
        v = rng.normal(size=3)
        ph["enu"] = list(np.asarray(ph["enu"], float) + metres * v / np.linalg.norm(v))
        a = rng.uniform(0.0, 2.0 * math.pi)
        ph["gimbal_yaw_deg"] += degrees * math.cos(a)
        ph["gimbal_pitch_deg"] = max(-90.0, ph["gimbal_pitch_deg"] + degrees * math.sin(a))
    return doc


def test_a_thin_mast_s_plan_covers_it_on_the_judgement_s_measure_with_the_flight_s_margin():
    """engineer A's V4.7.0-dev SITL mast (/tmp/insp/mast.json): a 0.5 m mast, 5 m tall, the generic camera at
    0.2 cm/px, 50 % overlaps. Five photos round it left the surface midway at ~1.3 x the asked GSD (90.5 % as
    planned, the judgement's measure); spaced by the GSD at their edge, it is covered, and still with the photos
    0.5 m and 1.5 degrees off."""
    sc = scene(obstacles=[(20.0, 0.0, 0.5, 5.0)], band=(2.0, 20.0))
    planned, planning = _planned(sc, {"targets": [{"obstacle": 0}], "camera": "generic", "gsd_cm": 0.2,
                                      "overlap": {"front": 50, "side": 50}})
    doc = planned.document
    for d, least in ((doc, 0.98), (_off(doc, 1), 0.97)):
        (side,) = plan_coverage(d, planned.scenario, planning)
        assert side.reachable == side.samples and side.covered / side.samples >= least, side.to_dict()


def test_a_face_s_foot_is_covered_with_the_lowest_layer_held_above_the_floor_and_the_roof_to_its_edges():
    """A 6 m hall, the band's floor 2 m held 0.5 m inside (the flight allowance): level photos at 2.5 m see down to
    0.29 m only. The lowest layer pitches down to reach the margin below the foot (within the planning GSD limit);
    the roof's lanes overrun its edges; every face and the roof covered, and still with the photos off."""
    hall = polygon("hall", [(15.0, -5.0), (27.0, -5.0), (27.0, 4.0), (15.0, 4.0)], 6.0)
    sc = scene([hall], goal=(45, 0, 5), box=((-10, -20), (50, 20)), band=(2.0, 20.0))
    planned, planning = _planned(sc, {"targets": [{"polygon": "hall", "roof": True}], "camera": "generic", "gsd_cm": 0.15})
    doc = planned.document
    for d, least in ((doc, 0.98), (_off(doc, 2), 0.95)):
        faces = plan_coverage(d, planned.scenario, planning)
        low = [f.to_dict() for f in faces if f.reachable < f.samples or f.covered / f.samples < least]
        assert not low, low
    lowest = min(p["enu"][2] for p in doc["inspection"]["photos"])
    assert lowest >= 2.5 - 1e-6 and any(p["gimbal_pitch_deg"] < 0 and p["face"] != "roof" for p in doc["inspection"]["photos"])
    # whole degrees: V4.7.0-dev keeps DO_GIMBAL_MANAGER_PITCHYAW's pitch so (-1.57 read back -1: not verified)
    assert all(float(p["gimbal_pitch_deg"]).is_integer() for p in doc["inspection"]["photos"])


def test_a_leg_that_cannot_start_over_a_lower_tree_is_flown_back_to_a_clear_point_and_round_from_there():
    """Taller layers put photos over a lower tree's safe range (seen from above inside it): no plan starts there, and
    every later photo was tried from that stuck point and dropped (seed 12's depot: 11 photos, a face 100 -> 70 %).
    The leg now retraces the scan's own flown points to the last one clear seen from above and is planned round
    from there."""
    from types import SimpleNamespace

    from mstlbo.inspection.tour import _detour
    from mstlbo.world.errors import ScenarioError

    sc = scene(obstacles=[(20.0, 0.0, 1.0, 6.0)])  # its safe range up to 7 m, 2 m round
    clear, over, p = np.array([16.0, 0.0, 8.0]), np.array([19.0, 0.0, 8.0]), np.array([30.0, 0.0, 8.0])
    asked = []

    def plan_between(a, b):
        asked.append(tuple(a))
        if tuple(a) == tuple(over):
            raise ScenarioError("test", "start", "inside a safe range seen from above")
        return SimpleNamespace(document={"feasible": True}, result=SimpleNamespace(path=[a, (25.0, 5.0, 8.0), b]))

    way = _detour(plan_between, sc, [np.zeros(3), clear, over], 1, p)
    assert asked == [tuple(over), tuple(clear)]
    assert [tuple(q) for q in way] == [tuple(clear), (25.0, 5.0, 8.0)]  # back to the clear point, then round
    assert _detour(plan_between, sc, [np.zeros(3), over], 1, p) is None  # nothing clear to go back to in the scan


def test_a_structure_near_the_area_s_edge_is_scanned_the_flight_allowance_inside_it():
    """Issue 31: a hall 3 m from the area's north edge had its north face photographed from the farthest line inside
    the bare edge (0.21 m inside it here; the three-target scene's 0.12 m, which 4.0.7 SITL overshot by 0.007 m and
    its fence, the area's polygon, landed it). Every photo and every scan point (corner, climb, roof lane) now lies
    the flight allowance inside every horizontal edge, as it does inside the band; the face is still photographed,
    from nearer, and what is dropped is said."""
    from mstlbo.inspection.scan import scan_target

    allowance = 0.5
    hall = polygon("hall", [(15.0, 9.0), (27.0, 9.0), (27.0, 17.0), (15.0, 17.0)], 6.0)  # north face 3 m from y = 20
    sc, insp = inspection_for(scene([hall], band=(2.0, 20.0)), {"targets": [{"polygon": "hall", "roof": True}],
                                                               "camera": "generic", "gsd_cm": 0.25})
    scan = scan_target(insp.targets[0], insp.spacing, with_allowance(sc, allowance), inset=allowance)
    pts = np.array([p for p, _ in scan.points], float)
    lo, hi = sc.lower[:2], sc.upper[:2]
    edge = np.minimum(pts[:, :2] - lo, hi - pts[:, :2]).min(axis=1)
    assert edge.min() >= allowance - 1e-9, (edge.min(), pts[int(np.argmin(edge))])
    north = [ph for ph in scan.photos if ph.position[1] > 17.0 and 15.0 <= ph.position[0] <= 27.0]
    assert north and all(ph.distance_m < insp.spacing.standoff for ph in north)  # from nearer, not dropped
    assert any("outside the area less the 0.5 m flight allowance" in n for n in scan.notes), scan.notes


def test_a_mast_s_foot_behind_trees_is_photographed_from_clear_positions_round_nearer_and_lower():
    """Issue 31's forest mast (seed 31101: 94.4 % of the asked side as planned): trees inside the standoff's circle
    hide the mast's foot from every layer photo, and their safe ranges hold photos off the line that would see it.
    Photos added where the judgement's own camera model finds the asked side unseen at the asked GSD, from clear
    positions round the axis, nearer and lower, cover it (86.1 % as planned on the old code), every photo outside
    every safe range and held in the band, and still 97 % with every photo taken 0.5 m and 1.5 degrees off."""
    from test_inspection_scenes import _photos_outside_every_safe_range

    sc = scene(obstacles=[(20.0, 0.0, 0.5, 9.0), (20.0, 3.8, 1.0, 14.0), (15.0, 0.0, 1.0, 7.0)], band=(2.0, 20.0))
    planned, planning = _planned(sc, {"targets": [{"obstacle": 0}], "camera": "gopro-hero4", "gsd_cm": 0.35})
    doc = planned.document
    _photos_outside_every_safe_range(doc, planning, held=FAST.allowance)
    for d, least in ((doc, 0.98), (_off(doc, 3), 0.97)):
        (side,) = plan_coverage(d, planned.scenario, planning)
        assert side.asked_share >= least, side.to_dict()
    assert any("added where the layers' photos leave parts of its side unseen" in n for n in planned.notes)
    near = [p for p in doc["inspection"]["photos"] if p["distance_m"] < doc["inspection"]["standoff_m"] - 1e-6]
    assert near and all(p["expected_gsd_cm_px"] < 0.35 for p in near)  # nearer: finer than asked


def test_a_mast_taller_than_the_band_is_covered_up_to_the_asked_top_between_the_top_layer_s_photos():
    """The forest mast's size without the forest (0.721 m, 53.2 m, band 2-40 m, gopro-hero4 at 0.5 cm/px): the top
    layer, held at 39.5 m and pitched up to see the asked top (48.3 m), spaced its photos by the rows halfway to the
    layer below only, and the strip under the asked top midway between them was seen at 1.25-1.26 x the asked GSD
    (99.5 % as planned on the old code). Spaced by what it covers up to the asked top, the asked side is covered whole,
    and still 99 % with the photos 0.5 m and 1.5 degrees off."""
    sc = scene(obstacles=[(20.0, 0.0, 0.721, 53.2)], goal=(45, 0, 5), box=((-10, -25), (50, 25)), band=(2.0, 40.0))
    planned, planning = _planned(sc, {"targets": [{"obstacle": 0}], "camera": "gopro-hero4", "gsd_cm": 0.5})
    doc = planned.document
    assert doc["inspection"]["targets"][0]["faces_asked_m"][1] > 48.0
    for d, least in ((doc, 1.0), (_off(doc, 4), 0.99)):
        (side,) = plan_coverage(d, planned.scenario, planning)
        assert side.asked_share >= least, side.to_dict()
    top = max(p["layer"] for p in doc["inspection"]["photos"])
    per = [sum(1 for p in doc["inspection"]["photos"] if p["layer"] == k) for k in (top - 1, top)]
    assert per[1] > per[0]  # the top layer's photos nearer together round the axis


_HUGGED = {}


def _hugged():
    """A 10 x 6 m hall, 6 m high, with its roof, a 9 m tree 3 m west of its west face (its safe range 2.5 m round
    with the allowance): planned once for the two tests that follow."""
    if not _HUGGED:
        hall = polygon("hall", [(15.0, -3.0), (25.0, -3.0), (25.0, 3.0), (15.0, 3.0)], 6.0)
        sc = scene([hall], obstacles=[(10.0, 3.0, 1.0, 9.0)], goal=(40, 0, 5), band=(1.0, 20.0))
        _HUGGED["planned"] = _planned(sc, {"targets": [{"polygon": "hall", "roof": True}], "camera": "generic",
                                           "gsd_cm": 0.15})
    return _HUGGED["planned"]


def test_a_roof_is_climbed_to_from_the_last_layer_point_kept_not_from_one_dropped_in_a_tree_s_safe_range():
    """Seed 31102's depot (0 % of its roof): the climb to the roof was placed above the last layer point planned,
    a corner point inside a tree's safe range and so dropped with it; the leg from the last point kept ran
    diagonally up across the structure's own safe range, no detour can end over the roof (a transit's end must be
    clear seen from above), and every roof photo was dropped ('no collision-free way'). Now the climb is straight
    up from the last point kept: the roof is covered and no photo is dropped for want of a way."""
    planned, planning = _hugged()
    faces = {f.face: f for f in plan_coverage(planned.document, planned.scenario, planning)}
    assert faces["roof"].asked_share >= 0.99, faces["roof"].to_dict()
    assert not any("no collision-free way" in n for n in planned.notes), planned.notes


def test_a_face_behind_a_tree_s_safe_range_is_photographed_from_clear_positions_nearer_and_turned():
    """The same hall: the tree's safe range cuts the west face's line at the standoff, and the photos beside it
    leave the face's part behind it unseen (72.7 % of the face as planned on the old code; seed 31102's depot's
    faces at 73-83 %). Photos added where the judgement's own camera model finds the faces unseen (_fill_unseen,
    the pole fill's machinery: candidates nearer, above or below, turned sideways) cover it to the judgement, every
    photo outside every safe range and held in the band."""
    from test_inspection_scenes import _photos_outside_every_safe_range

    planned, planning = _hugged()
    _photos_outside_every_safe_range(planned.document, planning, held=FAST.allowance)
    faces = {f.face: f for f in plan_coverage(planned.document, planned.scenario, planning)}
    assert faces["face 3"].asked_share >= 0.97, faces["face 3"].to_dict()
    assert any("leave parts of its faces unseen" in n for n in planned.notes), planned.notes


def test_a_face_no_clear_position_sees_is_said_in_one_line_naming_the_target_the_face_and_the_share():
    """Seed 31103's hall crosses the area's north edge less the allowance: its north face's line at the standoff
    and every nearer one lie outside it, so most of the face is seen from nowhere the vehicle may fly (25.8 % as
    planned) and the plan said nothing of it. Now one line names the target, the face and the share left."""
    from mstlbo.inspection.scan import scan_target

    hall = polygon("hall", [(15.0, -3.0), (25.0, -3.0), (25.0, 4.0), (15.0, 4.0)], 6.0)  # north face 0.4 m inside
    sc, insp = inspection_for(scene([hall], box=((-10, -20), (50, 4.4)), band=(1.0, 20.0)),
                              {"targets": [{"polygon": "hall"}], "camera": "generic", "gsd_cm": 0.15})
    scan = scan_target(insp.targets[0], insp.spacing, with_allowance(sc, 0.5), inset=0.5)
    said = [n for n in scan.notes if n.startswith("hall: face 2: ") and "left unphotographed" in n]
    assert len(said) == 1, scan.notes
    assert float(said[0].split(": ")[2].split(" %")[0]) > 90.0, said


def test_a_face_whose_only_clear_line_is_just_outside_its_safe_range_is_photographed_from_there_in_short_rows():
    """A 6 x 4 m shed, 4 m high, its north face 1.7 m from the area's edge less the allowance: every line at the
    standoff or nearer lies outside the area but the one just outside the face's safe range (1.5 m), which the
    nearer photos do not reach (_nearer stops a step short) and the fill's lines at shares of the standoff missed
    (seed 31101's hall: 92.9 % of its north face; 0 % here before the fill, 80.6 % with it but without that line,
    whose photos are 1.6 m high: rows 2 m apart left strips). Photos from there, in rows half that height apart,
    cover it, every photo outside every safe range and held in the band and the area."""
    from test_inspection_scenes import _photos_outside_every_safe_range

    shed = polygon("shed", [(15.0, -2.0), (21.0, -2.0), (21.0, 2.0), (15.0, 2.0)], 4.0)
    planned, planning = _planned(scene([shed], box=((-10, -20), (50, 4.2))), {"targets": [{"polygon": "shed"}],
                                                                              "camera": "generic", "gsd_cm": 0.15})
    _photos_outside_every_safe_range(planned.document, planning, held=FAST.allowance)
    assert max(p["enu"][1] for p in planned.document["inspection"]["photos"]) <= 4.2 - FAST.allowance + 1e-9
    faces = {f.face: f for f in plan_coverage(planned.document, planned.scenario, planning)}
    assert faces["face 2"].asked_share >= 0.97, faces["face 2"].to_dict()


def test_a_mission_size_budget_keeps_the_fill_s_best_photos_that_fit_and_says_what_the_rest_cost():
    """The hugged hall's fill adds photos where the tree leaves its west face unseen. With a mission-item budget
    below what the whole fill needs, the fill's photos are kept best first (the order its greedy chose them: each
    adds the most of what the ones before leave), as many as fit: the mission is within the budget, every layer and
    roof photo is still there, the fill's photos kept are its first ones, and one line says how many were left out,
    the items with and without them, and the asked coverage as planned without and with them (the planned coverage's
    own figures). A budget the whole plan fits leaves the plan as it is. On the code before, the fill did not weigh
    the mission's size (three targets, seed 31101: 713 items, above the 650 a 16 KB 4.x board keeps)."""
    from mission.items import build_mission, scan_ranges
    from mstlbo.inspection.coverage import asked_share
    from mstlbo.inspection.scan import scan_target
    from mstlbo.inspection.tour import ItemBudget

    def items(doc):
        return len(build_mission(doc["waypoints"], 5.0, "land", photos=doc["inspection"]["photos"],
                                 scans=scan_ranges(doc["inspection"])))

    full, planning = _hugged()
    sc = full.scenario
    _, insp = inspection_for(sc, {"targets": [{"polygon": "hall", "roof": True}], "camera": "generic", "gsd_cm": 0.15})
    scan = scan_target(insp.targets[0], insp.spacing, planning, inset=FAST.allowance)
    fills = [ph for ph, _ in scan.fills]
    gains = [g for _, g in scan.fills]
    assert len(fills) >= 3 and all(g > 0 for g in gains)
    n_full = items(full.document)
    limit = n_full - 4 * (len(fills) // 2)  # about half the fill's items (a photo is at least its yaw, hold, shutter)
    budgeted = plan_inspection(sc, insp, FAST, items=ItemBudget(limit, items))
    doc = budgeted.document
    assert doc["feasible"] and items(doc) <= limit < n_full
    key = lambda p: (tuple(round(v, 6) for v in p["enu"]), round(p["gimbal_yaw_deg"], 6), p["gimbal_pitch_deg"])
    before, after = [key(p) for p in full.document["inspection"]["photos"]], [key(p) for p in doc["inspection"]["photos"]]
    fill_keys = [(tuple(round(v, 6) for v in ph.position), round(ph.yaw_deg % 360.0, 6), ph.pitch_deg) for ph in fills]
    left = [k for k in before if k not in after]
    assert left and set(after) <= set(before) and set(left) <= set(fill_keys)  # only fill photos left out
    kept = len(fills) - len(left)
    assert 0 < kept < len(fills)  # the budget binds part of the way
    assert [k for k in fill_keys if k in after] == fill_keys[:kept]  # the best first, as the fill chose them
    lines = [n for n in budgeted.notes if n.startswith("mission size: ")]
    assert len(lines) == 1 and lines == [n for n in doc["inspection"]["notes"] if n.startswith("mission size: ")]
    without = asked_share(plan_coverage(doc, sc, planning))
    with_all = asked_share(plan_coverage(full.document, sc, planning))
    assert without <= with_all  # what the least of them add, with the flight's margin, the plan may cover without it
    assert (f"{len(left)} of the fill's {len(fills)} photo(s) left out (hall {len(left)})" in lines[0]
            and f"within {limit} items ({n_full} with them, {items(doc)} now)" in lines[0]
            and f"as planned {100 * without:.2f} % ({100 * with_all:.2f} % with them" in lines[0]), lines
    # and each face that loses, by the planned coverage's own figures
    for a, b in zip(plan_coverage(full.document, sc, planning), plan_coverage(doc, sc, planning)):
        if a.asked and a.asked_share - b.asked_share >= 0.0005:
            assert f"{a.target} {a.face} {100 * a.asked_share:.1f} -> {100 * b.asked_share:.1f} %" in lines[0], lines
    assert f"they add {sum(gains[kept:]):.1f} m2" in lines[0]
    assert any(n.startswith(f"hall: {kept} of the fill's {len(fills)} photo(s) added") for n in budgeted.notes)
    # a budget the whole plan fits: the same plan
    same = plan_inspection(sc, insp, FAST, items=ItemBudget(n_full, items)).document
    assert same["inspection"]["photos"] == full.document["inspection"]["photos"]
    assert same["path_enu"] == full.document["path_enu"] and same["inspection"]["notes"] == full.document["inspection"]["notes"]
