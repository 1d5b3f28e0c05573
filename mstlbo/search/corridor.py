"""The corridor a flight needs on a map: only the obstacles that a path no longer than a bound can meet.

Every path from start s to goal g whose horizontal length is at most U lies in the ellipse
E(U) = {p : |p - s| + |p - g| <= U}. So among paths of horizontal length <= U, a path is collision-free
in the whole map exactly when it is in the map cut down to E(U): the obstacles whose safe range can
meet E(U) (a safe range within distance rho of a centre c can only where |c - s| + |c - g| - 2 rho <= U),
in the area clipped to E(U)'s bounding box. Searching the cut map is exact wherever what it finds is no
longer than U: the whole map's shortest path at that level is a path of the cut map too (it lies in
E(U), inside the box, clear of every obstacle), and the cut map's lies in E(U), where nothing was cut.

``corridor(planning)`` finds the reference optimum that way (mstlbo.search.optimum, every level it searched
checked against U; U grown and the search done again where one is not), the best feasible path it
knows as waypoints (mstlbo.search.known), and the map the optimiser plans on where its runs start from that
path: cut to the ellipse of that path's length, which the default plan is then at most as long as (a
run starts from it, and a cost is never below a length), so that the plan's verdict on the cut map is
the whole map's (mstlbo.planning.plan judges it on the whole map all the same). A plan with fewer waypoints
than the path's corners is made on the whole map. A short
flight across a big town then costs what it costs in a small one: the map it searches and plans on is
the same. From CORRIDOR_FROM circles on (where the map's route seeds and the indexed search start);
smaller scenes, the built-in and the paper's among them, are planned whole, as before.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from .optimum import searched

# Poles and buildings' convex corners from which a scene is a map (routes.MAP_ROUTES_FROM).
CORRIDOR_FROM = 150
# The bounds tried: the straight distance times 1 + FIRST_SLACK, plus PAD metres (a street grid's corner to corner
# is 1.05-1.5 times it); where a level's path is longer (or none is found), the slack doubles and the map is searched
# again. Not tighter: a search that fails just under the way round costs about what one above it does (a
# corner-to-corner flight across 10,000 obstacles whose way round is 1.066 times the straight line: 6.0 s failing
# at 1.05 times it plus 50 m, 9.6 s then at 1.1, against 12 s at 1.3 alone; 6.3 s at 1.01 times the way round).
FIRST_SLACK, PAD = 0.3, 100.0
# The optimiser's map: the ellipse of the known path's length, this much longer (relative, and metres).
PLAN_SLACK, PLAN_PAD = 1.0e-3, 1.0


@dataclass(frozen=True)
class Corridor:
    reference: object  # the cut map the reference optimum was searched on (a Scenario)
    bound: float  # its U (m)
    optimum: object  # the reference Optimum (None: no collision-free path)
    known: object  # mstlbo.search.known.KnownPath or None
    planning: object  # the cut map the optimiser plans on (a Scenario, any waypoint count)
    obstacles: int  # how many obstacles the whole map has
    blocking_route: np.ndarray | None = None  # (M, 2) the 2D path round what cannot be flown over, through its apexes


def applies(scenario) -> bool:
    """Whether ``scenario`` is planned through its corridor: a map of CORRIDOR_FROM circles or more, with
    the indexed search (mstlbo.search.visibility) to search it."""
    from .optimum import indexed_available
    from ..cost.polygons import circle_count

    # Every footprint has three convex corners or more: most maps are one without counting them.
    big = len(scenario.obstacles) + 3 * len(scenario.polygons) >= CORRIDOR_FROM
    return (big or circle_count(scenario) >= CORRIDOR_FROM) and indexed_available()


def ellipse_box(scenario, bound: float) -> tuple[np.ndarray, np.ndarray]:
    """The area (lower, upper, 3 each) clipped to the bounding box of E(bound), grown by a metre."""
    s, g = scenario.start[:2], scenario.goal[:2]
    a = 0.5 * bound
    f = 0.5 * float(np.hypot(*(g - s)))
    b = math.sqrt(max(a * a - f * f, 0.0))
    th = math.atan2(g[1] - s[1], g[0] - s[0])
    half = np.array([math.hypot(a * math.cos(th), b * math.sin(th)), math.hypot(a * math.sin(th), b * math.cos(th))]) + 1.0
    mid = 0.5 * (s + g)
    lo = np.maximum(scenario.lower[:2], mid - half)
    hi = np.minimum(scenario.upper[:2], mid + half)
    return np.array([*lo, scenario.lower[2]]), np.array([*hi, scenario.upper[2]])


def cut(scenario, bound: float):
    """``scenario`` cut down to E(bound) (the module docstring): the poles whose safe disc and the prisms
    whose footprint's bounding circle grown by the margin can meet it, in the area clipped to its box."""
    from ..cost.polygons import _footprints

    s, g = scenario.start[:2], scenario.goal[:2]
    c, r = scenario.centers.reshape(-1, 2), scenario.safe_radii
    poles = np.hypot(*(c - s).T) + np.hypot(*(c - g).T) - 2.0 * r <= bound
    prisms = []
    if scenario.polygons:
        # Each footprint's bounding circle (its box's centre, the farthest vertex), as prism_gap_bounds keeps them per
        # polygon tuple (the whole map's: its final check finds them there).
        _, mid, rho, _ = _footprints(scenario.polygons)
        rho = (rho + scenario.safety_margin).tolist()
        prisms = [math.hypot(*a) + math.hypot(*b) - 2.0 * q <= bound for a, b, q in zip((mid - s).tolist(), (mid - g).tolist(), rho)]
    lower, upper = ellipse_box(scenario, bound)
    return replace(scenario, obstacles=tuple(o for o, k in zip(scenario.obstacles, poles) if k),
                   polygons=tuple(q for q, k in zip(scenario.polygons, prisms) if k), lower=lower, upper=upper)


