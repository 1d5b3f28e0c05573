"""The reference optimum against closed forms, random feasible paths and a brute-force grid search."""
from __future__ import annotations

import heapq
import math
import time

import numpy as np
import pytest

from mstlbo.world.frame import LocalFrame
from mstlbo.search.optimum import optimum
from mstlbo.cost.problem import check_path, segment_axis_distance
from mstlbo.world.scenario import load_scenario, scenario_from_dict

LAT0, LON0 = 12.1843, 109.1635


def make_scenario(obstacles, goal, box, start_alt=5.0, margin=0.5, band=(2.0, 20.0)):
    """A scenario from ENU metres about the start: obstacles (east, north, radius[, height]),
    goal (east, north, up), box (east_min, north_min, east_max, north_max)."""
    frame = LocalFrame(LAT0, LON0)

    def geo(e, n, u):
        lat, lon, alt = frame.to_geodetic(e, n, u)
        return {"lat": float(lat), "lon": float(lon), "alt": float(alt)}

    obs = []
    for o in obstacles:
        item = geo(o[0], o[1], 0.0)
        del item["alt"]
        item["radius"] = o[2]
        if len(o) > 3:
            item["height"] = o[3]
        obs.append(item)
    data = {
        "name": "test",
        "area": {"corner_a": geo(box[0], box[1], 0.0), "corner_b": geo(box[2], box[3], 0.0)},
        "altitude": {"min": band[0], "max": band[1]},
        "start": {"lat": LAT0, "lon": LON0, "alt": start_alt},
        "goal": geo(*goal),
        "obstacles": obs,
        "safety_margin": margin,
    }
    return scenario_from_dict(data, "test")


def straight(sc):
    return float(np.linalg.norm(sc.goal - sc.start))


def around_one_circle(a, r):
    """Start and goal at distance a either side of a circle of radius r, centre on their line:
    two tangents of length sqrt(a^2 - r^2); each tangent point is acos(r/a) from the direction to
    its end point, so the arc between them spans pi - 2 acos(r/a)."""
    return 2 * math.sqrt(a * a - r * r) + r * (math.pi - 2 * math.acos(r / a))


def assert_feasible(sc, path, tol=1e-6):
    f = check_path(sc, path, tolerance=tol)
    assert f.feasible, f.reasons[:3]
    assert f.min_clearance >= -tol
    np.testing.assert_allclose(path[0], sc.start, atol=1e-9)
    np.testing.assert_allclose(path[-1], sc.goal, atol=1e-9)


def polyline_length(path):
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


# ---------------------------------------------------------------- closed forms

def test_one_circle_on_the_line_closed_form():
    a, radius, margin = 8.0, 2.0, 0.5
    sc = make_scenario([(a, 0.0, radius)], (2 * a, 0.0, 5.0), (-3, -10, 2 * a + 3, 10), margin=margin)
    opt = optimum(sc)
    assert opt.exact
    assert opt.length == pytest.approx(around_one_circle(a, radius + margin), abs=1e-6)
    assert_feasible(sc, opt.path)
    # The polyline circumscribes the arc: a little longer than the analytic length, never shorter.
    assert opt.length <= polyline_length(opt.path) <= opt.length * (1 + 1e-3)


def test_altitude_change_adds_in_quadrature():
    a, r = 8.0, 2.5
    sc = make_scenario([(a, 0.0, 2.0)], (2 * a, 0.0, 14.0), (-3, -10, 2 * a + 3, 10), start_alt=3.0)
    dz = sc.goal[2] - sc.start[2]
    assert dz > 10
    opt = optimum(sc)
    assert opt.length == pytest.approx(math.hypot(around_one_circle(a, r), dz), abs=1e-6)
    assert_feasible(sc, opt.path)
    assert np.all(np.diff(opt.path[:, 2]) >= 0)  # linear climb, never above the goal


