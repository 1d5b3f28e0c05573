"""Structure scans (mstlbo.inspection, issue 31 items 1-2): the camera's spacing, the coverage of a box and a mast
checked with a camera model written here, the order against brute force over exact distances, the refusals, and
the whole flight outside every safety margin, sampled here apart from the project's clearance check."""
import itertools
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import shapely

from mstlbo.inspection.camera import PRESETS, camera_from, even_centres, spacing
from mstlbo.inspection.order import best_order, between, distance_matrix, nearest_neighbour, tour_length, two_opt
from mstlbo.inspection.scan import cylinder_half_angle, cylinder_seen_half_angle, scan_target
from mstlbo.inspection.targets import inspection_for
from mstlbo.inspection.tour import plan_inspection
from mstlbo.planning.plan import PlanOptions, with_allowance
from mstlbo.search.optimum import optimum
from mstlbo.world.errors import ScenarioError
from mstlbo.world.scenario import scenario_from_dict
from scenario_factory import enu_dict, geo

# Small budgets: the transits are ordinary plans (their quality is the planner's tests' business), seeded.
FAST = PlanOptions(max_fes=3000, restarts=2, workers=1, seed=7)
CLI = [sys.executable, "-m", "mission.cli"]


def polygon(name, pts, height):
    return {"name": name, "outline": [geo(e, n) for e, n in pts], "height": height}


def scene(polygons=(), obstacles=(), goal=(40, 0, 5), box=((-10, -20), (50, 20)), band=(1.0, 20.0), margin=1.0):
    d = enu_dict(start=(0, 0, 5), goal=goal, obstacles=obstacles, box=box, band=band, margin=margin)
    d["polygons"] = list(polygons)
    return scenario_from_dict(d, "test")


# ---------------------------------------------------------------- the camera model, written apart from the code


def frame(photo_yaw, photo_pitch):
    """The camera's axes: forward (the optical axis), right (the image's width), up (its height), from the compass
    yaw and the pitch (degrees), as docs/inspection.md defines them."""
    y, p = math.radians(photo_yaw), math.radians(photo_pitch)
    fwd = np.array([math.sin(y) * math.cos(p), math.cos(y) * math.cos(p), math.sin(p)])
    right = np.array([math.cos(y), -math.sin(y), 0.0])
    return fwd, right, np.cross(right, fwd)


def covered(points, normals, photos, camera, gsd_cm):
    """Per surface point: whether some photo sees it inside its frame, from the side it faces, with a pixel no
    coarser than ``gsd_cm`` along the axis (its depth times the pixel's angle)."""
    tx = camera.sensor_width_mm / (2 * camera.focal_length_mm)
    ty = camera.sensor_height_mm / (2 * camera.focal_length_mm)
    pixel = camera.sensor_width_mm / (camera.focal_length_mm * camera.image_width_px)
    ok = np.zeros(len(points), bool)
    for ph in photos:
        fwd, right, up = frame(ph.yaw_deg, ph.pitch_deg)
        v = points - np.asarray(ph.position)
        z = v @ fwd
        with np.errstate(divide="ignore", invalid="ignore"):
            seen = (z > 0) & (np.abs(v @ right) <= tx * z + 1e-9) & (np.abs(v @ up) <= ty * z + 1e-9)
        facing = np.einsum("ij,ij->i", -v, normals) > 0
        fine = 100 * z * pixel <= gsd_cm * (1 + 1e-9)
        ok |= seen & facing & fine
    return ok


def box_faces(xy, height, step=0.25):
    """Points on a prism's faces (ground to height) and their outward normals; xy counter-clockwise."""
    pts, nrm = [], []
    for a, b in zip(xy, xy[1:] + xy[:1]):
        a, b = np.array(a, float), np.array(b, float)
        t = (b - a) / np.linalg.norm(b - a)
        n = np.array([t[1], -t[0], 0.0])
        for s in np.linspace(0, np.linalg.norm(b - a), int(np.linalg.norm(b - a) / step) + 1):
            for z in np.linspace(0, height, int(height / step) + 1):
                pts.append([*(a + s * t), z])
                nrm.append(n)
    return np.array(pts), np.array(nrm)


