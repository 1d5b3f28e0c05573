"""The indexed search's bound tightened to a feasible path found first (mstlbo.search.optimum._tighten_first, issue 33):
weighted A* finds a path at most its weight times the shortest, and a search tightened to a feasible path's length
gives every answer that could matter as the loose one does. Maps from the project's generators with seeds used
nowhere else (4410-4419)."""
import math

import numpy as np
import pytest

from mstlbo.search import corridor, optimum as om
from mstlbo.planning.plan import with_allowance
from mstlbo.world.generate import random_mixed_scenario_dict, street_grid_dict
from mstlbo.world.scenario import scenario_from_dict


def _mixed(seed):
    return scenario_from_dict(random_mixed_scenario_dict(seed, poles=40, buildings=12), "mixed")


def _town(n, seed, start, goal):
    return with_allowance(scenario_from_dict({**street_grid_dict(n, seed, start_corner=start, goal_corner=goal),
                                              "waypoints": "auto"}, f"town-{n}-{seed}"), 0.5)


def _graph(sc, bound=math.inf):
    """A fresh Levels for sc (the indexed search the branch and bound uses), and the scene's levels."""
    pole_ceil, prism_ceil = om._ceilings(sc)
    blocking, prisms_blocking = pole_ceil >= sc.z_max, prism_ceil >= sc.z_max
    ts = om._levels(sc)
    search = om._searcher(sc, pole_ceil, prism_ceil, blocking, prisms_blocking, ts[-1], method="indexed", bound=bound)
    return search.__self__, ts


def _length(pieces):
    return sum(float(np.hypot(*(p[2] - p[1]))) if p[0] == "seg" else abs(p[2] * p[4]) for p in pieces)