def test_disk_crossing_the_area_edge_forces_the_long_way():
    # Centre 0.5 m below the line: over the top is shorter, but the area's north edge (2 m) cuts
    # the disk (top at 2.5 m) so the path must pass south, spanning pi + 2 atan(0.05) of angle.
    r, d = 3.0, math.hypot(10.0, 0.5)
    short = 2 * math.sqrt(d * d - r * r) + r * (math.pi - 2 * math.atan(0.05) - 2 * math.acos(r / d))
    long = 2 * math.sqrt(d * d - r * r) + r * (math.pi + 2 * math.atan(0.05) - 2 * math.acos(r / d))
    open_sc = make_scenario([(10.0, -0.5, 2.5)], (20.0, 0.0, 5.0), (-2, -8, 22, 8))
    assert optimum(open_sc).length == pytest.approx(short, abs=1e-6)
    # Edge at 2 m: the northern tangent points (2.40 m up) are outside the area. Edge at 2.45 m:
    # they are inside, but the arc between them is not.
    for edge in (2.0, 2.45):
        cut_sc = make_scenario([(10.0, -0.5, 2.5)], (20.0, 0.0, 5.0), (-2, -8, 22, edge))
        opt = optimum(cut_sc)
        assert opt.length == pytest.approx(long, abs=1e-6)
        assert_feasible(cut_sc, opt.path)


@pytest.mark.parametrize("obstacles", [[], [(8.0, 4.0, 1.0)], [(8.0, -3.6, 3.0), (4.0, 3.0, 1.0)]])
def test_free_straight_line(obstacles):
    sc = make_scenario(obstacles, (16.0, 1.0, 7.0), (-3, -10, 19, 10))
    opt = optimum(sc)
    assert opt.exact
    assert opt.length == pytest.approx(straight(sc), abs=1e-9)
    assert_feasible(sc, opt.path)


def test_two_overlapping_circles():
    a = 8.0
    obstacles = [(a, 0.0, 2.0), (a + 2.5, 0.3, 1.8)]  # safe radii 2.5 and 2.3, 2.52 m apart
    box = (-3, -6, 2 * a + 5, 6)
    sc = make_scenario(obstacles, (2 * a + 2, 0.0, 5.0), box)
    opt = optimum(sc)
    # More than the single larger circle's detour: the second one pokes out on both sides.
    single = make_scenario(obstacles[:1], (2 * a + 2, 0.0, 5.0), box)
    assert opt.length >= optimum(single).length + 1e-3
    dense = densify(opt.path, 0.01)
    assert_feasible(sc, dense)
    assert polyline_length(opt.path) >= opt.length - 1e-9
    grid, _ = grid_shortest(sc, 0.1)
    assert opt.length - 1e-9 <= grid <= opt.length * 1.02


def densify(path, step):
    out = [path[:1]]
    for p, q in zip(path[:-1], path[1:]):
        n = max(1, math.ceil(np.linalg.norm(q - p) / step))
        out.append(p + (q - p) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)


def test_wall_of_disks_has_no_path():
    wall = [(6.0, n, 1.0) for n in np.arange(-12.0, 12.1, 2.0)]  # safe radius 1.5, 2 m apart
    sc = make_scenario(wall, (12.0, 0.0, 5.0), (-3, -10, 15, 10))
    with pytest.raises(ValueError, match="no collision-free path"):
        optimum(sc)