def _whole(scene, planning) -> bool:
    """Whether the cut map is the whole map (nothing cut: what is found there is exact, whatever the bound)."""
    return (len(scene.obstacles) == len(planning.obstacles) and len(scene.polygons) == len(planning.polygons)
            and bool(np.all(scene.lower == planning.lower) and np.all(scene.upper == planning.upper)))


def reference_optimum(planning, known_first: bool = True):
    """(the Optimum of ``planning``, the cut map it was searched on, its bound): searched on E(U), U grown
    until every level the branch and bound searched found a path no longer than U (then it is the whole
    map's: the module docstring) or until nothing is cut. Where the search tightened U to a feasible path's
    length B (mstlbo.search.optimum._tighten_first, ``known_first``), a level with no path within B has none
    within B on the whole map either (E(B) lies in E(U)), so none that could be the optimum: only the top
    level's must be found. Raises ValueError as optimum() does."""
    from .optimum import optimum, tightened

    s, g = planning.start[:2], planning.goal[:2]
    straight = float(np.hypot(*(g - s)))
    slack = FIRST_SLACK
    while True:
        bound = straight * (1.0 + slack) + PAD
        scene = cut(planning, bound)
        if _whole(scene, planning):  # nothing cut: exact whatever is found, so searched without a bound
            return optimum(scene), scene, math.inf
        ahead = _KnownAhead.start(scene, bound)
        try:
            opt = optimum(scene, bound=bound, known_first=known_first, on_level=ahead.submit if ahead else None,
                          levels_ahead=True)
        except ValueError:
            opt = None
        lengths = [v[0] if not isinstance(v, ValueError) else math.inf for v in searched(scene, bound=bound).values()]
        longest = max(lengths, default=math.inf)
        if opt is not None and (longest <= bound or tightened(scene, bound=bound) is not None):
            return opt, scene, bound
        slack *= 2.0
        if math.isfinite(longest):  # a path of that length exists: a bound a little above it holds it
            slack = max(slack, (1.02 * longest - PAD) / straight - 1.0)