# ---------------------------------------------------------------- spacing


def test_the_spacing_is_the_camera_s_geometry_worked_by_hand():
    """QGroundControl's CameraCalc: distance = image width x GSD x focal length / (sensor width x 100); one photo's
    footprint is the sensor seen through the lens at that distance; the overlaps take their share off."""
    cam = PRESETS["generic"]
    s = spacing(cam, gsd_cm=0.5, front=0.7, side=0.6)
    d = 4000 * 0.5 * 4.5 / (6.17 * 100)
    assert s.standoff == pytest.approx(d, rel=1e-12)
    assert s.footprint[0] == pytest.approx(4000 * 0.005, rel=1e-12)  # image width x GSD
    assert s.footprint[1] == pytest.approx(d * 4.55 / 4.5, rel=1e-12)
    assert s.along == pytest.approx(20.0 * 0.3, rel=1e-12)
    assert s.layer == pytest.approx(d * 4.55 / 4.5 * 0.4, rel=1e-12)
    back = spacing(cam, standoff=d, front=0.7, side=0.6)
    assert back.gsd_cm == pytest.approx(0.5, rel=1e-12)
    # the GoPro at the paper's kind of distance: 10 m gives 10 * 6.17 / (2.77 * 4000) m a pixel
    assert spacing(PRESETS["gopro-hero4"], standoff=10.0).gsd_cm == pytest.approx(100 * 10 * 6.17 / (2.77 * 4000))


def test_even_centres_cover_a_run_end_to_end_with_the_fewest_photos():
    for length, foot, step in [(10.0, 4.0, 1.2), (3.0, 4.0, 1.2), (20.0, 8.0, 2.4), (8.0, 8.0, 2.4), (8.01, 8.0, 2.4),
                               (6.0 + 1e-13, 6.0, 1.8)]:  # a face a rounding error longer than a footprint
        c = even_centres(length, foot, step)
        assert c[0] - foot / 2 <= 1e-12 and c[-1] + foot / 2 >= length - 1e-12
        assert all(b - a <= step + 1e-9 for a, b in zip(c, c[1:]))
        n = len(c)
        # one fewer photo, spread as evenly as possible, would be more than a step apart
        assert n == 1 or (length - foot) / (n - 2 if n > 2 else 1) > step - 1e-9 or n == 2


def test_a_camera_is_a_preset_numbers_or_an_object_and_a_bad_one_is_named():
    assert camera_from("GoPro-Hero4", "f", "inspect.camera") is PRESETS["gopro-hero4"]
    c = camera_from("6.3,4.7,8.8,5472,3648", "f", "inspect.camera")
    assert (c.focal_length_mm, c.image_width_px) == (8.8, 5472)
    with pytest.raises(ScenarioError, match=r"^f: inspect.camera: must be a preset"):
        camera_from("hasselblad", "f", "inspect.camera")
    with pytest.raises(ScenarioError, match=r"^f: inspect.camera.focal_length_mm: must be a number > 0"):
        camera_from({"sensor_width_mm": 6, "sensor_height_mm": 4, "focal_length_mm": 0, "image_width_px": 10,
                     "image_height_px": 10}, "f", "inspect.camera")


# ---------------------------------------------------------------- coverage


BOX = [(15.0, -4.0), (25.0, -4.0), (25.0, 4.0), (15.0, 4.0)]