def test_overflyable_obstacle_gives_a_lower_bound():
    # A 4 m obstacle (ceiling 4.5 m) on the line in a band up to 20 m, start and goal at 3 m: it may be
    # overflown. Going over it climbs at least 1.5 m and comes down again, so no path is shorter than
    # the straight line with 3 m of altitude change in quadrature; the way round is longer still.
    sc = make_scenario([(8.0, 0.0, 2.0, 4.0)], (16.0, 0.0, 3.0), (-3, -10, 19, 10), start_alt=3.0)
    opt = optimum(sc)
    assert not opt.exact
    assert opt.length == pytest.approx(math.hypot(straight(sc), 3.0), abs=1e-9)
    # ... and it is a bound: the overflight climbing to 4.5 m at the safe range's edge, level across it
    # and down again is feasible and longer.
    over = np.array([[0, 0, 3.0], [5.5, 0, 4.5 + 1e-6], [10.5, 0, 4.5 + 1e-6], [16, 0, 3.0]])
    assert check_path(sc, over, tolerance=0.0).feasible
    assert opt.length < polyline_length(over) < around_one_circle(8.0, 2.5)
    # Off the line, or below a line at 5 m, it is never met: the lower bound is feasible, so exact.
    sc = make_scenario([(8.0, 5.0, 2.0, 4.0)], (16.0, 0.0, 3.0), (-3, -10, 19, 10), start_alt=3.0)
    assert optimum(sc).exact
    sc = make_scenario([(8.0, 0.0, 2.0, 4.0)], (16.0, 0.0, 5.0), (-3, -10, 19, 10))
    assert optimum(sc).exact
    # Tall enough that height + margin reaches z_max: it blocks like a pole.
    sc = make_scenario([(8.0, 0.0, 2.0, 19.5)], (16.0, 0.0, 5.0), (-3, -10, 19, 10))
    opt = optimum(sc)
    assert opt.exact and opt.length == pytest.approx(around_one_circle(8.0, 2.5), abs=1e-6)


def test_overflying_dearer_than_the_detour_is_exact():
    # A 14 m pole (ceiling 14.5 m) below the 20 m band top, on the line at 3 m: climbing over it
    # costs at least sqrt(16^2 + 23^2) = 28 m, going round 16.8 m. So the way round is the optimum,
    # although the pole could be overflown (before: reported as a lower bound, the straight line).
    sc = make_scenario([(8.0, 0.0, 2.0, 14.0)], (16.0, 0.0, 3.0), (-3, -10, 19, 10), start_alt=3.0)
    opt = optimum(sc)
    assert opt.exact
    assert opt.length == pytest.approx(around_one_circle(8.0, 2.5), abs=1e-6)
    assert_feasible(sc, opt.path)
    # Two low poles and a tall one: round all three, over the low pair, or over all three; the bound
    # is the least of the three candidates, each checked here by hand.
    obs = [(6.0, 0.0, 1.0, 3.5), (10.0, 0.2, 1.0, 4.0), (14.0, -0.1, 1.5, 16.0)]
    sc = make_scenario(obs, (20.0, 0.0, 3.0), (-3, -10, 23, 10), start_alt=3.0)
    opt = optimum(sc)
    assert opt.length <= math.hypot(straight(sc), 2 * (16.5 - 3.0)) + 1e-9
    assert opt.length >= math.hypot(straight(sc), 2 * (4.5 - 3.0)) - 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_bound_never_above_a_feasible_plan(seed):
    # Random scenes with overflyable poles: whatever the optimum reports, exact or a bound, no
    # feasible path the planner finds is shorter.
    from mstlbo.world.generate import random_scenario as random_scene
    from mstlbo.planning.plan import optimise

    sc = random_scene(300 + seed)
    opt = optimum(sc)
    problem, result = optimise(sc, seed=seed, max_fes=20_000)
    path = problem.paths(result.x)[0]
    assert np.isfinite(sc.heights).any()  # the scenes of interest: some poles can be overflown
    if check_path(sc, path).feasible:
        assert opt.length <= polyline_length(path) + 1e-9
    assert type(opt.exact) is bool  # plan.json and the benchmark's results are JSON
    if opt.exact:
        assert_feasible(sc, opt.path, tol=1e-6)


# ---------------------------------------------------------------- the built-in scenario