class _KnownAhead:
    """known.known_path of each 2D path the branch and bound finds on ``scene`` within ``bound``, computed by a forked
    process while the search goes on (on a corner-to-corner flight across 10,000 obstacles the seven levels' known
    paths, each climbing over what it crosses and checked on the map, took 0.8-1.3 s after the search; the
    search's levels after the first take longer than that). best_known takes them from it, the same paths.
    Started where a process may fork (Linux, no other thread: mstlbo.optimise.restarts.side_by_side); ended by
    best_known, or by the next corridor."""

    _open: list = []

    def __init__(self, scene, bound, pool):
        self.scene, self.bound, self.pool, self.jobs, self.inradii = scene, bound, pool, {}, None

    @classmethod
    def start(cls, scene, bound):
        import sys
        import threading

        cls.close_all()
        if not (sys.platform.startswith("linux") and threading.active_count() == 1):
            return None
        import multiprocessing

        global _AHEAD_SCENE
        _AHEAD_SCENE = scene  # the worker's, through the fork (never pickled)
        sys.stdout.flush()
        sys.stderr.flush()  # a forked process would write what is buffered a second time
        try:
            pool = multiprocessing.get_context("fork").Pool(1)
        except OSError:
            return None
        ahead = cls(scene, bound, pool)
        # First, while the top level is searched: the footprints' inradii the plan's cost needs (polygons._inradius,
        # 0.1 ms each) for every prism the plan's map can hold (it is cut from this one).
        ahead.inradii = pool.apply_async(_inradii_ahead) if scene.polygons else None
        cls._open.append(ahead)
        return ahead

    def submit(self, t, length2d, pieces) -> None:
        if length2d <= self.bound and t not in self.jobs:
            self.jobs[t] = self.pool.apply_async(_known_ahead, (t, length2d, tuple(pieces)))

    def result(self, t, pieces):
        """(True, the KnownPath or None) where the worker computed t's, else (False, None)."""
        job = self.jobs.get(t)
        if job is None:
            return False, None
        try:
            points, length = job.get()
        except Exception:  # noqa: BLE001 - computed here instead, as before
            return False, None
        if points is None:
            return True, None
        from .known import KnownPath

        return True, KnownPath(points, length, t, tuple(pieces))

    def close(self) -> None:
        if self.inradii is not None and self.inradii.ready():
            from ..cost import polygons

            try:
                values = self.inradii.get()
            except Exception:  # noqa: BLE001 - computed where needed, as before
                values = ()
            for q, v in zip(self.scene.polygons, values):
                polygons.remember_inradius(q, v)
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
            self.pool = None

    @classmethod
    def close_all(cls) -> None:
        while cls._open:
            cls._open.pop().close()


_AHEAD_SCENE = None


def _inradii_ahead():
    """In the worker: each footprint's inradius (mstlbo.cost.polygons._inradius)."""
    from ..cost.polygons import _inradius

    return [_inradius(q) for q in _AHEAD_SCENE.polygons]


def _known_ahead(t, length2d, pieces):
    """In the worker: known_path's points and length (None: none found)."""
    from .known import known_path

    kp = known_path(_AHEAD_SCENE, list(pieces), t, length2d)
    return (None, None) if kp is None else (kp.points, kp.length)


_CORRIDORS: dict = {}
_KEEP = 4
# From this many obstacles on, a terminal is told when the search starts and ends (on a corner-to-corner flight
# across 10,000 obstacles it takes 10-20 s, before the optimiser's progress bar starts).
TELL_FROM = 3000


def _tell(line: str, planning) -> float | None:
    """``line`` on stderr where it is a terminal and the map has TELL_FROM obstacles or more; the time, or None."""
    import sys

    if planning.n_obstacles < TELL_FROM or not sys.stderr.isatty():
        return None
    print(f"plan-and-fly: {line}", file=sys.stderr, flush=True)
    return time.perf_counter()


def corridor(planning) -> Corridor:
    """The corridor of ``planning`` (the scenario as planned, safe ranges grown by the flight allowance): the
    reference optimum, the best feasible path known, and the cut map to plan on; the last few geometries
    remembered (``--waypoints auto`` and the plan ask for the same one)."""
    from .optimum import geometry_key

    key = geometry_key(planning)
    if key in _CORRIDORS:
        return _CORRIDORS[key]
    told = _tell(f"searching the map ({planning.n_obstacles} obstacles) for the reference optimum and the best feasible path "
                 "in the flight's corridor ...", planning)
    try:
        out = _corridor(planning)
    finally:
        _KnownAhead.close_all()
    if told:
        _tell(f"searched {out.reference.n_obstacles} of them in {time.perf_counter() - told:.1f} s", planning)
    _CORRIDORS[key] = out
    while len(_CORRIDORS) > _KEEP:
        _CORRIDORS.pop(next(iter(_CORRIDORS)))
    return out


