"""Polygon obstacles (prisms): the cost's distance against shapely, the penalty's shape, the
geometric check, the exact optimum against a closed form and a brute force, mixed scenes."""
from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
import shapely

from mstlbo.cost import polygons
from mstlbo.world.generate import random_mixed_scenario_dict
from mstlbo.search.optimum import optimum
from mstlbo.cost.polygons import clip_below, polygon_arrays, polygon_penalty, segment_prism_sd
from mstlbo.cost.problem import PathProblem, check_path
from mstlbo.world.scenario import ScenarioError, scenario_from_dict
from scenario_factory import enu_dict, geo

L_SHAPE = [(10, -5), (20, -5), (20, 2), (15, 2), (15, 6), (10, 6)]
WALL = [(30, -8), (30.3, -8), (30.3, 8), (30, 8)]


def prism(xy, height=None, name=None):
    item = {"outline": [geo(e, n) for e, n in xy]}
    if height is not None:
        item["height"] = height
    if name:
        item["name"] = name
    return item


def scene(polys, obstacles=(), goal=(40, 0, 5), box=((-10, -20), (50, 20)), margin=1.0, waypoints=1, band=(2.0, 20.0)):
    d = enu_dict(goal=goal, box=box, margin=margin, obstacles=obstacles, waypoints=waypoints, band=band)
    d["polygons"] = polys
    return scenario_from_dict(d, "test")


def test_signed_distance_agrees_with_shapely():
    sc = scene([prism(L_SHAPE, 12.0), prism(WALL)])
    arr = polygon_arrays(sc)
    rng = np.random.default_rng(1)
    a = rng.uniform([-5, -15, 2], [45, 15, 20], (3000, 3))
    b = a + rng.normal(0, 6, (3000, 3))
    sd = segment_prism_sd(a, b, arr)
    lo, hi, empty = clip_below(a, b, arr.ceilings)
    entered = 0
    for i in range(len(a)):
        for k, q in enumerate(sc.polygons):
            if empty[i, k]:
                assert math.isinf(sd[i, k])
                continue
            p0 = a[i, :2] + lo[i, k] * (b[i, :2] - a[i, :2])
            p1 = a[i, :2] + hi[i, k] * (b[i, :2] - a[i, :2])
            line = shapely.LineString([p0, p1])
            if line.intersects(q.shape):
                entered += 1
                assert sd[i, k] <= 1e-12
                # the sampled depth never exceeds the true deepest point (the inradius)
                assert -sd[i, k] <= arr.rho[k] - sc.safety_margin + 1e-9
            else:
                assert sd[i, k] == pytest.approx(line.distance(q.shape), abs=1e-9)
    assert entered > 100  # the sample does test the inside


@pytest.mark.skipif(not polygons.AVAILABLE, reason="numba not installed")
@pytest.mark.parametrize("model", ["segment", "paper"])
def test_compiled_penalty_equals_the_numpy_reference(model):
    sc = scenario_from_dict(random_mixed_scenario_dict(3), "mixed")
    pr = PathProblem(sc, collision=model)
    rng = np.random.default_rng(2)
    x = rng.uniform(pr.lower, pr.upper, (200, pr.dim))
    p = pr.paths(x)
    ref = polygon_penalty(p[:, :-1], p[:, 1:], pr._prisms, model)
    got = polygons.polygon_penalty_x(x, sc.start, sc.goal, pr._prisms, model)
    assert np.mean(ref > 0) > 0.5  # most random paths do meet a prism
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)


def test_penalty_grows_all_the_way_in_and_is_continuous_at_the_edge():
    # A 20 m x 10 m block, margin 1; a segment across it, moved from 3 m south of it to its middle.
    block = [(10, -10), (30, -10), (30, 0), (10, 0)]
    sc = scene([prism(block)], goal=(40, 10, 5), box=((-10, -30), (50, 30)))
    arr = polygon_arrays(sc)
    ys = np.linspace(-13.0, -5.0, 161)
    a = np.stack([np.full_like(ys, 5.0), ys, np.full_like(ys, 5.0)], 1)
    b = a + [30.0, 0.0, 0.0]
    pen = polygon_penalty(a[:, None], b[:, None], arr)
    assert np.all(pen[ys < -11.0 - 1e-9] == 0)  # beyond the margin
    assert np.all(np.diff(pen[ys >= -11.0]) > 0)  # strictly growing: a gradient inside too
    assert np.max(np.abs(np.diff(pen))) < 0.01  # no jump at the edge (steps of 5 cm)
    assert pen[-1] == pytest.approx(1.0, abs=1e-9)  # 1 at the deepest point, like a pole's axis


