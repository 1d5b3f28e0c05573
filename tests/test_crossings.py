"""What the branch and bound measures of each level's path, measured faster and the same (issue 33): the ceilings its
segments cross (mstlbo.search.optimum.segment_ceilings, poles measured only against the segments near them, found by
runs of segments) against every segment and every pole measured; the scene's geometry digest kept per scenario object;
the polish's feasibility-first problem sharing its twin's arrays. A town from the project's generator with a seed used
nowhere else (4470)."""
import gc
import math
from dataclasses import replace

import numpy as np
import pytest

from mstlbo.cost.problem import PathProblem, segment_axis_distance
from mstlbo.planning.plan import with_allowance
from mstlbo.search import optimum
from mstlbo.world.generate import street_grid_dict
from mstlbo.world.scenario import scenario_from_dict


@pytest.fixture(scope="module")
def town():
    return with_allowance(scenario_from_dict(street_grid_dict(400, 4470), "town-4470"), 0.5)


def every_pair(path, scenario, t):
    """segment_ceilings' poles the slow way: every segment against every pole of a ceiling up to t (the prisms as
    segment_ceilings itself measures them: this town's buildings are all taller than the band)."""
    m = scenario.safety_margin
    poles = np.nonzero(scenario.heights + m <= t)[0]
    out = np.full(len(path) - 1, -math.inf)
    if len(poles):
        flat = np.column_stack([path[:, :2], np.zeros(len(path))])
        d = segment_axis_distance(flat[:-1], flat[1:], scenario.centers[poles], np.full(len(poles), np.inf))
        hit = d < scenario.safe_radii[poles] + optimum.OVERFLY_CLEARANCE
        out = np.where(hit, (scenario.heights[poles] + m)[None], -math.inf).max(axis=1)
    return out


def test_the_crossed_ceilings_are_those_of_every_pair(town):
    assert all(q.height + town.safety_margin >= town.z_max for q in town.polygons)
    rng = np.random.default_rng(4470)
    levels = optimum._levels(town)
    lo, hi = town.lower[:2], town.upper[:2]
    crossed = 0
    for k in range(12):
        if k % 3 == 0:  # across the town, densified as the branch and bound's paths are (a few thousand segments)
            xy = lo + rng.random((int(rng.integers(2, 8)), 2)) * (hi - lo)
        else:  # a few metres round a tree: segments grazing its safe range, short paths (down to one segment)
            xy = town.centers[rng.integers(len(town.centers))] + rng.normal(0.0, 3.0, (int(rng.integers(2, 6)), 2))
        path = np.column_stack([xy, np.zeros(len(xy))])
        if k % 3 == 0:
            path = optimum._densified(path)
        for t in (levels[-1], levels[len(levels) // 2], levels[1]):
            got = optimum.segment_ceilings(path, town, t)
            np.testing.assert_array_equal(got, every_pair(path, town, t))
            crossed += int(np.isfinite(got).sum())
        near = optimum._near_path(path, town.centers, town.safe_radii + optimum.OVERFLY_CLEARANCE)
        reach = float((town.safe_radii + optimum.OVERFLY_CLEARANCE).max())
        flat = np.column_stack([path[:, :2], np.zeros(len(path))])
        d = segment_axis_distance(flat[:-1], flat[1:], town.centers, np.full(len(town.centers), np.inf)).min(axis=0)
        np.testing.assert_array_equal(near, np.nonzero(d <= reach)[0])
    assert crossed > 50  # the paths did cross trees that can be flown over


def test_the_geometry_digest_is_kept_per_scenario_and_dropped_with_it(town):
    key = optimum.geometry_key(town)
    assert optimum.geometry_key(town) is key and optimum._digest(town) == key
    other = replace(town, safety_margin=town.safety_margin + 0.25)
    assert optimum.geometry_key(other) != key
    assert optimum.geometry_key(replace(town, n_waypoints=town.n_waypoints + 1)) == key  # not the waypoint count
    gone = id(other)
    del other
    gc.collect()
    assert gone not in optimum._KEYS


def test_the_feasibility_first_twin_is_what_replace_gives(town):
    p = PathProblem(town)
    twin, rebuilt = p.feasibility_first_twin(), replace(p, feasibility_first=True)
    assert twin.feasibility_first and not p.feasibility_first and twin.feasibility_first_twin() is twin
    assert twin._prisms is p._prisms and twin._pole_grid is p._pole_grid  # shared, not built again
    x = np.random.default_rng(4470).uniform(p.lower, p.upper, (64, p.dim))
    f, v = twin.evaluate(x)
    g, w = rebuilt.evaluate(x)
    np.testing.assert_array_equal(f, g)
    np.testing.assert_array_equal(v, w)
    assert (v > 0).any()
    np.testing.assert_array_equal(p.evaluate(x)[0][v == 0], f[v == 0])


def test_the_corner_edges_found_at_once_are_those_found_footprint_by_footprint(town):
    """visibility._corner_edges over every footprint's vertices at once against the loop over footprints it replaced:
    each convex corner's edge into it and out of it."""
    from mstlbo.cost.polygons import convex_corners_each
    from mstlbo.search import visibility

    rings = [np.asarray(q.xy, float) for q in town.polygons]
    rings.append(rings[0][::-1].copy())  # a clockwise one: its corners are not the convex corners given
    for given, found in ((rings[:-1], True), (rings, False)):
        corners = np.concatenate(convex_corners_each(town.polygons))
        sizes = np.array([len(w) for w in given])
        pe0 = np.cumsum(sizes) - sizes
        n_circ = 7 + len(corners) + 2
        around = visibility._ring_neighbours(pe0, pe0 + sizes)
        prev, nxt = visibility._corner_edges(corners, np.concatenate(given), around, n_circ, 7)
        want_prev, want_next = np.full(n_circ, -1), np.full(n_circ, -1)
        k = 7
        for w, xy in enumerate(given):
            u, v = xy - np.roll(xy, 1, axis=0), np.roll(xy, -1, axis=0) - xy
            for i in np.nonzero(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0] > 1e-12)[0]:
                if k < 7 + len(corners):
                    want_prev[k], want_next[k] = pe0[w] + (i - 1) % len(xy), pe0[w] + i
                k += 1
        if found:
            np.testing.assert_array_equal(prev, want_prev)
            np.testing.assert_array_equal(nxt, want_next)
            assert (prev[7:7 + len(corners)] >= 0).all()
        else:
            assert (prev == -1).all() and (nxt == -1).all()
