"""The indexed search's expansion at the top level with A*'s floor, and its bearing sectors (mstlbo.search.visibility,
issue 33): an exact search at the graph's top level bounds the distance to a circle it expands (or one not expanded
yet) by the popped node's distance plus heuristic, so within a finite bound it makes fewer tangents; every level's
answer stays the one a graph without the floor gives. Maps from the project's generators with seeds used nowhere
else (4430-4437)."""
import math

import numpy as np
import pytest

from mstlbo.search import optimum as om
from mstlbo.search import visibility
from mstlbo.world.generate import random_mixed_scenario_dict
from mstlbo.world.scenario import scenario_from_dict


def _graph(sc, bound, floor=True):
    pole_ceil, prism_ceil = om._ceilings(sc)
    blocking, prisms_blocking = pole_ceil >= sc.z_max, prism_ceil >= sc.z_max
    ts = om._levels(sc)
    graph = om._searcher(sc, pole_ceil, prism_ceil, blocking, prisms_blocking, ts[-1], method="indexed", bound=bound).__self__
    if not floor:
        graph._top = math.inf  # no search is at the top level then: the floor is never used
    return graph, ts


def _answer(graph, t):
    try:
        return graph.search(t)[0]
    except ValueError:
        return None


@pytest.mark.parametrize("seed", range(4430, 4438))
def test_the_floor_makes_fewer_tangents_and_every_level_the_same_answer(seed):
    """Within a bound just above the way round (where the floor matters most) and a loose one: the top level first,
    then every other level on the graph the top's search left, as the branch and bound asks them."""
    sc = scenario_from_dict(random_mixed_scenario_dict(seed, poles=40, buildings=12), "mixed")
    straight = float(np.hypot(*(sc.goal[:2] - sc.start[:2])))
    top = _graph(sc, math.inf)[0].search(om._levels(sc)[-1])[0]
    for bound in (top * 1.001 + 0.01, 1.3 * straight + 20.0):
        floored, ts = _graph(sc, bound)
        plain, _ = _graph(sc, bound, floor=False)
        for t in (ts[-1], *ts[-2::-1]):
            a, b = _answer(floored, t), _answer(plain, t)
            assert (a is None) == (b is None), (seed, bound, t)
            if a is not None:
                assert a == pytest.approx(b, abs=1e-9), (seed, bound, t)
            if t == ts[-1]:
                assert floored.counts[4] <= plain.counts[4]  # tangents tested: never more


def test_each_bearing_falls_in_the_bins_of_its_sector():
    """_sector_bins holds, for the sector of any bearing's diamond angle, the horizon bin the bearing itself is in:
    the axes, the diagonals, the bins' edges and random vectors of every size."""
    sectors = np.asarray(visibility._sector_bins())
    rng = np.random.default_rng(4430)
    angles = np.concatenate([np.arange(visibility.BINS) * (2 * math.pi / visibility.BINS),
                             np.arange(8) * (math.pi / 4), rng.uniform(0.0, 2 * math.pi, 3000)])
    scales = 10.0 ** rng.uniform(-6, 4, len(angles))
    for th, s in zip(angles, scales):
        for x, y in ((s * math.cos(th), s * math.sin(th)), (s * round(math.cos(th)), s * round(math.sin(th)))):
            if x == 0.0 and y == 0.0:
                continue
            bearing = math.atan2(y, x)
            bearing += 2 * math.pi if bearing < 0.0 else 0.0
            k = min(int(bearing * (visibility.BINS / (2 * math.pi))), visibility.BINS - 1)
            p = visibility._diamond(x, y)
            assert 0.0 <= p < 4.0
            j = min(int(p * (visibility.SECTORS / 4.0)), visibility.SECTORS - 1)
            assert k in {b % visibility.BINS for b in range(sectors[j, 0], sectors[j, 1] + 1)}, (x, y)


def test_the_horizon_passes_over_only_the_cells_that_close_nothing_and_is_the_same_bin_for_bin():
    """_horizon passes over a cell whose occluders can close no bin nearer than it is (_occluder_bounds): round circles
    all over a street-grid town (seed 4438, used nowhere else), at both shrinks an expansion uses, the horizon is the
    one taken over every cell, bin for bin; and the bounds hold every occluder listed in its cell."""
    from mstlbo.planning.plan import with_allowance
    from mstlbo.world.generate import street_grid_dict

    sc = with_allowance(scenario_from_dict(street_grid_dict(150, 4438), "town-4438"), 0.5)
    graph, _ = _graph(sc, math.inf)
    ccx, ccy, ccr, _ = graph._circles
    (dx, dy, dr, _, _, _, _, _, _, margin, _, _, _, _, grid, tri, tri_in, tri_rho, ostart, oitems, obound) = graph._head[:21]
    g0x, g0y, cs, ny = grid[0], grid[1], grid[2], grid[4]
    for cell in range(len(ostart) - 1):
        centre = np.array([g0x + (cell // ny + 0.5) * cs, g0y + (cell % ny + 0.5) * cs])
        for k in oitems[ostart[cell]:ostart[cell + 1]]:
            if k < len(dr):
                points, centre_k = np.array([[dx[k], dy[k]]]), np.array([dx[k], dy[k]])
                reach = np.hypot(*(centre_k - centre)) + dr[k]
            else:
                points, centre_k = tri[k - len(dr)], tri_in[k - len(dr)]
                reach = np.hypot(*(points - centre).T).max()
            assert np.hypot(*(centre_k - centre)) <= obound[cell, 0] + 1e-9
            assert reach <= obound[cell, 1] + 1e-9
    never = np.column_stack([obound[:, 0], np.full(len(obound), np.inf)])  # no cone: every cell taken
    points = np.zeros_like(obound)  # wrong: as if each cell's occluders were a point at its centre
    far, every, wrong = (np.empty(visibility.BINS) for _ in range(3))
    rng = np.random.default_rng(4438)
    differs = 0
    for c in rng.choice(len(ccr) - 2, 12, replace=False):
        for shrink in (max(ccr[c], margin), max(ccr[c], ccr.max())):
            for out, bounds in ((far, obound), (every, never), (wrong, points)):
                visibility._horizon(ccx[c], ccy[c], shrink + visibility.TOLERANCE, dx, dy, dr, tri, tri_in, tri_rho, margin,
                                    out, grid, ostart, oitems, bounds, visibility.HORIZON_REACH)
            assert np.array_equal(far, every), (c, shrink)
            differs += not np.array_equal(wrong, every)
    assert differs > 0  # cells are passed over: with bounds too small, bins that should close stay open