def test_a_box_s_faces_and_roof_are_all_covered_at_the_asked_gsd_and_overlap():
    sc = scene([polygon("box", BOX, 9.0)])
    sc, insp = inspection_for(sc, {"targets": [{"polygon": "box", "roof": True}], "camera": "generic", "gsd_cm": 0.2,
                                   "overlap": {"front": 70, "side": 60}})
    planning = with_allowance(sc, 0.5)
    s = insp.spacing
    scan = scan_target(insp.targets[0], s, planning)
    cam = s.camera
    pts, nrm = box_faces(BOX, 9.0)
    ok = covered(pts, nrm, scan.photos, cam, 0.2)
    assert ok.all(), f"{(~ok).sum()} face points unphotographed, e.g. {pts[~ok][:3]}"
    roof = np.array([[x, y, 9.0] for x in np.linspace(15, 25, 41) for y in np.linspace(-4, 4, 33)])
    assert covered(roof, np.tile([0.0, 0.0, 1.0], (len(roof), 1)), scan.photos, cam, 0.2).all()
    # The overlaps: photos along one face of one layer at most width x (1 - front) apart, with the width worked
    # here from the camera, and the layers at most height x (1 - side) apart.
    d = 0.002 * cam.focal_length_mm * cam.image_width_px / cam.sensor_width_mm
    width, height = d * cam.sensor_width_mm / cam.focal_length_mm, d * cam.sensor_height_mm / cam.focal_length_mm
    for face in {p.face for p in scan.photos if p.layer >= 0}:
        for layer in set(p.layer for p in scan.photos if p.layer >= 0):
            xs = sorted(np.asarray([p.position for p in scan.photos if p.face == face and p.layer == layer])[:, :2].tolist())
            steps = [math.dist(a, b) for a, b in zip(xs, xs[1:])]
            assert all(st <= width * 0.3 + 1e-9 for st in steps)
    z = sorted({p.position[2] for p in scan.photos if p.layer >= 0})
    assert len(z) == math.ceil((9.0 - height) / (height * 0.4)) + 1
    assert all(b - a <= height * 0.4 + 1e-9 for a, b in zip(z, z[1:]))
    # every face photo square on at the standoff, level; every roof photo straight down from the standoff
    for p in scan.photos:
        ring = shapely.Polygon(BOX).exterior.distance(shapely.Point(p.position[:2]))
        if p.layer >= 0:
            assert p.pitch_deg == 0 and ring == pytest.approx(d, abs=1e-6)
        else:
            assert p.pitch_deg == -90 and p.position[2] == pytest.approx(9.0 + d)


def test_a_tower_taller_than_the_band_is_scanned_in_the_band_and_what_it_leaves_out_is_said():
    """Layers lie in the band, spread evenly over what they can see of the face: the lowest, held at the floor, and
    the highest, at the top, pitched towards the face's foot and top as far as the planning GSD limit allows (they
    cannot reach the margin beyond them), the layers between spread from their inner edges."""
    from mstlbo.inspection.scan import layer_plan
    from mstlbo.inspection.surface import frame_reach

    s = spacing(PRESETS["generic"], gsd_cm=0.1)
    h = s.footprint[1]
    layers, pitches, bottom, top = layer_plan(30.0, s, 2.0, 20.0)
    assert layers[0] == pytest.approx(2.0) and layers[-1] == pytest.approx(20.0)
    # whole degrees (a mission's gimbal pitch is kept so): the top's tilt here rounds down to level
    assert pitches[0] < 0 <= pitches[-1] and not any(pitches[1:-1]) and all(float(t).is_integer() for t in pitches)
    assert all(0 < b - a <= s.layer + 1e-9 for a, b in zip(layers, layers[1:]))
    down, up0 = frame_reach(s.camera, s.standoff, -pitches[0])
    up, down1 = frame_reach(s.camera, s.standoff, pitches[-1])
    e0, e1 = 2.0 + up0 - h / 2, 20.0 - down1 + h / 2  # the tilted ends as level layers with their inner edges
    assert len(layers) == math.ceil((e1 - e0) / s.layer - 1e-9) + 1  # the fewest at that spacing
    assert (bottom, top) == (pytest.approx(2.0 - down), pytest.approx(20.0 + up))
    assert 2.0 - down < 2.0 - h / 2 and 20.0 + up >= 20.0 + h / 2 - 1e-9
    sc, insp = inspection_for(scene(obstacles=[(20.0, 0.0, 1.0, 30.0)]), {"targets": [{"obstacle": 0}], "camera": "generic",
                                                                          "gsd_cm": 0.1})
    notes = scan_target(insp.targets[0], insp.spacing, with_allowance(sc, 0.5)).notes
    assert any("faces asked up to" in n and "of 30.0 m (the band's top 20 m); raise the band's ceiling to" in n for n in notes)