@pytest.mark.parametrize("seed", range(4410, 4416))
def test_a_weighted_search_finds_a_path_at_most_its_weight_times_the_shortest(seed):
    """At every level: the weighted path is a path (its pieces join end to end and add up to its length), no shorter
    than the exact one and at most weight times it; and an exact search on the graph it left is still exact."""
    sc = _mixed(seed)
    for weight in (1.125, 1.5, 3.0):
        graph, ts = _graph(sc)
        exact_graph, _ = _graph(sc)
        for t in (ts[-1], ts[len(ts) // 2], -math.inf):
            try:
                exact, _ = exact_graph.search(t)
            except ValueError:
                with pytest.raises(ValueError):
                    graph.search(t, weight)
                continue
            length, pieces = graph.search(t, weight)
            assert exact - 1e-9 <= length <= weight * exact + 1e-9
            assert _length(pieces) == pytest.approx(length, abs=1e-6)
            ends = [p[2] if p[0] == "seg" else p[1] + p[2] * np.array([math.cos(p[3] + p[4]), math.sin(p[3] + p[4])])
                    for p in pieces]
            begins = [p[1] if p[0] == "seg" else p[1] + p[2] * np.array([math.cos(p[3]), math.sin(p[3])]) for p in pieces]
            np.testing.assert_allclose(np.array(ends[:-1]), np.array(begins[1:]), atol=1e-6)
            np.testing.assert_allclose(begins[0], sc.start[:2], atol=1e-9)
            np.testing.assert_allclose(ends[-1], sc.goal[:2], atol=1e-9)
            assert graph.search(t)[0] == pytest.approx(exact, abs=1e-9)


def test_a_weighted_search_that_expands_more_than_it_may_gives_up():
    sc = _mixed(4416)
    graph, ts = _graph(sc)
    with pytest.raises(ValueError):
        graph.search(-math.inf, 1.5, 0)
    assert graph.search(-math.inf)[0] == pytest.approx(_graph(sc)[0].search(-math.inf)[0], abs=1e-9)


@pytest.mark.parametrize("seed", range(4410, 4420))
def test_a_tightened_search_answers_every_level_as_the_loose_one_within_its_bound(seed):
    """Tightened to a bound, every level's answer is the loose search's where that is within the bound, and none
    (ValueError) only where the loose one's path is longer than it."""
    sc = _mixed(seed)
    loose, ts = _graph(sc)
    top = loose.search(ts[-1])[0]
    tight, _ = _graph(sc)
    bound = top * (1.0 + 0.02 * (seed % 3))
    tight.tighten(bound)
    tight.tighten(2.0 * bound)  # a looser one later changes nothing
    assert tight.bound == bound
    for t in [*reversed(ts), *np.random.default_rng(seed).permutation(ts)]:
        try:
            length = loose.search(t)[0]
        except ValueError:
            length = math.inf
        if length <= bound:
            assert tight.search(t)[0] == pytest.approx(length, abs=1e-9)
        else:
            with pytest.raises(ValueError):
                tight.search(t)


@pytest.mark.parametrize("n, seed, start, goal", [(900, 4410, (0, 0), (8, 6)), (1200, 4411, (2, 1), (10, 7)),
                                                  (600, 4412, (1, 1), (6, 5)), (1500, 4413, (0, 0), (12, 4))])
def test_the_corridor_tightened_first_gives_the_optimum_and_the_best_known_path_of_the_loose_bound(monkeypatch, n, seed,
                                                                                                  start, goal):
    """A town's corridor (flights whose ellipse cuts the town: the bound is finite) with the bound tightened first and
    after the top level (_tighten_to), and without (KNOWN_FIRST_WEIGHTS empty, _tighten_to not called): the same
    reference optimum (length, exactness), the same best feasible path
    known; and tightened, below the corridor's bound (as the branch and bound left it: best_known may tighten it
    further, _tightened_at_best_known)."""
    sc = _town(n, seed, start, goal)
    out = []
    for weights in (om.KNOWN_FIRST_WEIGHTS, ()):
        monkeypatch.setattr(om, "_SEARCHES", {})
        monkeypatch.setattr(corridor, "_CORRIDORS", {})
        monkeypatch.setattr(om, "KNOWN_FIRST_WEIGHTS", weights)
        if not weights:
            monkeypatch.setattr(om, "_tighten_to", lambda *args: None)
        seen = _tightened_at_best_known(monkeypatch)
        lane = corridor.corridor(sc)
        out.append((lane, seen[-1]))
    (a, tight), (b, none) = out
    assert none is None and tight is not None and tight < a.bound and a.bound == b.bound
    assert a.optimum.length == pytest.approx(b.optimum.length, abs=1e-9) and a.optimum.exact == b.optimum.exact
    assert a.known.length == pytest.approx(b.known.length, abs=1e-9) and a.known.length <= tight
    assert a.optimum.upper == pytest.approx(b.optimum.upper, abs=1e-9)
    # Tightened after the top level to its own path's feasible length (the branch and bound's other levels searched
    # within it), which is below what the weighted searches had found.
    ref, top = a.reference, om._levels(a.reference)[-1]
    length, pieces = om.searched(ref, bound=a.bound)[top]
    dense = om._densified(om._polyline(pieces, ref.start, ref.goal))
    chords = float(np.hypot(*np.diff(dense[:, :2], axis=0).T).sum())
    own = (om._upper_bound(ref, dense, *om._crossings(dense, ref, top))[0] + max(length - chords, 0.0)) * (1 + 1e-9)
    assert tight <= own * (1 + 1e-12) and a.known.length <= tight


def _tightened_at_best_known(monkeypatch) -> list:
    """What om.tightened said of the scene each time corridor.best_known was called, at its start."""
    seen, real = [], corridor.best_known

    def best_known(scene, opt, bound):
        seen.append(om.tightened(scene, bound=bound))
        return real(scene, opt, bound)

    monkeypatch.setattr(corridor, "best_known", best_known)
    return seen


def test_where_the_best_known_path_is_longer_than_the_tightened_bound_the_corridor_searches_within_its_own(monkeypatch):
    """The safety net: where the best path known from the levels' paths is longer than the bound the search was
    tightened to (here made so: tightened to the top level's own 2D length, which its climbs add to), the corridor
    forgets that search and searches within its own bound: the loose search's answers."""
    sc = _town(400, 4414, (0, 0), (6, 4))
    monkeypatch.setattr(om, "_SEARCHES", {})
    monkeypatch.setattr(corridor, "_CORRIDORS", {})
    monkeypatch.setattr(om, "KNOWN_FIRST_WEIGHTS", ())
    loose = corridor.corridor(sc)
    top = om.searched(loose.reference, bound=loose.bound)[om._levels(loose.reference)[-1]][0]
    assert loose.known.length > top * (1 + 1e-9)
    monkeypatch.setattr(om, "_SEARCHES", {})
    monkeypatch.setattr(corridor, "_CORRIDORS", {})
    monkeypatch.setattr(om, "KNOWN_FIRST_WEIGHTS", (1.5,))

    def too_tight(scenario, method, bound, top_level):
        om._SEARCHES[(om.geometry_key(scenario), method, bound)][0].__self__.tighten(top * (1 + 1e-9))

    forgotten = []
    real_forget = om.forget_tightened
    monkeypatch.setattr(om, "_tighten_first", too_tight)
    monkeypatch.setattr(om, "forget_tightened", lambda: (forgotten.append(len(om._SEARCHES)), real_forget()))
    seen = _tightened_at_best_known(monkeypatch)
    lane = corridor.corridor(sc)
    assert len(forgotten) == 1 and len(seen) == 2 and seen[-1] is None and lane.bound == loose.bound
    assert lane.optimum.length == pytest.approx(loose.optimum.length, abs=1e-9)
    assert lane.known.length == pytest.approx(loose.known.length, abs=1e-9)


@pytest.mark.parametrize("seed, goal", [(4525, (8, 6)), (4525, (7, 2)), (4526, (8, 6)), (4532, (8, 6))])
def test_the_path_round_every_obstacle_is_searched_only_for_one_shorter_than_the_best_known(monkeypatch, seed, goal):
    """Where best_known searches the path round every obstacle after the branch and bound (SEARCH_ALL_BELOW), it looks
    only for one shorter than the best path known (the shared search tightened to its length): the same best known
    path as the search without that bound (here it is the path round every obstacle, 4525, or another, 4526 and
    4532), found testing fewer tangents; the round-every-obstacle answer where it is shorter, else none. Towns of 400
    obstacles with seeds used nowhere else (4525, 4526, 4532)."""
    sc = _town(400, seed, (0, 0), goal)
    out = []
    for bounded in (True, False):
        monkeypatch.setattr(om, "_SEARCHES", {})
        monkeypatch.setattr(corridor, "_CORRIDORS", {})
        tightened_to = []
        real = om.tighten_shared if bounded else (lambda *args: None)
        monkeypatch.setattr(om, "tighten_shared", lambda s, b, length, *rest: (tightened_to.append(length), real(s, b, length, *rest)))
        lane = corridor.corridor(sc)
        graph = om._entry(lane.reference, "auto", lane.bound)[0].__self__
        out.append((lane, graph, tightened_to, om.searched(lane.reference, bound=lane.bound)[-math.inf], graph.bound))
    (a, ga, ta, inf_a, bound_a), (b, gb, tb, inf_b, _) = out
    # The bound: the best path known before that search (the path found then may be shorter still).
    assert len(ta) == len(tb) == 1 and bound_a == ta[0]
    assert a.known.length * (1 + 1e-9) <= ta[0] * (1 + 1e-12)
    assert (a.known.level == -math.inf) == (a.known.length * (1 + 1e-9) < ta[0] * (1 - 1e-12))
    assert a.known.length == b.known.length and a.known.level == b.known.level
    np.testing.assert_array_equal(a.known.points, b.known.points)
    assert ga.counts[2] <= gb.counts[2] and ga.counts[4] < gb.counts[4]  # circles expanded, tangents tested
    if inf_b[0] < ta[0]:
        assert inf_a[0] == inf_b[0]
    else:
        assert isinstance(inf_a, ValueError)