def test_builtin_scenario_is_feasible_fast_and_unbeaten():
    sc = load_scenario(None)
    t0 = time.perf_counter()
    opt = optimum(sc)
    assert time.perf_counter() - t0 < 0.5
    assert opt.exact
    assert_feasible(sc, opt.path)
    assert opt.length > straight(sc) + 1e-3  # the built-in line is blocked
    assert opt.length <= polyline_length(opt.path) <= opt.length * (1 + 1e-3)

    rng = np.random.default_rng(0)
    lengths = []
    for n in (1, 2, 3):  # random paths through n uniform waypoints: keep the feasible ones
        lengths.append(feasible_lengths(sc, rng.uniform(sc.lower, sc.upper, (20000, n, 3))))
    # Random detours near the optimum: a subset of its vertices, jittered by up to 1 m.
    idx = np.linspace(1, len(opt.path) - 2, 6).round().astype(int)
    jitter = rng.uniform(-1, 1, (20000, len(idx), 3)) * [1, 1, 0.2]
    way = np.clip(opt.path[idx] + jitter, sc.lower, sc.upper)
    lengths.append(feasible_lengths(sc, way))
    lengths = np.concatenate(lengths)
    assert len(lengths) > 1000  # enough of them actually tested
    assert lengths.min() >= opt.length - 1e-9
    assert lengths.min() <= opt.length * 1.01  # and the sample gets close: the check has teeth


def feasible_lengths(sc, way):
    """Lengths of the feasible start-waypoints-goal paths, (N, n, 3) waypoints."""
    n = len(way)
    p = np.concatenate([np.broadcast_to(sc.start, (n, 1, 3)), way, np.broadcast_to(sc.goal, (n, 1, 3))], axis=1)
    d = segment_axis_distance(p[:, :-1], p[:, 1:], sc.centers, sc.heights + sc.safety_margin)
    ok = np.all(d >= sc.safe_radii, axis=(1, 2))
    for path in p[ok][:20]:  # the vectorised test agrees with check_path
        assert check_path(sc, path, tolerance=0.0).feasible
    return np.linalg.norm(np.diff(p[ok], axis=1), axis=2).sum(axis=1)


# ---------------------------------------------------------------- brute force

# The 32 grid moves with |dx|, |dy| <= 3 in lowest terms: directions at most 18.4 deg apart, so a
# straight run costs at most 1/cos(9.2 deg) - 1 = 1.3 % more on the grid.
MOVES = np.array([(i, j) for i in range(-3, 4) for j in range(-3, 4) if math.gcd(i, j) == 1])


def grid_shortest(sc, h):
    """Dijkstra on a grid of spacing h anchored at the start; every move is checked exactly, so the
    grid path is feasible and its length an upper bound. None when the grid cannot reach the goal."""
    s, g = sc.start[:2], sc.goal[:2]
    lo = np.ceil((sc.lower[:2] - s) / h).astype(int)
    hi = np.floor((sc.upper[:2] - s) / h).astype(int)
    nx, ny = hi - lo + 1
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    xy = s + (np.stack([ii, jj], -1) + lo) * h  # (nx, ny, 2)
    z = np.zeros((nx, ny, 1))
    pts = np.concatenate([xy, z], -1)
    ceil = np.full(len(sc.obstacles), np.inf)
    nbrs = []  # per move: (valid (nx, ny), length)
    for dx, dy in MOVES:
        ti, tj = ii + dx, jj + dy
        inside = (ti >= 0) & (ti < nx) & (tj >= 0) & (tj < ny)
        q = pts[np.clip(ti, 0, nx - 1), np.clip(tj, 0, ny - 1)]
        d = segment_axis_distance(pts.reshape(-1, 3), q.reshape(-1, 3), sc.centers, ceil).reshape(nx, ny, -1)
        nbrs.append(inside & np.all(d >= sc.safe_radii, axis=-1))
    valid = np.stack(nbrs, -1)  # (nx, ny, 32)
    step = np.hypot(MOVES[:, 0], MOVES[:, 1]) * h
    src = tuple(-lo)
    dst = tuple(np.round((g - s) / h).astype(int) - lo)
    dist, prev = {src: 0.0}, {}
    heap = [(0.0, src)]
    while heap:
        d, u = heapq.heappop(heap)
        if u == dst:
            nodes = [u]
            while nodes[-1] != src:
                nodes.append(prev[nodes[-1]])
            path = np.array([pts[v] for v in nodes[::-1]])
            path[-1, :2] = g  # the goal sits within 1e-9 m of its node
            return d + float(np.linalg.norm(g - xy[dst])), path
        if d > dist[u]:
            continue
        for m in np.nonzero(valid[u])[0]:
            v = (u[0] + MOVES[m, 0], u[1] + MOVES[m, 1])
            nd = d + step[m]
            if nd < dist.get(v, math.inf):
                dist[v], prev[v] = nd, u
                heapq.heappush(heap, (nd, v))
    return None, None