def test_a_mast_s_cylinder_is_covered_all_round_at_the_asked_gsd():
    sc = scene(obstacles=[(20.0, 0.0, 0.6, 10.0)])
    sc, insp = inspection_for(sc, {"targets": [{"obstacle": 0}], "camera": "gopro-hero4", "gsd_cm": 0.4})
    scan = scan_target(insp.targets[0], insp.spacing, with_allowance(sc, 0.5))
    ang = np.radians(np.arange(0, 360, 2.0))
    zs = np.linspace(0, 10, 41)
    pts = np.array([[20 + 0.6 * math.cos(a), 0.6 * math.sin(a), z] for a in ang for z in zs])
    nrm = np.array([[math.cos(a), math.sin(a), 0.0] for a in ang for z in zs])
    # the pixel along the axis at the nearest line of the surface is the asked one; round the curve it grows
    # with the depth, so the coverage is checked here at the depth the frame's edge meets the surface
    half = cylinder_half_angle(0.6, insp.spacing)
    d = insp.spacing.standoff
    depth = 0.6 + d - 0.6 * math.cos(half)
    ok = covered(pts, nrm, scan.photos, insp.spacing.camera, 0.4 * depth / d)
    assert ok.all(), f"{(~ok).sum()} of {len(ok)} mast points unphotographed"
    per_layer = [sum(1 for p in scan.photos if p.layer == k) for k in range(len(scan.layers))]
    # the angle between neighbours is at most the seen angle less the front overlap's share, and the angle each
    # covers at the asked GSD (with the flight's margin: surface.plan_gsd_limit)
    seen = cylinder_seen_half_angle(0.6, insp.spacing)
    assert all(2 * math.pi / n <= min(2 * seen * (1 - insp.spacing.front), 2 * half) + 1e-9 for n in per_layer)


# ---------------------------------------------------------------- order


def test_the_order_is_the_best_of_every_order_by_exact_distances_round_obstacles():
    """Four masts behind a wall: brute force over every order with distances from the exact search, here."""
    wall = polygon("wall", [(18, -2), (22, -2), (22, 16), (18, 16)], 30.0)  # taller than the band: blocks it
    poles = [(10.0, 10.0, 0.5, 8.0), (30.0, 10.0, 0.5, 8.0), (10.0, -12.0, 0.5, 8.0), (30.0, -12.0, 0.5, 8.0)]
    sc = scene([wall], obstacles=poles, goal=(42, 0, 5), box=((-5, -22), (46, 22)))
    sc, insp = inspection_for(sc, {"targets": [{"obstacle": k} for k in range(4)], "camera": "gopro-hero4", "gsd_cm": 0.3})
    planning = with_allowance(sc, FAST.allowance)
    scans = [scan_target(t, insp.spacing, planning) for t in insp.targets]

    def dist(a, b):
        o = optimum(between(planning, a, b))
        return o.length if o.exact else o.upper

    nodes = [planning.start, *zip([s.entry for s in scans], [s.exit for s in scans]), planning.goal]
    best = None
    for perm in itertools.permutations(range(4)):
        total = dist(planning.start, scans[perm[0]].entry) + dist(scans[perm[-1]].exit, planning.goal)
        total += sum(dist(scans[a].exit, scans[b].entry) for a, b in zip(perm, perm[1:]))
        best = min(best or (math.inf, None), (total, perm))
    d = distance_matrix(planning, planning.start, planning.goal, [s.entry for s in scans], [s.exit for s in scans])
    order, method = best_order(d)
    assert method.startswith("exact") and len(nodes) == 6
    assert tour_length(d, order) == pytest.approx(best[0], rel=1e-9)
    assert tuple(order) == best[1]
    # the straight-line distances would cross the wall: the exact ones are longer there
    assert d[1, 2] > np.linalg.norm(scans[0].exit - scans[1].entry) + 1.0
    planned = plan_inspection(sc, insp, FAST)
    assert planned.document["inspection"]["order"] == [insp.targets[k].name for k in order]


