"""A town's map (issue 33): the plan is never longer than the best feasible path the tool knows, and a flight
is searched and planned in the corridor it needs (mstlbo.search.corridor, mstlbo.search.known). Towns from the project's
generator with seeds used nowhere else (33-38)."""
import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from mstlbo.search import corridor, known
from mstlbo.world.generate import street_grid_dict
from mstlbo.search.optimum import optimum
from mstlbo.planning.plan import with_allowance
from mstlbo.cost.problem import PathProblem, check_path
from mstlbo.world.scenario import ScenarioError, scenario_from_dict

CLI = [sys.executable, "-m", "mission.cli"]


def town(n, seed, start, goal, waypoints="auto"):
    return scenario_from_dict({**street_grid_dict(n, seed, start_corner=start, goal_corner=goal), "waypoints": waypoints},
                              f"town-{n}-{seed}")


def test_a_plan_across_a_town_is_never_longer_than_the_best_feasible_path_it_reports(tmp_path):
    """A flight between two crossings of a town: the plan is within 0.1 % of the feasible 3D path the summary
    gives (before the corridor it was 357.62 m against 356.53 m, +0.31 %: its runs started from a 2D route at a
    straight altitude, which crossed trees it could have climbed over), collision-free on the whole map, and the
    summary says what MS-TLBO added to that path."""
    f = tmp_path / "town.json"
    f.write_text(json.dumps({**street_grid_dict(250, 35, start_corner=(0, 1), goal_corner=(4, 3)), "waypoints": "auto"}))
    r = subprocess.run([*CLI, "--plan-only", "--scenario", str(f), "--no-progress", "--out", str(tmp_path / "plan")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "plan" / "plan.json").read_text())
    plan, upper = doc["cost"]["length"], doc["optimum"]["upper_bound"]
    assert doc["feasible"] and doc["gap_upper_percent"] <= 0.1 and plan <= upper * 1.001
    kp = doc["known_path"]
    assert kp["seeded"] and kp["length"] == upper and plan <= kp["waypoint_length"] + 1e-9
    assert kp["waypoint_length"] <= upper * (1 + known.TOLERANCE) and doc["scenario"]["waypoints"] == kp["waypoints_needed"]
    sc = with_allowance(scenario_from_dict(doc["scenario"], "plan"), doc["flight_allowance_m"])
    assert check_path(sc, np.asarray(doc["path_enu"])).feasible
    assert (f"the best feasible path known before MS-TLBO: {upper:.2f} m; the runs started from its {kp['waypoints_needed']} "
            f"corners ({kp['waypoint_length']:.2f} m)") in r.stdout
    assert f"of the map's {sc.n_obstacles} obstacles" in r.stdout


def test_with_fewer_waypoints_than_the_path_has_corners_the_summary_says_what_it_costs(tmp_path):
    f = tmp_path / "town.json"
    f.write_text(json.dumps({**street_grid_dict(250, 35, start_corner=(0, 1), goal_corner=(4, 3)), "waypoints": 3}))
    r = subprocess.run([*CLI, "--plan-only", "--scenario", str(f), "--no-progress", "--max-fes", "6000", "--out",
                        str(tmp_path / "plan")], capture_output=True, text=True, timeout=120)
    assert r.returncode in (0, 1), r.stderr
    doc = json.loads((tmp_path / "plan" / "plan.json").read_text())
    kp = doc["known_path"]
    assert not kp["seeded"] and kp["waypoints_needed"] > 3
    assert (f"the best feasible path known: {kp['length']:.2f} m, which needs {kp['waypoints_needed']} waypoints; with 3 the "
            f"plan is {kp['plan_vs_known_percent']:+.2f}% against it (--waypoints auto follows it)") in r.stdout


def test_the_corridor_s_optimum_is_the_whole_map_s_and_its_bound_grows_where_it_is_short(monkeypatch):
    """Searched on the map cut to the ellipse of the bound, the reference optimum is the whole map's, lower bound and
    exactness alike; a first bound shorter than the way round grows until it is not (the same answer)."""
    sc = with_allowance(town(600, 36, (2, 1), (5, 4)), 0.5)
    whole = optimum(sc)
    monkeypatch.setattr(corridor, "_CORRIDORS", {})
    opt, cut, bound = corridor.reference_optimum(sc)
    assert cut.n_obstacles < sc.n_obstacles and whole.length <= bound
    assert opt.length == pytest.approx(whole.length, abs=1e-9) and opt.exact == whole.exact
    monkeypatch.setattr(corridor, "FIRST_SLACK", 1e-6)
    monkeypatch.setattr(corridor, "PAD", 0.0)  # the straight line: every level's way round is longer
    short, cut2, bound2 = corridor.reference_optimum(sc)
    assert bound2 > math.dist(sc.start[:2], sc.goal[:2]) and short.length == pytest.approx(whole.length, abs=1e-9)
    # What was cut could not meet a path of the bound: every dropped pole's safe disc lies outside the ellipse.
    s, g = sc.start[:2], sc.goal[:2]
    kept = set(cut.obstacles)
    for o, r in zip(sc.obstacles, sc.safe_radii):
        if o not in kept:
            c = np.array([o.east, o.north])
            assert np.linalg.norm(c - s) + np.linalg.norm(c - g) - 2 * r > bound