def random_scenario(seed):
    """3-5 random poles near the line from start (0, 0) to goal (10, 1.6), blocking it; they
    often overlap and some cross the area's edge."""
    rng = np.random.default_rng(seed)
    goal = np.array([10.0, 1.6])
    perp = np.array([-goal[1], goal[0]]) / np.linalg.norm(goal)
    while True:
        obs = [(*(goal * rng.uniform(0.15, 0.85) + perp * rng.uniform(-1.5, 1.5)), rng.uniform(0.4, 1.3))
               for _ in range(rng.integers(3, 6))]
        sc = make_scenario(obs, (*goal, 5.0), (-1.5, -2.5, 11.5, 3.5), margin=0.3)
        ends = np.array([sc.start, sc.goal])
        clear = np.hypot(*(sc.centers[None] - ends[:, None, :2]).transpose(2, 0, 1)) > sc.safe_radii + 0.3
        if clear.all() and not check_path(sc, ends, tolerance=0.0).feasible:
            return sc


def shortcut(sc, path):
    """Greedy string-pulling: from each vertex jump to the farthest later one in free sight. The
    result is still feasible, and much closer to the optimum than the grid's zig-zag."""
    ceil = np.full(len(sc.obstacles), np.inf)
    out, i = [path[0]], 0
    while i < len(path) - 1:
        d = segment_axis_distance(np.broadcast_to(path[i], path[i + 1:].shape), path[i + 1:], sc.centers, ceil)
        free = np.nonzero(np.all(d >= sc.safe_radii, axis=1))[0]
        i += 1 + int(free.max())  # the next vertex is always in sight (a checked grid move)
        out.append(path[i])
    return np.array(out)


@pytest.mark.parametrize("seed", [3, 4, 5])  # 8, 4 and 3 overlapping pairs; 0, 1, 2 disks cut by the edge
def test_matches_a_fine_grid_search(seed):
    sc = random_scenario(seed)
    grid, path = grid_shortest(sc, 0.1)
    if grid is None:
        with pytest.raises(ValueError):
            optimum(sc)
        return
    opt = optimum(sc)
    assert_feasible(sc, opt.path)
    # Both grid paths are feasible, so never shorter than the optimum, and they come close.
    assert opt.length - 1e-9 <= grid <= opt.length * 1.02
    pulled = polyline_length(shortcut(sc, path))
    assert opt.length - 1e-9 <= pulled <= opt.length * 1.01


@pytest.mark.parametrize("method", ["auto", "indexed"])
@pytest.mark.parametrize("seed", range(0, 40, 4))
def test_bound_equals_the_least_over_every_candidate(seed, method):
    # The branch and bound skips candidates; it must give the least bound a plain loop over every
    # candidate ceiling gives (random scenes with some overflyable poles).
    from mstlbo.world.generate import random_scenario as random_scene
    from mstlbo.search.optimum import _shortest_among

    sc = random_scene(seed)
    ceil = sc.heights + sc.safety_margin
    blocking = ceil >= sc.z_max
    dz = sc.goal[2] - sc.start[2]
    least = math.inf
    for t in [-math.inf, *sorted(set(ceil[~blocking]))]:
        try:
            l2, _ = _shortest_among(sc, blocking | (ceil > t), np.zeros(0, bool))
        except ValueError:
            continue
        climb = abs(dz) if t == -math.inf else max(abs(dz), max(t - sc.start[2], 0) + max(t - sc.goal[2], 0))
        least = min(least, math.hypot(l2, climb))
    assert optimum(sc, method=method).length == pytest.approx(least, abs=1e-9)


# ---------------------------------------------------------------- at map scale: the indexed lazy search