def test_thin_wall_crossing_costs_more_than_going_round():
    sc = scene([prism(WALL)], goal=(40, 0, 5))
    pr = PathProblem(sc)
    through = pr.cost(np.array([[20.0, 0.0, 5.0]]))[0]
    round_ = pr.cost(np.array([[30.15, 10.5, 5.0]]))[0]
    assert check_path(sc, pr.paths([[30.15, 10.5, 5.0]])[0]).feasible
    assert not check_path(sc, pr.paths([[20.0, 0.0, 5.0]])[0]).feasible
    assert through > round_


def test_check_path_names_the_polygon_and_respects_its_height():
    sc = scene([prism(L_SHAPE, 12.0, "hall")], goal=(30, 0, 5))
    low = np.array([sc.start, [15, 0, 5], sc.goal])
    f = check_path(sc, low)
    assert not f.feasible and "polygon 'hall'" in f.reasons[0] and f.min_clearance < -1
    high = np.array([sc.start, [5, 0, 14], [25, 0, 14], sc.goal])  # over the roof, 2 m above ceiling
    assert check_path(sc, high).feasible
    grazing = np.array([sc.start, [5, 0, 12.5], [25, 0, 12.5], sc.goal])  # below height + margin
    assert not check_path(sc, grazing).feasible


BAD_POLYGONS = [
    ("polygons[0].outline", lambda d: d["polygons"][0].update(outline=[geo(0, 5), geo(5, 5)])),
    ("polygons[0].outline", lambda d: d["polygons"][0].update(outline=[geo(*p) for p in [(10, 5), (15, 10), (15, 5), (10, 10)]])),
    ("polygons[0].height", lambda d: d["polygons"][0].update(height=0)),
    ("polygons[0].outline[1].lat", lambda d: d["polygons"][0]["outline"][1].update(lat="x")),
    ("start", lambda d: d["polygons"][0].update(outline=[geo(*p) for p in [(-1, -1), (3, -1), (3, 3), (-1, 3)]])),
    ("goal", lambda d: d["polygons"][0].update(outline=[geo(*p) for p in [(19.5, -1), (25, -1), (25, 3)]])),
    ("safety_margin", lambda d: d.update(safety_margin=0.0)),
]


@pytest.mark.parametrize("field, change", BAD_POLYGONS)
def test_bad_polygons_are_refused_naming_the_field(field, change):
    d = enu_dict(obstacles=[])
    d["polygons"] = [prism([(8, -3), (12, -3), (12, 3), (8, 3)], 10.0)]
    change(d)
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(d, "f.json")
    assert err.value.field == field and "\n" not in str(err.value) and str(err.value).startswith("f.json: ")


def test_of_several_bad_polygons_the_first_fault_in_their_order_is_said():
    """The footprints are read first and tested all at once (scenario._prisms): the fault said is still the first one
    met one by one, an outline's own before its height's, an earlier polygon's shape before a later one's fields."""
    crossed = [geo(*p) for p in [(10, 5), (15, 10), (15, 5), (10, 10)]]
    cases = [
        ([{"outline": crossed, "height": 0}], "polygons[0].outline"),  # its shape before its height
        ([{"outline": crossed}, {"outline": "x"}], "polygons[0].outline"),  # an earlier shape before a later read
        ([{"height": 0}, {"outline": crossed}], "polygons[0].height"),  # an earlier height before a later shape
        ([{}, {"outline": [geo(0, 5), geo(5, 5)]}, {"outline": crossed}], "polygons[1].outline"),
    ]
    for changes, field in cases:
        d = enu_dict(obstacles=[])
        d["polygons"] = [prism([(8, -3), (12, -3), (12, 3), (8, 3)], 10.0) for _ in changes]
        for q, change in zip(d["polygons"], changes):
            q.update(change)
        with pytest.raises(ScenarioError) as err:
            scenario_from_dict(d, "f.json")
        assert err.value.field == field, (changes, str(err.value))


# ---------------------------------------------------------------- the exact optimum

def test_square_on_the_line_closed_form():
    # Square side 4 centred on the line, margin 1: tangent from the start to the corner circle at
    # (8, 2), its arc up to the top offset edge y = 3, 4 m along it, and the mirror image.
    sc = scene([prism([(8, -2), (12, -2), (12, 2), (8, 2)])], goal=(20, 0, 5), box=((-5, -15), (25, 15)))
    c = math.hypot(8, 2)
    tangent = math.sqrt(c * c - 1)
    arc = math.atan2(2, 8) + math.asin(1 / c)  # the tangent's direction = the arc's span
    opt = optimum(sc)
    assert opt.exact
    assert opt.length == pytest.approx(2 * tangent + 2 * arc + 4, abs=1e-9)
    assert check_path(sc, opt.path, tolerance=1e-6).feasible