def test_a_short_flight_in_a_big_town_is_planned_as_in_the_part_of_it_around_the_flight(monkeypatch):
    """The same flight planned in a town of about 1,000 obstacles and in the same town cut down to a box round the
    flight: the same corridor (the same obstacles searched and planned among), the same plan to the bit."""
    from mstlbo.planning.plan import PlanOptions, plan_scenario

    big = town(1000, 37, (3, 2), (6, 5))
    lo, hi = np.minimum(big.start, big.goal)[:2] - 250, np.maximum(big.start, big.goal)[:2] + 250
    inside = [o for o in big.obstacles if np.all((lo <= (o.east, o.north)) & ((o.east, o.north) <= hi))]
    walls = [q for q in big.polygons if np.all((lo <= np.min(q.xy, axis=0)) & (np.max(q.xy, axis=0) <= hi))]
    small = replace(big, obstacles=tuple(inside), polygons=tuple(walls), lower=np.array([*np.maximum(big.lower[:2], lo), 2.0]),
                    upper=np.array([*np.minimum(big.upper[:2], hi), 20.0]))
    assert small.n_obstacles < 0.6 * big.n_obstacles
    docs = []
    for sc in (big, small):
        docs.append(plan_scenario(sc, PlanOptions(seed=2, allowance=0.5, restarts=20, max_fes=30_000)).document)
    a, b = (d["known_path"] for d in docs)
    assert a["map_obstacles"] > b["map_obstacles"]
    assert (a["searched_obstacles"], a["planned_obstacles"]) == (b["searched_obstacles"], b["planned_obstacles"])
    assert docs[0]["path_enu"] == docs[1]["path_enu"] and docs[0]["fes_used"] == docs[1]["fes_used"]
    assert docs[0]["feasible"] and docs[0]["gap_upper_percent"] <= 0.1


def test_the_known_path_s_corners_follow_it_within_the_tolerance_and_clear_every_safe_range():
    """mstlbo.search.known: the apexes round each arc keep the polyline within TOLERANCE of the 2D path, it is collision-free,
    and as waypoints its corners come first, the spare ones on its legs (the same path); with fewer waypoints than
    corners they are spread along it instead (its corners cut)."""
    sc = with_allowance(town(300, 38, (1, 0), (6, 4)), 0.5)
    lane = corridor.corridor(sc)
    kp = lane.known
    assert kp is not None and check_path(sc, kp.points).feasible
    assert lane.optimum.length - 1e-9 <= kp.length and not corridor.random_runs(lane, kp.corners)
    assert corridor.random_runs(lane, kp.corners - 1) and not corridor.follows(lane, kp.corners - 1)
    length2d, pieces = corridor.searched(lane.reference, bound=lane.bound)[kp.level]
    arcs = [(p[2], p[4]) for p in pieces if p[0] == "arc"]
    flat = known.corner_polyline(pieces, sc.start, sc.goal, known.arc_splits(arcs, 0.5 * known.TOLERANCE * length2d))
    assert length2d - 1e-9 <= np.hypot(*np.diff(flat, axis=0).T).sum() <= length2d * (1 + 0.5 * known.TOLERANCE) + 1e-3
    for n, same in ((kp.corners + 5, True), (max(1, kp.corners - 2), False)):
        problem = PathProblem(corridor.with_waypoints(lane.planning, n))
        path = problem.paths(known.as_waypoints(kp.points, problem)[None])[0]
        length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
        assert (length == pytest.approx(kp.length, abs=1e-9)) == same