def _scene(seed):
    """Random poles (a quarter overflyable), or poles and buildings (a third of these lower than the band)."""
    from mstlbo.world.generate import random_mixed_scenario_dict, random_scenario as random_scene

    if seed % 2:
        return random_scene(seed)
    return scenario_from_dict(random_mixed_scenario_dict(seed, poles=20, buildings=6), "mixed")


@pytest.mark.parametrize("seed", range(12))
def test_the_indexed_search_gives_the_dense_graphs_optimum(seed):
    """mstlbo.search.visibility (lazy A*, grid, culling, compiled) against the whole tangent graph in numpy:
    the same length, the same verdict, on maps of poles and buildings, some of them overflyable."""
    sc = _scene(seed)
    try:
        dense = optimum(sc, method="dense")
    except ValueError:
        with pytest.raises(ValueError):
            optimum(sc, method="indexed")
        return
    fast = optimum(sc, method="indexed")
    assert fast.length == pytest.approx(dense.length, abs=1e-9) and fast.exact == dense.exact
    if fast.exact:
        assert_feasible(sc, fast.path, tol=1e-6)


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_the_indexed_search_matches_a_fine_grid_search(seed):
    sc = random_scenario(seed)
    grid, path = grid_shortest(sc, 0.1)
    if grid is None:
        with pytest.raises(ValueError):
            optimum(sc, method="indexed")
        return
    opt = optimum(sc, method="indexed")
    assert_feasible(sc, opt.path)
    assert opt.length - 1e-9 <= grid <= opt.length * 1.02
    assert opt.length - 1e-9 <= polyline_length(shortcut(sc, path)) <= opt.length * 1.01


QUAD = 16  # segments a quarter circle of the brute force's boundaries


def sampled_visibility_shortest(sc):
    """A brute force apart from the tangent graph: Dijkstra over the visibility graph of points
    sampled on every safe range's boundary (shapely buffers circumscribing the circles, QUAD segments
    a quarter circle, pushed 1 mm out), every edge checked with shapely against their union.
    Feasible, so an upper bound, and within centimetres of the optimum.

    Only the edges Dijkstra would take are checked (those that shorten the way to a point not yet settled),
    when it would take them: the same edges in the same order as checking all of them first, the same length.
    An edge through a pole's safe circle itself (more than a micrometre inside: the buffer circumscribes it)
    crosses its buffer, so shapely is asked only about the others."""
    import shapely

    # Circumscribed (the chords touch the true circles): blocked covers every open safe range.
    out = 1.0 / math.cos(math.pi / (4 * QUAD))
    ranges = [shapely.Point(c).buffer(r * out, quad_segs=QUAD) for c, r in zip(sc.centers, sc.safe_radii)]
    ranges += [q.shape.buffer(sc.safety_margin * out, quad_segs=QUAD) for q in sc.polygons]
    blocked = shapely.union_all(ranges)
    shapely.prepare(blocked)
    box = shapely.box(*sc.lower[:2], *sc.upper[:2])
    pts = [sc.start[:2], sc.goal[:2]]
    for g in ranges:
        ring = np.asarray(g.buffer(1e-3, quad_segs=QUAD).exterior.coords)[:-1]
        pts += [p for p in ring if box.contains(shapely.Point(p)) and not blocked.contains(shapely.Point(p))]
    pts = np.array(pts)
    centers, inside = np.asarray(sc.centers, float)[:, :2], np.asarray(sc.safe_radii, float) - 1e-6
    n = len(pts)
    settled = np.zeros(n, bool)
    dist = np.full(n, np.inf)
    dist[0] = 0.0
    heap = [(0.0, 0)]
    while heap:
        d, u = heapq.heappop(heap)
        if u == 1:
            return d
        if d > dist[u]:
            continue
        settled[u] = True
        others = np.r_[0:u, u + 1:n]  # every other point, in index order (each edge drawn from its lower end)
        lo, hi = np.minimum(others, u), np.maximum(others, u)
        w = np.hypot(*(pts[lo] - pts[hi]).T)
        take = ~settled[others] & (d + w < dist[others])  # the edges that would shorten a way: only those are checked
        lo, hi, v, w = lo[take], hi[take], others[take], w[take]
        a, b = pts[lo], pts[hi]
        ab = b - a
        # each edge's point nearest each pole's centre: an edge nearer than the safe radius crosses the buffer
        s = np.einsum("ekj,ej->ek", centers[None] - a[:, None], ab) / np.maximum(np.einsum("ej,ej->e", ab, ab), 1e-300)[:, None]
        near = a[:, None] + np.clip(s, 0.0, 1.0)[..., None] * ab[:, None] - centers[None]
        maybe = ~(np.einsum("ekj,ekj->ek", near, near) < inside[None] ** 2).any(axis=1)
        lines = shapely.linestrings(np.stack([a[maybe], b[maybe]], axis=1))
        free = np.flatnonzero(maybe)[~shapely.intersects(lines, blocked) & shapely.within(lines, box)]
        for t, x in zip(v[free], w[free]):
            if d + x < dist[t]:
                dist[t] = d + x
                heapq.heappush(heap, (d + x, t))
    return None