def brute_force(sc, quad_segs=24):
    """Independent of mstlbo.search.optimum: the shortest path through the vertices of shapely's buffers
    of every footprint and pole (vertices on the true safe boundary, so the polygonal buffers lie
    inside the true safe ranges by < margin (1 - cos(pi / (4 quad_segs)))), every edge checked by
    shapely against the buffers shrunk by that much."""
    m = sc.safety_margin
    shapes = [q.shape.buffer(m, quad_segs=quad_segs) for q in sc.polygons]
    shapes += [shapely.Point(o.east, o.north).buffer(o.radius + m, quad_segs=quad_segs) for o in sc.obstacles]
    sag = (m + max([o.radius for o in sc.obstacles], default=0)) * (1 - math.cos(math.pi / (4 * quad_segs))) + 1e-6
    blocked = shapely.union_all(shapes).buffer(-sag)
    box = shapely.box(*sc.lower[:2], *sc.upper[:2])
    nodes = [sc.start[:2], sc.goal[:2]]
    for s in shapes:
        nodes.extend(np.asarray(s.exterior.coords)[:-1])
    nodes = np.array([p for p in nodes if box.buffer(1e-9).contains(shapely.Point(p))])
    i, j = np.triu_indices(len(nodes), 1)
    lines = shapely.linestrings(np.stack([nodes[i], nodes[j]], 1))
    ok = ~shapely.intersects(lines, blocked)
    adj = [[] for _ in nodes]
    for a, b in zip(i[ok], j[ok]):
        w = float(np.hypot(*(nodes[a] - nodes[b])))
        adj[a].append((b, w))
        adj[b].append((a, w))
    dist = {0: 0.0}
    heap = [(0.0, 0)]
    while heap:
        d, u = heapq.heappop(heap)
        if u == 1:
            return math.hypot(d, sc.goal[2] - sc.start[2])
        if d > dist[u]:
            continue
        for v, w in adj[u]:
            if d + w < dist.get(v, math.inf):
                dist[v] = d + w
                heapq.heappush(heap, (d + w, v))
    return None


def random_small_scene(seed):
    """2-3 random rotated rectangles or L shapes and 0-2 poles across the line from (0, 0) to
    (30, 3), touching each other at times; margin 0.7."""
    rng = np.random.default_rng(seed)
    while True:
        polys = []
        for _ in range(rng.integers(2, 4)):
            c = np.array([rng.uniform(7, 23), rng.uniform(-3, 5)])
            a, b = rng.uniform(2, 8), rng.uniform(1, 5)
            local = np.array([(-a, -b), (a, -b), (a, 0), (0, 0), (0, b), (-a, b)] if rng.random() < 0.4
                             else [(-a, -b), (a, -b), (a, b), (-a, b)]) / 2
            t = rng.uniform(0, np.pi)
            xy = local @ np.array([[np.cos(t), np.sin(t)], [-np.sin(t), np.cos(t)]]) + c
            polys.append(prism(xy.tolist()))
        poles = [(rng.uniform(5, 25), rng.uniform(-3, 5), rng.uniform(0.5, 1.5)) for _ in range(rng.integers(0, 3))]
        try:
            sc = scene(polys, obstacles=poles, goal=(30, 3, 5), box=((-3, -10), (33, 12)), margin=0.7)
        except ScenarioError:
            continue  # an obstacle over the start or goal
        if not check_path(sc, np.array([sc.start, sc.goal])).feasible:
            return sc


@pytest.mark.parametrize("seed", range(5))
def test_optimum_matches_a_brute_force_to_a_tenth_of_a_percent(seed):
    sc = random_small_scene(seed)
    brute = brute_force(sc)
    if brute is None:
        with pytest.raises(ValueError):
            optimum(sc)
        return
    opt = optimum(sc)
    assert opt.exact
    assert abs(opt.length - brute) <= 1e-3 * opt.length, (opt.length, brute)
    assert check_path(sc, opt.path, tolerance=1e-6).feasible


def test_overflyable_prism_gives_a_lower_bound():
    low = [(8, -3), (12, -3), (12, 3), (8, 3)]
    sc = scene([prism(low, 4.0)], goal=(20, 0, 3), box=((-5, -15), (25, 15)), band=(2.0, 20.0))
    opt = optimum(sc)
    assert not opt.exact and opt.length == pytest.approx(math.hypot(20, 2), abs=1e-9)
    sc = scene([prism(low, 4.0)], goal=(20, 0, 6), box=((-5, -15), (25, 15)))
    assert optimum(sc).exact  # at 5-6 m the straight line passes over the 4 m roof (+1 m margin)