def _corridor(planning) -> Corridor:
    from .optimum import forget_tightened, tightened

    try:
        opt, scene, bound = reference_optimum(planning)
    except ValueError:
        opt, scene, bound = None, planning, math.inf
    tight = tightened(scene, bound=bound)  # (before best_known, which may tighten it further)
    known = best_known(scene, opt, bound)
    if tight is not None and (known is None or known.length > tight):
        # The best path known is longer than the one the bound was tightened to (whose length, climbing over what it
        # crosses, was not among the levels' own): searched again within the corridor's bounds themselves, as before.
        forget_tightened()
        try:
            opt, scene, bound = reference_optimum(planning, known_first=False)
        except ValueError:
            opt, scene, bound = None, planning, math.inf
        known = best_known(scene, opt, bound)
    if known is not None and opt is not None and (opt.upper is None or known.length < opt.upper):
        # The reference's feasible 3D path, as the plan.json and the summary give it, is the best one known.
        opt = replace(opt, upper=known.length, upper_path=known.points, upper_pieces=known.pieces, upper_level=known.level)
    if known is not None:
        plan_map = cut(planning, known.length * (1.0 + PLAN_SLACK) + PLAN_PAD)
    else:
        plan_map = scene
    return Corridor(scene, bound, opt, known, plan_map, planning.n_obstacles, _blocking_route(scene, bound))


# Where the path round every obstacle was not searched, it is searched if its lower bound (the 2D length of the
# lowest level searched, with the altitude change) is this much below the best known path (relative): it
# could be shorter by more than a plan may be above the best path known.
SEARCH_ALL_BELOW = 5.0e-4


def best_known(scene, opt, bound: float):
    """The shortest feasible path known (mstlbo.search.known.known_path) over every 2D path the reference searched
    on ``scene`` (each level's, climbing over what it crosses), those no longer than ``bound`` (the others
    may cross what was cut); the path round every obstacle searched too where it could be shorter
    (SEARCH_ALL_BELOW), only for one shorter than the best known (the shared search's bound tightened to it
    for good). None where there is none."""
    from .known import known_path
    from .optimum import shortest_round, tighten_shared

    if opt is None:
        return None
    best = None

    ahead = next((a for a in _KnownAhead._open if a.scene is scene and a.bound == bound), None)

    def consider(t, length2d, pieces):
        nonlocal best
        if length2d <= bound:
            done, kp = ahead.result(t, pieces) if ahead is not None else (False, None)
            if not done:
                kp = known_path(scene, pieces, t, length2d)
            if kp is not None and (best is None or kp.length < best.length):
                best = kp

    answers = {t: a for t, a in searched(scene, bound=bound).items() if not isinstance(a, ValueError)}
    for t, (length2d, pieces) in sorted(answers.items()):
        consider(t, length2d, pieces)
    if -math.inf not in answers and answers:
        dz = float(scene.goal[2] - scene.start[2])
        floor = math.hypot(answers[min(answers)][0], dz)
        if best is None or floor < best.length * (1.0 - SEARCH_ALL_BELOW):
            if best is not None:
                # Only a path shorter than the best known can take its place, and its 2D length is shorter still:
                # the search stops there (it expands the circles of no path longer; on an unseen 10,000-obstacle
                # town's corner to corner, seed 3391, 2.8 -> 1.8 s).
                tighten_shared(scene, bound, best.length * (1.0 + 1e-9))
            try:
                consider(-math.inf, *shortest_round(scene, "all", bound=bound))
            except ValueError:
                pass
    return best


def _blocking_route(scene, bound: float):
    """The 2D path round the obstacles that cannot be flown over (the branch and bound's top level, searched
    already), through its arcs' apexes, or None."""
    from .known import arc_splits, corner_polyline
    from .optimum import _levels

    answer = searched(scene, bound=bound).get(_levels(scene)[-1])
    if answer is None or isinstance(answer, ValueError):
        return None
    pieces = answer[1]
    return corner_polyline(pieces, scene.start, scene.goal, arc_splits([(p[2], p[4]) for p in pieces if p[0] == "arc"], math.inf))


def with_waypoints(scene, n: int):
    """A cut map with ``n`` interior waypoints."""
    return replace(scene, n_waypoints=int(n), auto_waypoints=False)