@pytest.mark.parametrize("seed", [0, 2, 4])
def test_the_optimum_round_buildings_and_poles_against_a_sampled_brute_force(seed):
    """Tall buildings and poles (everything blocking, so the 2D optimum is the optimum): both the
    dense and the indexed search give it, and the brute force over sampled boundaries is a hair longer."""
    from mstlbo.world.generate import random_mixed_scenario_dict

    d = random_mixed_scenario_dict(seed, poles=6, buildings=4)
    for o in d["obstacles"]:
        o.pop("height", None)
    for q in d["polygons"]:
        q.pop("height", None)
    sc = scenario_from_dict(d, "mixed")
    brute = sampled_visibility_shortest(sc)
    for method in ("dense", "indexed"):
        opt = optimum(sc, method=method)
        assert opt.exact
        assert opt.length - 1e-9 <= brute <= opt.length * 1.002 + 0.05, method


# ---------------------------------------------------------------- the feasible 3D upper bound

def test_an_overflight_bound_comes_with_a_feasible_path_above_it():
    # The 4 m pole on the line (test_overflyable_obstacle_gives_a_lower_bound): the bound is the
    # straight line with the climb in quadrature; the upper bound climbs over the pole, feasibly.
    sc = make_scenario([(8.0, 0.0, 2.0, 4.0)], (16.0, 0.0, 3.0), (-3, -10, 19, 10), start_alt=3.0)
    opt = optimum(sc)
    assert not opt.exact and opt.upper is not None
    assert_feasible(sc, opt.upper_path)
    assert opt.upper == pytest.approx(polyline_length(opt.upper_path), abs=1e-9)
    assert opt.length < opt.upper < around_one_circle(8.0, 2.5)
    assert opt.upper_path[:, 2].max() == pytest.approx(4.5 + 1e-2, abs=1e-9)  # just above the ceiling


@pytest.mark.parametrize("seed", range(6))
def test_the_upper_bound_is_feasible_and_above_the_lower_one(seed):
    from mstlbo.world.generate import random_scenario as random_scene

    sc = random_scene(300 + seed)
    opt = optimum(sc)
    assert opt.upper is not None and opt.upper >= opt.length - 1e-9
    assert_feasible(sc, opt.upper_path, tol=1e-6)
    if opt.exact:  # the optimum itself, its polyline a hair longer (the arcs' chords)
        assert opt.upper == opt.length <= polyline_length(opt.upper_path) <= opt.length * (1 + 1e-3)
    else:  # the path found, measured as it is flown
        assert opt.upper == pytest.approx(polyline_length(opt.upper_path), rel=1e-9)


# ---------------------------------------------------------------- every level over one graph

def _mixed(seed, poles=20, buildings=6, alt=None):
    from mstlbo.world.generate import random_mixed_scenario_dict

    d = random_mixed_scenario_dict(seed, poles=poles, buildings=buildings)
    if alt is not None:  # start and goal high in the band (2-30 m): overflying the low obstacles pays
        d["start"]["alt"], d["goal"]["alt"] = alt
    return scenario_from_dict(d, "mixed")