# ---------------------------------------------------------------- mixed scenes end to end

def independent_check(sc, path):
    """shapely, not mstlbo: every segment below each obstacle's height + margin keeps the margin. (A shape
    whose bounding box is at least the margin from the segment's cannot be nearer than that: not sampled.)"""
    m = sc.safety_margin
    path = np.asarray(path, float)
    shapes = [(o_.shape, o_.height) for o_ in sc.polygons] + [
        (shapely.Point(o.east, o.north).buffer(o.radius, quad_segs=256), o.height) for o in sc.obstacles]
    for p, q in zip(path[:-1], path[1:]):
        lo, hi = np.minimum(p[:2], q[:2]), np.maximum(p[:2], q[:2])
        for shape, height in shapes:
            ceil = height + m
            if min(p[2], q[2]) > ceil:
                continue
            x0, y0, x1, y1 = shape.bounds
            if math.hypot(max(x0 - hi[0], lo[0] - x1, 0.0), max(y0 - hi[1], lo[1] - y1, 0.0)) >= m:
                continue
            t = np.linspace(0, 1, 2001)
            pts = p + t[:, None] * (q - p)
            below = pts[pts[:, 2] <= ceil]
            if len(below) == 0:
                continue
            d = shapely.distance(shapely.points(below[:, :2]), shape)
            if d.min() < m - 2e-3:  # the sampled arcs of 256 segments cut in by < 1e-4 m
                return False
    return True


@pytest.mark.slow
def test_forty_poles_and_ten_buildings_plan_feasibly():
    from mstlbo.planning.plan import PlanOptions, plan_scenario

    sc = scenario_from_dict(random_mixed_scenario_dict(0), "mixed-0")
    assert len(sc.obstacles) == 40 and len(sc.polygons) == 10
    planned = plan_scenario(sc, PlanOptions(seed=1, restarts=1, allowance=0.0))
    doc, result = planned.document, planned.result
    assert result.feasible and doc["feasible"]
    assert independent_check(sc, result.path)
    assert doc["optimum"]["length"] <= doc["cost"]["length"]


def test_arc_to_segment_distance_is_exact():
    from mstlbo.search.optimum import arc_edge_distance

    rng = np.random.default_rng(4)
    for _ in range(300):
        ctr, r = rng.uniform(-3, 3, 2), rng.uniform(0.3, 3)
        t0, dt = rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi)
        e0, e1 = rng.uniform(-6, 6, (5, 2)), rng.uniform(-6, 6, (5, 2))
        got = arc_edge_distance(ctr, r, t0, dt, e0, e1)
        th = t0 + np.linspace(0, dt, 20001)
        arc = shapely.LineString(ctr + r * np.column_stack([np.cos(th), np.sin(th)]))
        want = shapely.distance(arc, shapely.linestrings(np.stack([e0, e1], 1)))
        # the dense polyline is within r (1 - cos(dt / 40000)) < 1e-7 m of the arc
        np.testing.assert_allclose(got, want, atol=1e-6)


def test_the_convex_corners_of_all_footprints_at_once_are_each_one_s():
    """convex_corners_each (the reference search's circles, worked for every footprint at once): the same arrays as
    convex_corners one by one, reflex and straight vertices left out, and the footprints' triangles (the search's
    culling horizon, its parts' coordinates taken at once) as the loop over the parts took them."""
    import numpy as np
    import shapely

    from mstlbo.cost.polygons import convex_corners, convex_corners_each
    from mstlbo.search.visibility import _triangles
    from mstlbo.world.generate import street_grid_dict
    from mstlbo.world.scenario import scenario_from_dict

    prisms = scenario_from_dict(street_grid_dict(250, 4)).polygons
    assert len(prisms) > 10
    each = convex_corners_each(prisms)
    assert len(each) == len(prisms) and convex_corners_each([]) == []
    for q, got in zip(prisms, each):
        assert np.array_equal(got, convex_corners(q))
    rings = [np.asarray(q.xy, float) for q in prisms]
    tri, _, _ = _triangles(rings)
    loop = [np.asarray(t.exterior.coords)[:3] for t in
            shapely.get_parts(shapely.constrained_delaunay_triangles([shapely.Polygon(r) for r in rings]))]
    assert np.array_equal(tri, np.array(loop, float))