def seeds(lane: Corridor, problem) -> list[np.ndarray]:
    """The routes the default plan's runs start from on a map: the best feasible path known first (its
    corners as waypoints, mstlbo.search.known.as_waypoints), then the 2D paths the reference searched round
    what cannot be flown over and (where searched) round everything, altitude linear from start to goal."""
    from .known import arc_splits, as_waypoints, corner_polyline, route_waypoints

    out, seen = [], set()
    if lane.known is not None:
        out.append(as_waypoints(lane.known.points, problem))
    routes = [lane.blocking_route]
    answer = searched(lane.reference, bound=lane.bound).get(-math.inf)
    if answer is not None and not isinstance(answer, ValueError):
        pieces = answer[1]
        routes.append(corner_polyline(pieces, lane.reference.start, lane.reference.goal,
                                      arc_splits([(p[2], p[4]) for p in pieces if p[0] == "arc"], math.inf)))
    out += [route_waypoints(xy, problem) for xy in routes if xy is not None]
    unique = []
    for x in out:
        if x.tobytes() not in seen:
            seen.add(x.tobytes())
            unique.append(x)
    return unique


def describe(lane: Corridor, problem, result, stall: int | None = None) -> dict:
    """plan.json's ``known_path``: the best feasible path the tool knew before the optimiser ran (``length``: the
    reference's feasible 3D path, plan.json's optimum.upper_bound), the polyline of corners that follows it
    (``waypoint_length``, ``waypoints_needed``), whether the plan's runs started from that (``seeded``) and the
    plan against the best; how much of the map the corridor kept; whether runs from random paths were started
    and after how many iterations without a better cost a run stopped (``stall``)."""
    known = lane.known
    plan = float(result.terms["length"])
    best = None if known is None else min(known.length, lane.optimum.upper if lane.optimum.upper is not None else math.inf)
    return {"length": best,
            "level": None if known is None or known.level == -math.inf else known.level,
            "waypoint_length": None if known is None else known.length,
            "waypoints_needed": None if known is None else max(known.corners, 1),
            "seeded": follows(lane, problem.n_waypoints),
            "plan_vs_known_percent": None if known is None else 100.0 * (plan / best - 1.0),
            "map_obstacles": lane.obstacles,
            "searched_obstacles": lane.reference.n_obstacles,
            "planned_obstacles": problem.scenario.n_obstacles,
            "random_runs": random_runs(lane, problem.n_waypoints),
            "stall_iterations": stall}


def follows(lane: Corridor, n_waypoints: int) -> bool:
    """Whether a plan of ``n_waypoints`` can start from the best feasible path known: one is known, and it has no
    more corners than that."""
    return lane.known is not None and lane.known.corners <= n_waypoints


def random_runs(lane: Corridor, n_waypoints: int) -> bool:
    """Whether the default plan starts runs from random paths on this map: only where its runs cannot start from a
    feasible path known (follows). They explore other ways round, and the reference's exact search has tried every
    one (what is left, climbing over less, is for the runs from the known path to find); on 12 flights across six
    unseen towns of 400 obstacles they never found a shorter plan, at 2-6 times the time (docs/benchmarks.md)."""
    return not follows(lane, n_waypoints)


def summary(doc: dict) -> tuple[str, list[str]]:
    """For --plan-only's summary of a plan with plan.json's ``known_path``: why fewer evaluations than the
    budget were spent (a parenthesis), and a line saying what the best feasible path known was and what
    MS-TLBO added to it."""
    kp = doc["known_path"]
    why = []
    if not kp["random_runs"]:
        why.append("no runs from random paths: on a map the reference's exact search has tried every way round")
    else:
        why.append("runs from random paths that found no collision-free path in half their share stopped there")
    if kp["stall_iterations"]:
        why.append(f"each run stopped after {kp['stall_iterations']} iterations without a better cost")
    lines = []
    if kp["length"] is not None:
        plan, best, corners = doc["cost"]["length"], kp["length"], kp["waypoint_length"]
        where = (f"searched among {kp['searched_obstacles']} and planned among {kp['planned_obstacles']} of the map's "
                 f"{kp['map_obstacles']} obstacles")
        if kp["seeded"]:
            added = (f"MS-TLBO shortened it by {corners - plan:.2f} m ({100 * (corners - plan) / corners:.3f} %)"
                     if plan < corners - 5e-3 else "MS-TLBO found nothing shorter: the plan is that polyline")
            lines.append(f"the best feasible path known before MS-TLBO: {best:.2f} m; the runs started from its "
                         f"{kp['waypoints_needed']} corners ({corners:.2f} m); {added}; {where}")
        else:
            lines.append(f"the best feasible path known: {best:.2f} m, which needs {kp['waypoints_needed']} waypoints; with "
                         f"{doc['scenario']['waypoints']} the plan is {kp['plan_vs_known_percent']:+.2f}% against it "
                         f"(--waypoints auto follows it); {where}")
    return "; ".join(why), lines
