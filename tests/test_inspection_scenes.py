"""Structure scans on scenes the planner never saw (issue 31's "Done when": an OSM building among trees, a mast in
a forest, three targets in one flight), generated at real size by scripts/inspection_scenes.py from its seed, and
small scenes for the defects found on them. Each planned scan is feasible, every photo position lies outside every
safe range (checked here from the obstacles, apart from the project's clearance check), and the planned photos
cover at least 95 % of every face's reachable part, measured with the camera model of mstlbo.inspection.coverage
(its own pinhole and sight lines, not the scan's spacing rules); photos dropped are said."""
import importlib.util
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

from mstlbo.inspection.coverage import plan_coverage
from mstlbo.inspection.targets import inspection_for, scenario_section
from mstlbo.inspection.tour import plan_inspection
from mstlbo.planning.plan import PlanOptions, with_allowance
from mstlbo.world.scenario import load_scenario
from test_inspection import polygon, scene

ROOT = Path(__file__).resolve().parents[1]
# Small transit budgets (their quality is the planner's tests' business), seeded.
FAST = PlanOptions(max_fes=1500, restarts=1, workers=1, seed=11)


def _scenes_module():
    spec = importlib.util.spec_from_file_location("inspection_scenes", ROOT / "scripts" / "inspection_scenes.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("inspection_scenes", mod)  # its dataclasses look their module up there
    spec.loader.exec_module(mod)
    return sys.modules["inspection_scenes"]


def _photos_outside_every_safe_range(doc, planning, held=None):
    """Every photo outside every safe range of ``planning`` and, with ``held`` (the flight allowance), at least that
    far inside the band's floor and top: a vehicle holding a photo at the floor itself sat 0.01 m below it (SITL)."""
    m = planning.safety_margin
    for ph in doc["inspection"]["photos"]:
        x, y, z = ph["enu"]
        if held is not None:
            assert planning.z_min + held - 1e-6 <= z <= planning.z_max - held + 1e-6, ph
        for o in planning.obstacles:
            assert np.hypot(x - o.east, y - o.north) >= o.radius + m - 1e-6 or z > o.height + m, (ph, o)
        for q in planning.polygons:
            assert q.shape.distance(shapely.Point(x, y)) >= m - 1e-6 or z > q.height + m, (ph, q.name)


def _check(scenario, inspection, share=0.95):
    planned = plan_inspection(scenario, inspection, FAST)
    doc = planned.document
    assert doc["feasible"], doc["inspection"]["problems"]
    planning = with_allowance(planned.scenario, FAST.allowance)
    _photos_outside_every_safe_range(doc, planning, held=FAST.allowance)
    faces = plan_coverage(doc, planned.scenario, planning)
    low = [f.to_dict() for f in faces if f.share is not None and f.share < share]
    assert not low, low
    return planned, faces


@pytest.mark.parametrize("index", [0, 1, 2], ids=["osm-building-among-trees", "mast-in-a-forest", "three-targets"])
def test_an_unseen_scene_is_planned_feasible_outside_every_safe_range_and_covered(tmp_path, index):
    mod = _scenes_module()
    sc_obj = mod.scenes(mod.SEED)[index]
    path = sc_obj.write(tmp_path / sc_obj.name)
    loaded = load_scenario(path)
    scenario, inspection = inspection_for(loaded, scenario_section(path), loaded.source, base_dir=path.parent)
    planned, faces = _check(scenario, inspection)
    doc = planned.document
    # every target photographed, and each photo the plain layout would have had but that cannot be taken is said
    assert {p["target"] for p in doc["inspection"]["photos"]} == {t.name for t in inspection.targets}
    said = sum(int(n) for n in re.findall(r"(\d+) photo\(s\) dropped", " ".join(planned.notes)))
    unreachable = [f for f in faces if f.reachable < f.samples]
    assert not unreachable or said > 0 or any("faces asked" in n for n in planned.notes)
    # the scene's files are what another engineer flies: written, and read back the same
    assert json.loads(path.read_text())["inspect"]["targets"]


def test_a_tree_hugging_a_face_leaves_the_face_s_clear_parts_covered():
    """A tree inside the standoff in front of one end of a face: the plain layout's photos there fall in its safe
    range and are dropped; those left saw past the tree only partly. The clear part of the line now carries photos
    covering the face end to end where a camera square on can see it, and trees hiding parts get more."""
    # the standoff is 8.75 m: the scan's north line at N 13.75; tree 0's safe range (2.5 m) crosses it, tree 1's
    # (2.7 m) does not, but its trunk stands between that line and the face
    sc = scene([polygon("hall", [(15.0, -5.0), (35.0, -5.0), (35.0, 5.0), (15.0, 5.0)], 6.0)],
               obstacles=[(19.0, 13.0, 1.0, 12.0), (31.0, 9.0, 1.2, 12.0)], goal=(48, 0, 5), box=((-10, -25), (55, 25)))
    sc, insp = inspection_for(sc, {"targets": [{"polygon": "hall"}], "camera": "generic", "gsd_cm": 0.3})
    planned, faces = _check(sc, insp)
    north = [f for f in faces if f.face == "face 2"][0]
    assert north.reachable < north.samples  # the trees do block and hide part of it
    assert any("dropped: inside the safe range of obstacle 0" in n for n in planned.notes)
    assert any("placed beside the safe ranges and trees" in n for n in planned.notes)


def test_a_tree_round_a_mast_leaves_the_rest_of_the_circle_covered():
    """A tree beside a mast, its safe range across the photos' circle: the circle's clear arcs carry the photos."""
    sc = scene(obstacles=[(20.0, 0.0, 0.5, 9.0), (20.0, 6.5, 1.5, 14.0)], goal=(40, 0, 5))
    sc, insp = inspection_for(sc, {"targets": [{"obstacle": 0}], "camera": "gopro-hero4", "gsd_cm": 0.35})
    _check(sc, insp)


def test_the_yard_s_north_face_behind_a_low_tree_is_photographed_above_its_safe_range():
    """docs/inspection/yard.json: a 6 m tree in front of the hall's north face (its safe range up to 7.5 m) blocks
    that face's line at every layer (up to 5.79 m); the part of the face above 7.5 m that a camera square on could
    see is photographed from just above the safe range, flown to by climbing where the line is clear (0 % of it on
    the old code, which dropped those photos)."""
    path = ROOT / "docs" / "inspection" / "yard.json"
    loaded = load_scenario(path)
    scenario, inspection = inspection_for(loaded, {"camera": "generic", "gsd_cm": 0.15, "overlap": {"front": 70, "side": 60},
                                                   "roof": True}, loaded.source, files=[ROOT / "docs" / "inspection" / "yard-targets.geojson"])
    planned, faces = _check(scenario, inspection)
    north = [f for f in faces if (f.target, f.face) == ("hall", "face 2")][0]
    assert 0 < north.reachable < north.samples and north.share >= 0.95
    raised = [p for p in planned.document["inspection"]["photos"] if p["face"] == "face 2" and p["target"] == "hall"]
    assert any(p["enu"][2] > 7.5 for p in raised)  # the ends of the face clear of the tree keep their layers


def test_the_benchmark_s_structure_scan_baseline_is_qgroundcontrol_s_layout_then_repaired():
    """scripts/inspection_benchmark.py's baseline: the footprint offset by the standoff with mitred vertices, one
    waypoint per vertex per layer from the ground at the fixed spacing, back to the entry vertex each layer, photos
    every photo spacing along the loop square to the travel; a tree's safe range across the loop drops its photos
    and waypoints there, and the legs round it are planned through the planning door (feasible)."""
    spec = importlib.util.spec_from_file_location("inspection_benchmark", ROOT / "scripts" / "inspection_benchmark.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    box = [(15.0, -4.0), (25.0, -4.0), (25.0, 4.0), (15.0, 4.0)]
    sc = scene([polygon("box", box, 7.0)], obstacles=[(20.0, 13.0, 1.0, 12.0)], goal=(45, 0, 5), box=((-10, -25), (55, 25)))
    sc, insp = inspection_for(sc, {"targets": [{"polygon": "box"}], "camera": "generic", "gsd_cm": 0.3})
    planning = with_allowance(sc, FAST.allowance)
    s = insp.spacing
    scan = bench.structure_scan(insp.targets[0], s, planning)
    layers = sorted({p[2] for p, _ in scan.points})
    assert layers == pytest.approx([max(planning.z_min, (k + 0.5) * s.layer) for k in range(int(np.ceil(7.0 / s.layer)))])
    flown = {(round(p[0], 6), round(p[1], 6)) for p, _ in scan.points}
    d = s.standoff
    assert {(round(x, 6), round(y, 6)) for x, y in [(15 - d, -4 - d), (25 + d, -4 - d), (25 + d, 4 + d)]} <= flown  # mitred
    assert any("dropped" in n for n in scan.notes)  # the tree's safe range crosses the north side at N 12.75
    planned = plan_inspection(sc, insp, FAST, scans=[scan], order=[0])
    assert planned.document["feasible"] and planned.document["inspection"]["order_method"] == "given"
    _photos_outside_every_safe_range(planned.document, planning)


def test_the_scene_generator_is_seeded_and_writes_what_another_engineer_flies(tmp_path):
    """The same seed gives the same scenes, another seed others; --write writes each scene's scenario and files."""
    mod = _scenes_module()
    a, b, c = mod.scenes(7), mod.scenes(7), mod.scenes(8)
    assert [(s.scenario, s.files) for s in a] == [(s.scenario, s.files) for s in b]
    assert [s.scenario for s in a] != [s.scenario for s in c]
    assert mod.main(["--write", str(tmp_path), "--seed", "7"]) == 0
    for s in a:
        written = json.loads((tmp_path / s.name / "scenario.json").read_text())
        assert written == s.scenario and all((tmp_path / s.name / f).is_file() for f in s.files)


def test_a_face_near_the_area_s_edge_is_photographed_from_nearer_than_the_standoff():
    """A hall whose north face is 4 m from the area's edge, its standoff 8.75 m: the line at the standoff lies outside
    the area, so the face is photographed square on from the farthest line inside it, with that distance's smaller
    footprint in rows over each layer's share of the face, at a finer GSD (the old code left the face unphotographed,
    its photos dropped outside the area)."""
    sc = scene([polygon("hall", [(15.0, 6.0), (35.0, 6.0), (35.0, 16.0), (15.0, 16.0)], 6.0)], goal=(48, 0, 5),
               box=((-10, -25), (55, 20)))
    sc, insp = inspection_for(sc, {"targets": [{"polygon": "hall"}], "camera": "generic", "gsd_cm": 0.3})
    planned, faces = _check(sc, insp)
    north = [f for f in faces if f.face == "face 2"][0]
    assert north.reachable == 0 and north.covered >= 0.9 * north.samples
    near = [p for p in planned.document["inspection"]["photos"] if p["face"] == "face 2"]
    assert near and all(1.5 < p["distance_m"] < 4.0 and p["expected_gsd_cm_px"] < 0.3 for p in near)
    assert any("nearer than the standoff" in n for n in planned.notes)