def test_arc_splits_meet_the_budget_with_the_fewest_apexes():
    arcs = [(1.5, math.pi / 2), (3.0, 0.3), (1.5, 2.5)]
    assert known.arc_splits(arcs, math.inf) == [1, 1, 2]  # one per quarter turn or less
    budget = 0.01
    splits = known.arc_splits(arcs, budget)
    assert sum(known.excess(r, a, n) for (r, a), n in zip(arcs, splits)) <= budget
    for k in range(len(arcs)):  # one apex fewer on any arc that got more breaks the budget
        if splits[k] > known.arc_splits(arcs, math.inf)[k]:
            fewer = list(splits)
            fewer[k] -= 1
            assert sum(known.excess(r, a, n) for (r, a), n in zip(arcs, fewer)) > budget - 0.05


def test_a_run_stops_after_its_stall_without_a_better_cost():
    from mstlbo.optimise.algorithms import ALGORITHMS
    from mstlbo.optimise.budget import Evaluator

    problem = PathProblem(scenario_from_dict(street_grid_dict(100, 33), "town"))
    ev = Evaluator(problem, 10_000, stall=2)
    x = np.tile(problem.lower + 0.5 * (problem.upper - problem.lower), (3, 1))
    for _ in range(3):
        ev(x)
        ev.end_iteration()
    assert ev.stalled and ev.remaining == 0 and ev.fes == 9
    with pytest.raises(ValueError, match="stall"):
        Evaluator(problem, 10, stall=0)
    r = ALGORITHMS["mstlbo"](problem, 50_000, seed=1, pop_size=20, stall=5)
    assert r.fes < 50_000 and r.history[-1][2] == r.history[-6][2]


def test_without_random_runs_only_the_routes_explore():
    from mstlbo.optimise.algorithms import ALGORITHMS
    from mstlbo.optimise.restarts import budget_shares, explore_then_polish

    sc = with_allowance(town(200, 33, (0, 0), (3, 2)), 0.5)
    lane = corridor.corridor(sc)
    problem = PathProblem(corridor.with_waypoints(lane.planning, max(lane.known.corners, 1)))
    seeds = corridor.seeds(lane, problem)
    r = explore_then_polish(ALGORITHMS["mstlbo"], problem, 20_000, seed=1, runs=10, polish=0.3, routes=seeds, polish_top=2,
                            random_runs=False, pop_size=20)
    assert 0 < r.fes <= sum(budget_shares(14_000, 10)[:len(seeds)]) + 6_000 and r.feasible
    with pytest.raises(ValueError, match="routes"):
        explore_then_polish(ALGORITHMS["mstlbo"], problem, 2000, seed=1, runs=4, polish=0.3, random_runs=False)


def test_on_a_map_from_the_known_path_only_the_best_run_is_polished(monkeypatch):
    """Where a map's runs start only from the best feasible path known (no runs from random paths), the second-best
    run, on another way round that the reference's exact search has tried, is not polished (planning._polish_top):
    its polish, feasibility first where its least cost collided, kept lowering its penalties and never stalled
    (issue 33: 22,500 of 25,710 evaluations across a 10,000-obstacle town). The built-in scenario's runs, from routes
    and random paths, still polish the best two; an explicit polish_top is kept."""
    from mstlbo.planning import plan as planning
    from mstlbo.world.scenario import load_scenario

    asked = []
    real = planning.explore_then_polish
    monkeypatch.setattr(planning, "explore_then_polish", lambda *a, **k: asked.append(k["polish_top"]) or real(*a, **k))
    doc = planning.plan_scenario(town(200, 33, (0, 0), (3, 2)), planning.PlanOptions(seed=1, allowance=0.5)).document
    assert asked == [1] and not doc["known_path"]["random_runs"] and doc["known_path"]["seeded"]
    assert doc["feasible"] and doc["known_path"]["plan_vs_known_percent"] <= 0.1
    planning.plan_scenario(load_scenario(None), planning.PlanOptions(seed=1, max_fes=6000))
    assert asked[1:] == [planning.DEFAULT_POLISH_TOP]
    sc = with_allowance(town(200, 33, (0, 0), (3, 2)), 0.5)
    lane = corridor.corridor(sc)
    planning.optimise(corridor.with_waypoints(lane.planning, sc.n_waypoints), seed=1, max_fes=6000, restarts=4,
                      seeds=lambda p: corridor.seeds(lane, p), stall=planning.MAP_STALL, random_runs=False, polish_top=2)
    assert asked[2:] == [2]


def test_a_scenario_may_carry_up_to_250_waypoints_and_no_more():
    d = street_grid_dict(100, 33)
    assert scenario_from_dict({**d, "waypoints": 250}, "t").n_waypoints == 250
    with pytest.raises(ScenarioError, match="waypoints: must be between 1 and 250, got 251"):
        scenario_from_dict({**d, "waypoints": 251}, "t")