def test_beyond_a_few_targets_nearest_neighbour_then_2_opt_leaves_no_reversal_that_shortens():
    rng = np.random.default_rng(5)
    n = 11
    pts = rng.uniform(0, 100, (n + 2, 2))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) * rng.uniform(1.0, 1.3, (n + 2, n + 2))  # not symmetric
    order, method = best_order(d)
    assert "2-opt" in method and sorted(order) == list(range(n))
    assert tour_length(d, order) <= tour_length(d, nearest_neighbour(d)) + 1e-9
    for i in range(n - 1):
        for j in range(i + 1, n):
            cand = order[:i] + order[i:j + 1][::-1] + order[j + 1:]
            assert tour_length(d, cand) >= tour_length(d, order) - 1e-9
    assert two_opt(d, order) == order


# ---------------------------------------------------------------- refusals


@pytest.mark.parametrize("section,field", [
    ({"targets": [{"polygon": "nope"}]}, "inspect.targets[0].polygon"),
    ({"targets": [{"obstacle": 5}]}, "inspect.targets[0].obstacle"),
    ({"targets": []}, "inspect.targets"),
    ({"targets": [{"polygon": "box"}], "overlap": {"front": 100}}, "inspect.overlap.front"),
    ({"targets": [{"polygon": "box"}], "gsd_cm": 1, "standoff_m": 3}, "inspect.standoff_m"),
    ({"targets": [{"polygon": "box"}], "camera": "nikon"}, "inspect.camera"),
    ({"targets": [{"polygon": "box", "obstacle": 0}]}, "inspect.targets[0]"),
])
def test_a_bad_inspect_section_is_one_line_naming_the_field(section, field):
    sc = scene([polygon("box", BOX, 9.0)], obstacles=[(40.0, 15.0, 1.0)])
    with pytest.raises(ScenarioError) as err:
        inspection_for(sc, section)
    assert err.value.field == field and "\n" not in str(err.value) and str(err.value).startswith("test: ")


def test_a_standoff_inside_the_margin_and_a_roof_above_the_band_are_refused():
    sc = scene([polygon("box", BOX, 9.0)], margin=2.0)
    sc, insp = inspection_for(sc, {"targets": [{"polygon": "box"}], "standoff_m": 2.4})
    with pytest.raises(ScenarioError, match=r"standoff is 2\.40 m .* not beyond the safety margin 2 m plus the flight allowance 0\.5 m"):
        plan_inspection(sc, insp, FAST)
    sc2, insp2 = inspection_for(scene([polygon("box", BOX, 18.0)]), {"targets": [{"polygon": "box", "roof": True}], "standoff_m": 4})
    with pytest.raises(ScenarioError, match="needs 22.00 m, above the altitude band's 20 m"):
        plan_inspection(sc2, insp2, FAST)


# ---------------------------------------------------------------- the command line and the whole flight