def _levels(sc):
    m = sc.safety_margin
    pole_ceil = sc.heights + m
    prism_ceil = np.array([q.height + m for q in sc.polygons], float)
    blocking, prisms_blocking = pole_ceil >= sc.z_max, prism_ceil >= sc.z_max
    ts = [-math.inf, *sorted(set(pole_ceil[~blocking]) | set(prism_ceil[~prisms_blocking]))]
    return pole_ceil, prism_ceil, blocking, prisms_blocking, ts


@pytest.mark.parametrize("seed", range(10))
def test_one_graph_for_every_level_gives_each_levels_own_optimum(seed):
    """mstlbo.search.visibility.Levels searches the overflight levels over one lazily built graph (edges
    tagged with the highest ceiling they cross): at each level, in any order, the length (and the
    verdict) of the whole tangent graph built in numpy for the obstacles kept at that level alone."""
    from mstlbo.search.optimum import _searcher, _shortest_among

    sc = _mixed(seed)
    pole_ceil, prism_ceil, blocking, prisms_blocking, ts = _levels(sc)
    search = _searcher(sc, pole_ceil, prism_ceil, blocking, prisms_blocking, ts[-1], method="indexed")
    # Falling levels (as the branch and bound asks), then in a random order.
    order = [*range(len(ts) - 1, -1, -1), *np.random.default_rng(seed).permutation(len(ts))]
    assert len(ts) > 2  # the scenes of interest: several levels
    for k in order:
        try:
            dense, _ = _shortest_among(sc, blocking | (pole_ceil > ts[k]), prisms_blocking | (prism_ceil > ts[k]), "dense")
        except ValueError:
            with pytest.raises(ValueError):
                search(ts[k])
            continue
        length, pieces = search(ts[k])
        assert length == pytest.approx(dense, abs=1e-9), (k, ts[k])
        # The pieces are the path: their lengths add up to it, and they join end to end.
        ends = [p[2] if p[0] == "seg" else p[1] + p[2] * np.array([math.cos(p[3] + p[4]), math.sin(p[3] + p[4])]) for p in pieces]
        begins = [p[1] if p[0] == "seg" else p[1] + p[2] * np.array([math.cos(p[3]), math.sin(p[3])]) for p in pieces]
        np.testing.assert_allclose(np.array(ends[:-1]), np.array(begins[1:]), atol=1e-6)
        total = sum(float(np.hypot(*(p[2] - p[1]))) if p[0] == "seg" else abs(p[2] * p[4]) for p in pieces)
        assert total == pytest.approx(length, abs=1e-6)


@pytest.mark.parametrize("method", ["dense", "indexed"])
@pytest.mark.parametrize("seed", [0, 1, 3, 6, 8])  # the optimum an overflight's bound but for 8; 2-3 searches each
def test_the_plateaus_branch_and_bound_gives_the_least_bound_on_maps_of_poles_and_buildings(seed, method):
    # As test_bound_equals_the_least_over_every_candidate, on scenes with overflyable buildings too,
    # and with the indexed search (one graph for every level).
    from mstlbo.search.optimum import _shortest_among

    sc = _mixed(seed, poles=30, buildings=8, alt=(18.0, 16.0))
    pole_ceil, prism_ceil, blocking, prisms_blocking, ts = _levels(sc)
    dz = sc.goal[2] - sc.start[2]
    least = math.inf
    for t in ts:
        try:
            l2, _ = _shortest_among(sc, blocking | (pole_ceil > t), prisms_blocking | (prism_ceil > t), "dense")
        except ValueError:
            continue
        climb = abs(dz) if t == -math.inf else max(abs(dz), max(t - sc.start[2], 0) + max(t - sc.goal[2], 0))
        least = min(least, math.hypot(l2, climb))
    opt = optimum(sc, method=method)
    # (or the fast path: the blocking obstacles' own 2D optimum passes beside or above the others, exact)
    assert opt.length == pytest.approx(least, abs=1e-9) or (opt.exact and opt.length <= least + 1e-9)