@pytest.fixture(scope="module")
def yard(tmp_path_factory):
    """A yard: a hall with a low tree beside its north face, a shed, a mast from a GeoJSON file, trees about."""
    root = tmp_path_factory.mktemp("yard")
    d = enu_dict(start=(0, 0, 5), goal=(60, 0, 5), obstacles=[(30, 7.5, 1.5, 6), (45, -12, 2.0, None), (12, -8, 1.8, None)],
                 box=((-10, -25), (70, 25)), name="yard")
    (root / "yard.json").write_text(json.dumps(d))

    def ring(pts):
        return [[geo(e, n)["lon"], geo(e, n)["lat"]] for e, n in pts + pts[:1]]

    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "hall", "height": 8}, "geometry": {"type": "Polygon", "coordinates": [ring([(25, -3), (35, -3), (35, 3), (25, 3)])]}},
        {"type": "Feature", "properties": {"name": "mast", "radius": 0.5, "height": 12}, "geometry": {"type": "Point", "coordinates": [geo(15, 15)["lon"], geo(15, 15)["lat"]]}},
        {"type": "Feature", "properties": {"name": "shed", "height": 4}, "geometry": {"type": "Polygon", "coordinates": [ring([(48, 8), (54, 8), (54, 13), (48, 13)])]}}]}
    (root / "targets.geojson").write_text(json.dumps(fc))
    out = root / "run"
    r = subprocess.run([*CLI, "--plan-only", "--scenario", str(root / "yard.json"), "--inspect", str(root / "targets.geojson"),
                        "--camera", "gopro-hero4", "--gsd", "0.3", "--overlap", "70,60", "--roof", "--max-fes", "3000",
                        "--restarts", "2", "--workers", "1", "--seed", "7", "--no-progress", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    return root, out, r


def test_the_command_line_plans_a_scan_and_writes_its_files(yard):
    root, out, r = yard
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "plan.json").read_text())
    insp = doc["inspection"]
    assert [t["name"] for t in insp["targets"]] == ["hall", "mast", "shed"]
    assert insp["photo_count"] == len(insp["photos"]) > 10
    assert "order: start -> " in r.stdout and "photos at 0.3 cm/px" in r.stdout
    # the low tree beside the hall's north face: that face's photos are dropped, and said
    assert "hall: 2 photo(s) dropped: inside the safe range of obstacle 0" in r.stdout
    for q in insp["photos"]:
        w = doc["waypoints"][q["waypoint"]]
        assert (w["lat"], w["lon"], w["alt"]) == (q["lat"], q["lon"], q["alt"])
        # level, straight down, or a lowest or highest layer pitched towards a face's foot or top
        assert 0 <= q["gimbal_yaw_deg"] < 360 and (q["gimbal_pitch_deg"] == -90.0 or abs(q["gimbal_pitch_deg"]) < 15.0)
        assert q["expected_gsd_cm_px"] == pytest.approx(0.3)
    geo_doc = json.loads((out / "plan.geojson").read_text())
    assert sum(1 for f in geo_doc["features"] if f["properties"].get("role") == "photo") == insp["photo_count"]
    kml = (out / "plan.kml").read_text()
    assert kml.count("<Placemark><name>photo ") == insp["photo_count"] and kml.rstrip().endswith("</kml>")
    assert (out / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the mission flies every waypoint (take-off, speed and start items, then the path)
    wpl = (out / "mission.waypoints").read_text().splitlines()
    assert len(wpl) - 1 >= len(doc["waypoints"]) + 2


def test_the_whole_flight_stays_outside_every_safety_margin_sampled_here(yard):
    from mstlbo.cost.problem import check_path
    from mstlbo.world.export import load_plan

    _, out, _ = yard
    doc, sc, path = load_plan(out / "plan.json")
    assert doc["feasible"] and check_path(sc, path).feasible
    margin = sc.safety_margin
    pts = np.concatenate([np.linspace(a, b, max(2, int(np.linalg.norm(b - a) / 0.05) + 1)) for a, b in zip(path[:-1], path[1:])])
    for o in sc.obstacles:
        low = pts[:, 2] <= o.height + margin
        gap = np.hypot(pts[low, 0] - o.east, pts[low, 1] - o.north) - (o.radius + margin)
        assert gap.size == 0 or gap.min() > -1e-3
    for q in sc.polygons:
        low = pts[:, 2] <= q.height + margin
        gaps = shapely.distance(q.shape, shapely.points(pts[low, :2])) - margin
        assert gaps.size == 0 or gaps.min() > -1e-3, q.name


def test_a_standoff_inside_the_margin_on_the_command_line_is_one_line_and_writes_nothing(yard, tmp_path):
    root, _, _ = yard
    out = tmp_path / "never"
    r = subprocess.run([*CLI, "--plan-only", "--scenario", str(root / "yard.json"), "--inspect", str(root / "targets.geojson"),
                        "--gsd", "0.05", "--no-progress", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and not out.exists()
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("plan-and-fly: --gsd: the standoff is 0.90 m") and "Traceback" not in r.stderr
    bad = subprocess.run([*CLI, "--plan-only", "--inspect", str(root / "nowhere.geojson"), "--out", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "nowhere.geojson: file: no such file" in bad.stderr
    # Flown, it is planned only once the SITL binary is found (tests/test_inspection_sitl.py flies one)
    fly = subprocess.run([*CLI, "--sitl", "--sitl-binary", str(tmp_path / "nope"), "--inspect", str(root / "targets.geojson"),
                          "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert fly.returncode == 2 and fly.stderr.count("\n") == 1 and "nope" in fly.stderr and not out.exists()


def test_a_scenario_s_inspect_section_names_an_osm_building_among_trees(tmp_path):
    """No flag: the scenario's own section, its file relative to the scenario's folder; the OSM building joins the
    obstacles, its trees stay obstacles and are not inspected (the section names only the building's file)."""
    from test_obstacle_files import osm_file, square

    osm_file(tmp_path / "hall.osm", buildings=[(square(20, 0, 4), {"height": "7", "name": "depot"})])
    osm_file(tmp_path / "trees.osm", trees=[(20, 11, {"diameter_crown": "3", "height": "12"}), (8, -9, {})])
    d = enu_dict(start=(0, 0, 5), goal=(40, 0, 5), box=((-10, -20), (50, 20)), band=(2.0, 20.0), name="depot")
    d["obstacle_files"] = ["trees.osm"]
    d["inspect"] = {"targets": [{"file": "hall.osm"}], "camera": "generic", "gsd_cm": 0.2, "overlap": {"front": 60, "side": 50}}
    (tmp_path / "depot.json").write_text(json.dumps(d))
    out = tmp_path / "run"
    r = subprocess.run([*CLI, "--plan-only", "--scenario", str(tmp_path / "depot.json"), "--max-fes", "3000", "--restarts", "2",
                        "--workers", "1", "--no-progress", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "plan.json").read_text())
    assert [t["name"] for t in doc["inspection"]["targets"]] == ["depot"]
    assert doc["inspection"]["overlap_front_percent"] == 60 and doc["inspection"]["photo_count"] > 0
    assert len(doc["scenario"]["obstacles"]) == 2 and [q["name"] for q in doc["scenario"]["polygons"]] == ["depot"]
    assert doc["feasible"]


def test_a_structure_inside_an_obstacle_and_an_empty_footprint_are_refused_in_one_line(tmp_path):
    sc = scene([polygon("kiosk", [(19, -1), (21, -1), (21, 1), (19, 1)], 3.0)], obstacles=[(20.0, 0.0, 4.0, 10.0)],
               goal=(40, 0, 5))
    with pytest.raises(ScenarioError, match=r"polygon 'kiosk' lies inside obstacle 0: there is no face to photograph") as err:
        inspection_for(sc, {"targets": [{"polygon": "kiosk"}]})
    assert err.value.field == "inspect.targets[0]"
    flat = tmp_path / "flat.geojson"
    line = [[geo(30, 0)["lon"], geo(30, 0)["lat"]], [geo(32, 0)["lon"], geo(32, 0)["lat"]]]
    flat.write_text(json.dumps({"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"height": 5},
                    "geometry": {"type": "Polygon", "coordinates": [line + line[:1]]}}]}))
    with pytest.raises(ScenarioError) as err:
        inspection_for(scene(), None, files=[flat])
    assert str(err.value).startswith(str(flat)) and "\n" not in str(err.value)
