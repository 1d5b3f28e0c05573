"""The reference optimum: the exact shortest collision-free path among pole obstacles.

Why it is exact (for poles that block the whole altitude band)
---------------------------------------------------------------
Every obstacle is a vertical cylinder whose safe range (radius + margin) must not be entered below
its height + margin. If that ceiling reaches the band's top (``height + margin >= z_max``) no point
of the band may lie inside the safe disk, so the obstacle is an infinite vertical cylinder for the
planner. The free space is then ``F x [z_min, z_max]`` with ``F`` the area rectangle minus the disks.

*Unrolling.* Take any feasible 3D path of length ``L3``; its horizontal projection is a path in
``F`` of length ``l >= L2`` (the 2D optimum) and its altitude changes by ``dz = goal_z - start_z``
overall. Cutting each cylinder open and unrolling it flattens the path onto a plane with the
horizontal arc length as one axis and the altitude as the other, lengths unchanged; by the
triangle inequality (Minkowski's, for the integral of ``(|d xy|, |dz|)``)
``L3 >= sqrt(l^2 + dz^2) >= sqrt(L2^2 + dz^2)``. The bound is attained by the 2D optimum with the
altitude linear in horizontal arc length, which stays inside the band (an interval) and clears
every obstacle (its projection does). So the 3D optimum is ``sqrt(L2^2 + dz^2)``.

*The 2D optimum.* A shortest path in a plane among disks consists of straight segments tangent to
the circles (or ending at start/goal) and arcs of the circles between tangent points: the tangent
visibility graph. The rectangle's edges never bend a shortest path (the rectangle is convex), so
it only invalidates tangent points outside it and arcs leaving it. Disks may overlap: an arc that
enters another disk is not an edge, and neither is a segment that enters any disk. Dijkstra over
this graph gives ``L2`` exactly (arcs are measured analytically). Paths through the graph that
reverse direction at a tangent point are still feasible curves, only longer, so they cannot spoil
the minimum and no turning-direction bookkeeping is needed.

Polygon obstacles (prisms)
--------------------------
A prism's safe range is its footprint grown by the margin m: the Minkowski sum with a disc, whose
boundary is the footprint's edges pushed out by m joined by arcs of radius m round the *convex*
corners. A shortest path bends only where it wraps an obstacle's boundary, and a straight offset
edge is never wrapped (a path touching it along a line could be pulled straight), so it touches
the grown polygon only on those corner arcs. The circles of radius m at the convex corners thus
play the part of the discs above: the tangent visibility graph over all circles (poles' safe
ranges and corner circles) is exact, provided that every tangent segment and every arc is checked
against the *whole* grown polygons (the analytic distance from a segment or an arc to each edge),
not against the corner circles alone. Reflex corners never carry the path. The margin must be > 0.

Obstacles that can be overflown
-------------------------------
An obstacle whose ceiling (height + margin) is below ``z_max`` can be crossed above it, and the 3D
optimum then trades climbing against detouring: no longer a 2D problem. Take any feasible path and
let ``t`` be the highest ceiling among the obstacles whose safe range its projection enters (``-inf``
if none). It avoids, in projection, every blocking obstacle and every overflyable one with a ceiling
above ``t``, so its horizontal length is at least ``L2(t)``, the 2D optimum among those alone; and
it climbs from the start to at least ``t`` and comes down to the goal, so its altitude varies by at
least ``V(t) = max(|dz|, (t - z_start)+ + (t - z_goal)+)``. By the same unrolling inequality its
length is at least ``sqrt(L2(t)^2 + V(t)^2)``, and the optimum at least the least of these over the
candidate ``t``: ``-inf`` and each overflyable ceiling. ``t = -inf`` is the path round everything,
feasible and of exactly that length, so where it is the least the result is the optimum, ``exact``
(for instance when overflying any obstacle costs more climbing than the detour it saves). Otherwise
the least bound belongs to an overflight and is returned with ``exact=False``: a lower bound (the
shortest overflight also stays above the ceiling all the way across the safe range, which the
bound does not charge). ``V(t)`` never decreases with ``t`` and ``L2(t)`` never increases, so a
branch and bound over the sorted candidates finds the least without a 2D search for each: no
candidate strictly between ``t_i`` and ``t_j`` beats ``sqrt(L2(t_j)^2 + V(t_i+1)^2)``. And a 2D path
found at ``t_k`` whose highest crossed ceiling is ``t_p`` is a way round at every candidate in
``[t_p, t_k]``, so ``L2`` is the same over that plateau (and ``t_p`` its best candidate) without
searching it. Where the scene is large, the searches at every candidate share one lazily built graph
(mstlbo.search.visibility.Levels). As a fast path, if the 2D optimum among the blocking obstacles alone clears the
overflyable ones too (passes beside or above them), it is the optimum.
"""
from __future__ import annotations

import bisect
import heapq
import math
from dataclasses import dataclass

import numpy as np

from ..cost.polygons import _point_segment, convex_corners, convex_corners_each, polygon_arrays, prism_gaps, segment_prism_sd
from ..cost.problem import segment_axis_distance
from ..world.scenario import Scenario

# Segments may touch their own circles; rounding puts the contact a few 1e-15 m either side (m).
TOLERANCE = 1.0e-7
# Polyline sampling step along arcs (m); the chords' outward bulge is step^2 / (8 r), < 1 mm.
ARC_STEP = 0.1
# The lower-bound path must clear overflyable obstacles by this much to count as exact (m): the
# polyline and the analytic path differ by well under this.
OVERFLY_CLEARANCE = 1.0e-2
TWO_PI = 2.0 * math.pi
# From this many circles (poles and buildings' convex corners) on, the 2D optimum is searched lazily
# over a spatial index (mstlbo.search.visibility): compiled; served by numba's JIT it loads in a second, which
# a small scene would not win back (ahead of time, mstlbo.cost.aot, in a millisecond; the threshold is kept,
# and with it the small scenes' optimum, computed by the numpy graph).
INDEXED_FROM = 150
# Segment-circle pairs checked at once: a few tens of MB of temporaries, whatever the scene.
CHUNK = 2_000_000


@dataclass(frozen=True)
class Optimum:
    length: float  # analytic length of the optimum (exact arcs), metres
    exact: bool  # False: a lower bound (overflyable obstacles were ignored)
    path: np.ndarray  # (M, 3) ENU polyline approximating it, for plotting and checks
    # A feasible 3D path and its length where the length is a lower bound (exact: the optimum's own
    # polyline and length): the optimum lies between the two (see _upper_bound). None: none found.
    upper: float | None = None
    upper_path: np.ndarray | None = None
    # How upper_path was made, for the plan's waypoints (mstlbo.search.known): the 2D pieces it follows and the
    # level they were searched at (it climbs over the obstacles of ceilings up to there that it crosses;
    # -inf: it climbs over none, its altitude linear from start to goal).
    upper_pieces: tuple | None = None
    upper_level: float = -math.inf


def optimum_label(exact: bool) -> str:
    """What a reference length is called wherever it is shown: an overflight's bound is not an optimum found."""
    return "exact optimum" if exact else "lower-bound optimum"


def optimum(scenario: Scenario, method: str = "auto", bound: float = math.inf, known_first: bool = True,
            on_level=None, levels_ahead: bool = False) -> Optimum:
    """The shortest collision-free start-goal path of ``scenario`` (see the module docstring);
    ``method``: how the 2D optima are searched (_searcher); ``bound``: paths longer than this (2D) may be
    missed (mstlbo.search.corridor checks what was found against it: searched()). Where it is finite and the
    search is the indexed one, ``known_first``: the bound is first tightened to a feasible path's length
    (_tighten_first). ``on_level(t, length2d, pieces)``: told each 2D path the branch and bound finds, as soon as
    it is found (mstlbo.search.corridor hands it to a process beside this one). ``levels_ahead``: the levels the top
    level's path suggests are searched by a forked process beside the branch and bound (_LevelsAhead)."""
    pole_ceil, prism_ceil = _ceilings(scenario)
    blocking, prisms_blocking = pole_ceil >= scenario.z_max, prism_ceil >= scenario.z_max
    start, goal = scenario.start, scenario.goal
    dz = float(goal[2] - start[2])
    ts = _levels(scenario)
    search = shared_search(scenario, method, bound)
    if known_first and math.isfinite(bound):
        _tighten_first(scenario, method, bound, ts[-1])
    # The lower bound: the blocking obstacles alone. Where its path clears the others, it is the optimum.
    length2d, pieces = search(ts[-1])
    path = _polyline(pieces, start, goal)
    if (blocking.all() and prisms_blocking.all()) or _clears(path, scenario, ~blocking, ~prisms_blocking):
        return Optimum(math.hypot(length2d, dz), True, path, math.hypot(length2d, dz), path, tuple(pieces))

    def climb(k):
        t = ts[k]
        return abs(dz) if t == -math.inf else max(abs(dz), max(t - start[2], 0.0) + max(t - goal[2], 0.0))

    # The least of hypot(L2(t_k), V(t_k)) over k, by branch and bound. L2 never grows with k and V never
    # shrinks. A 2D path found at t_k that enters no safe range of a ceiling in (t_p, t_k] (its highest
    # crossed ceiling is t_p, _crossings) is a way round at every t_j in [t_p, t_k] too: L2 is the same
    # there (a plateau), and of those candidates t_p climbs least. A run of candidates i..j whose L2 is
    # not known yet is bounded below by hypot(L2(t_{j+1}), V(t_i)); the highest run that the bound does
    # not rule out is searched at its top, which settles the plateau under it.
    found = {}  # k -> (L2(t_k), its pieces, the densified polyline, segments crossing, highest ceiling crossed)
    ceilings = {}  # k -> the highest ceiling each segment of found[k]'s polyline crosses (segment_ceilings)
    known = [None] * len(ts)  # known[j] = k: L2(t_j) is found[k]'s

    ahead = None

    def searched_at(t):
        got = None if ahead is None else ahead.answer(t)
        if got is None:
            return search(t)
        _remember(scenario, method, bound, t, got)
        if isinstance(got, ValueError):
            raise got
        return got

    def visit(k, result=None):
        try:
            length, pcs = result or searched_at(ts[k])
        except ValueError:  # round these obstacles there is no way (or the start is inside one): nor with more
            found[k] = (math.inf, None, None, None, None)
            low = 0
        else:
            if on_level is not None:
                on_level(ts[k], length, pcs)
            dense = _densified(_polyline(pcs, start, goal))
            ceilings[k] = segment_ceilings(dense, scenario, ts[k])
            enter, top = _crossed(ceilings[k])
            found[k] = (length, pcs, dense, enter, top)
            low = 0 if top == -math.inf else bisect.bisect_left(ts, top)
        for j in range(low, k + 1):
            if known[j] is None:
                known[j] = k

    def value(j):
        return math.hypot(found[known[j]][0], climb(j))

    visit(len(ts) - 1, (length2d, pieces))
    if known_first and math.isfinite(bound):
        # The top level's path, climbing over what it crosses, is a feasible path (_upper_bound): the branch and bound's
        # other levels (here and beside, _LevelsAhead) and best_known search within its length (_tighten_first's
        # reasoning: no longer path is of use; the top level's plateau is a candidate no longer than it).
        top_length, _, top_dense, top_enter, top_crossed = found[len(ts) - 1]
        if top_dense is not None:
            _tighten_to(scenario, method, bound, top_dense, (top_enter, top_crossed), top_length)
    if levels_ahead and math.isfinite(bound) and found[len(ts) - 1][2] is not None:
        ahead = _LevelsAhead.start(search, ts, ceilings[len(ts) - 1])
    try:
        _branch_and_bound(ts, found, known, value, climb, visit)
    finally:
        if ahead is not None:
            ahead.close()
    # The least found (the candidates never settled are bounded at or above it); ties to -inf, the exact one.
    best_j = min((j for j in range(len(ts)) if known[j] is not None), key=lambda j: (value(j), j))
    best = value(best_j)
    upper, upper_path, upper_pieces, upper_level = None, None, None, -math.inf  # the shortest feasible 3D path
    for k, (length_k, pcs, dense, enter, top) in found.items():  # over the 2D paths found
        if dense is not None:
            u = _upper_bound(scenario, dense, enter, top)
            if upper is None or u[0] < upper:
                (upper, upper_path), upper_pieces, upper_level = u, tuple(pcs), ts[k]
    if not math.isfinite(best):  # no candidate has a way round: the lower bound's own answer
        return Optimum(math.hypot(length2d, dz), False, path, upper, upper_path, upper_pieces, upper_level)
    best_path = _polyline(found[known[best_j]][1], start, goal)
    if best_j == 0:
        upper, upper_path, upper_pieces, upper_level = best, best_path, tuple(found[known[0]][1]), -math.inf
    return Optimum(best, best_j == 0, best_path, upper, upper_path, upper_pieces, upper_level)


def _remember(scenario, method, bound, t, answer) -> None:
    """The shared search's answer at t is ``answer`` (found by _LevelsAhead's process), as if searched here."""
    entry = _entry(scenario, method, bound)
    if entry is not None and t not in entry[1]:
        entry[1][t] = answer


class _LevelsAhead:
    """The levels that the branch and bound is likely to visit, searched by a process forked once the top level is
    searched (it has the graph so far, and grows its own copy): a level below each ceiling the top level's path crosses
    (the branch and bound's next level is the one below the highest ceiling the last path crossed, and a path that
    goes round one tree crosses the others still), highest first, the first left to this process. Each answer is the
    exact one of that level (the same search, on a graph with the same edges where they matter); this process takes
    one where it is there or being searched, and searches itself otherwise. On the corner-to-corner flight across
    10,000 obstacles four of the six levels visited after the top one were found beside it."""

    def __init__(self, pid, fd, first):
        # current: the level searched there now; the first from the fork on (its "start" may not be read yet: a branch
        # and bound asking for it at once waits for it, as for any level being searched there, instead of searching
        # it too).
        self.pid, self.fd, self.buf, self.got, self.current = pid, fd, b"", {}, first

    @classmethod
    def start(cls, search, ts, ceil):
        """Forked where there are levels to guess; ``ceil``: segment_ceilings of the top level's densified path (as
        the branch and bound measured it)."""
        import os
        import pickle
        import sys

        if not sys.platform.startswith("linux"):
            return None
        crossed = sorted(set(ceil[np.isfinite(ceil)].tolist()), reverse=True)
        wanted = [ts[i - 1] for i in (bisect.bisect_left(ts, c) for c in crossed) if i > 0]
        wanted = list(dict.fromkeys(wanted))[1:]  # the first is this process's next
        if not wanted:
            return None
        r, w = os.pipe()
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the searcher: each level's answer written as soon as found, then gone
            try:
                os.close(r)

                def send(item):
                    data = pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)
                    data = len(data).to_bytes(8, "little") + data
                    while data:
                        data = data[os.write(w, data):]

                for t in wanted:
                    send(("start", t))
                    try:
                        answer = search(t)
                    except ValueError as exc:
                        answer = exc
                    send(("done", t, answer))
            finally:
                os._exit(0)
        os.close(w)
        return cls(pid, r, wanted[0])

    def _read(self) -> bool:
        """Wait for what the searcher writes and read it; False once it has ended (answer() reads what is ready
        without waiting)."""
        import select

        if self.fd is None:
            return False
        select.select([self.fd], [], [], None)
        return self._consume()

    def _consume(self) -> bool:
        """One read of what the searcher wrote (the pipe is ready), its whole items taken; False once it has ended."""
        import os
        import pickle

        chunk = os.read(self.fd, 1 << 20)
        if not chunk:
            os.close(self.fd)
            self.fd = None
            return False
        self.buf += chunk
        while len(self.buf) >= 8 and len(self.buf) >= 8 + int.from_bytes(self.buf[:8], "little"):
            n = int.from_bytes(self.buf[:8], "little")
            item, self.buf = pickle.loads(self.buf[8:8 + n]), self.buf[8 + n:]
            if item[0] == "start":
                self.current = item[1]
            else:
                self.got[item[1]] = item[2]
                self.current = None
        return True

    def answer(self, t):
        """The searcher's answer at t ((length, pieces) or a ValueError), waiting where it is searching t now; None
        where it has not searched t and is not searching it."""
        while self.fd is not None and select_ready(self.fd) and self._consume():
            pass
        while t not in self.got and self.current == t and self._read():
            pass
        return self.got.pop(t, None)

    def close(self) -> None:
        import os
        import signal

        try:
            os.kill(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:
            pass
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def select_ready(fd) -> bool:
    import select

    return bool(select.select([fd], [], [], 0.0)[0])


def _branch_and_bound(ts, found, known, value, climb, visit) -> None:
    """optimum()'s branch and bound over the levels (its comments): visits levels until no run of unknown ones can
    hold a candidate below the best found."""
    while True:
        best = min(value(j) for j in range(len(ts)) if known[j] is not None)
        runs, j = [], len(ts) - 1
        while j >= 0:  # the unknown runs, highest first (the top candidate is known)
            if known[j] is not None:
                j -= 1
                continue
            b = j
            while j >= 0 and known[j] is None:
                j -= 1
            a, above = j + 1, found[known[b + 1]][0]  # L2 there is at least L2(t_{b+1})
            if a == 0 and b > 0:  # -inf climbs |dz| alone: bounded apart from the others
                runs += [(b, 1, above), (0, 0, above)]
            else:
                runs.append((b, a, above))
        live = [b for b, a, above in runs if math.hypot(above, climb(a)) < best]
        if not live:
            break
        visit(live[0])


def _ceilings(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The poles' and the prisms' ceilings, height + margin: below them a safe range may not be entered."""
    m = scenario.safety_margin
    return scenario.heights + m, np.array([q.height + m for q in scenario.polygons], float)


def _levels(scenario: Scenario) -> list[float]:
    """The candidate levels t of the branch and bound: -inf, then every overflyable ceiling, ascending (the
    last is the top: at it only the blocking obstacles are kept)."""
    pole_ceil, prism_ceil = _ceilings(scenario)
    return [-math.inf, *sorted(set(pole_ceil[pole_ceil < scenario.z_max]) | set(prism_ceil[prism_ceil < scenario.z_max]))]


# The searches of the last few scenes' geometries (geometry_key), each with the levels it has answered:
# --waypoints auto (round every obstacle, t = -inf), the map's route seeds (that and round the blocking
# ones, the top) and the reference optimum (the top, then its branch and bound) ask one graph, built once.
_SEARCHES: dict = {}
_SEARCHES_KEEP = 4


# The digests geometry_key computed, by the scenario's id while it lives (a town's takes 10-40 ms, and the corridor, the
# searches and the branch and bound ask it of the same scenario a dozen times).
_KEYS: dict = {}


def geometry_key(sc: Scenario) -> str:
    """A digest of what the 2D optima depend on: start, goal, area, obstacles, heights, margin and band (not the
    waypoint count); computed once per scenario object (a Scenario is frozen; its arrays are never written)."""
    import weakref

    got = _KEYS.get(id(sc))
    if got is not None and got[0]() is sc:
        return got[1]
    key = _digest(sc)
    _KEYS[id(sc)] = (weakref.ref(sc, lambda _, i=id(sc): _KEYS.pop(i, None)), key)
    return key


def _digest(sc: Scenario) -> str:
    import hashlib

    h = hashlib.sha1()
    for a in (sc.start[:2], sc.goal[:2], sc.lower[:2], sc.upper[:2], sc.centers, sc.safe_radii, sc.heights,
              np.array([sc.safety_margin, sc.z_max])):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
        h.update(b"|")
    for q in sc.polygons:
        h.update(np.ascontiguousarray(q.xy, dtype=float).tobytes())
        h.update(np.array([q.height], float).tobytes())
        h.update(b"/")
    return h.hexdigest()


def _entry(scenario: Scenario, method: str, bound: float):
    """The shared search of (scenario's geometry, method, bound) and its answered levels, or None (shared_search)."""
    return _SEARCHES.get((geometry_key(scenario), method, bound))


def shared_search(scenario: Scenario, method: str = "auto", bound: float = math.inf):
    """search(t) -> (L2(t), pieces) of _searcher for ``scenario``, one per geometry, method and bound for the
    last _SEARCHES_KEEP of them, each level's answer (or its ValueError) remembered."""
    key = (geometry_key(scenario), method, bound)
    if key not in _SEARCHES:
        pole_ceil, prism_ceil = _ceilings(scenario)
        blocking, prisms_blocking = pole_ceil >= scenario.z_max, prism_ceil >= scenario.z_max
        _SEARCHES[key] = (_searcher(scenario, pole_ceil, prism_ceil, blocking, prisms_blocking, _levels(scenario)[-1], method,
                                    bound), {})
        while len(_SEARCHES) > _SEARCHES_KEEP:
            _SEARCHES.pop(next(iter(_SEARCHES)))
    search, answered = _SEARCHES[key]

    def remembered(t: float):
        if t not in answered:
            try:
                answered[t] = search(t)
            except ValueError as exc:
                answered[t] = exc
        out = answered[t]
        if isinstance(out, ValueError):
            raise out
        return out

    return remembered


# Before the first exact search within a finite bound: weighted A* (mstlbo.search.visibility.Levels.search) at
# these weights in turn, each path at most that many times the shortest, each giving up once it has expanded
# KNOWN_FIRST_SHARE of the circles. A feasible 3D path over each (_upper_bound) is known then, and no path
# longer than it is of use to anyone (not the optimum, which is at most its length; not the best path known,
# which is at most as long): the bound is tightened to it, and every circle expanded from then on makes only
# the tangents a path that short can use. On a corner-to-corner flight across 10,000 obstacles the loose
# bound (mstlbo.search.corridor, 1.3 times the straight line) lets most tangents of a circle through, the
# tight one about half as many.
KNOWN_FIRST_WEIGHTS = (1.5, 1.25, 1.125)
KNOWN_FIRST_SHARE = 0.05


def _tighten_first(scenario: Scenario, method: str, bound: float, top_level: float) -> None:
    """Tighten the shared indexed search's bound (key: scenario, method, bound) to the shortest feasible path found
    by weighted searches at the top level (KNOWN_FIRST_WEIGHTS), where nothing was searched on it yet."""
    graph = _indexed(scenario, method, bound)
    if graph is None or _entry(scenario, method, bound)[1]:
        return
    most = max(int(KNOWN_FIRST_SHARE * len(graph._circles[0])), 1)
    for weight in KNOWN_FIRST_WEIGHTS:
        try:
            length, pieces = graph.search(top_level, weight, most)
        except ValueError:  # none within the bound, or it gave up
            continue
        dense = _densified(_polyline(pieces, scenario.start, scenario.goal))
        _tighten_to(scenario, method, bound, dense, _crossings(dense, scenario, top_level), length)


def _tighten_to(scenario: Scenario, method: str, bound: float, dense: np.ndarray, crossings, length: float) -> None:
    """Tighten the shared indexed search of (scenario, method, bound), where there is one, to the feasible 3D path over
    ``dense`` (a 2D path, densified, whose length with its arcs is ``length``; ``crossings``: its _crossings at the
    level it was searched at) that _upper_bound makes."""
    graph = _indexed(scenario, method, bound)
    if graph is None:
        return
    u = _upper_bound(scenario, dense, *crossings)[0]
    # The polyline's chords are a little shorter than the arcs: the path with its arcs is at most that much
    # longer (a horizontal length added adds at most as much to a 3D one); and a margin for rounding.
    chords = float(np.hypot(*np.diff(dense[:, :2], axis=0).T).sum())
    graph.tighten((u + max(length - chords, 0.0)) * (1.0 + 1e-9))


def tighten_shared(scenario: Scenario, bound: float, length: float, method: str = "auto") -> None:
    """From now on the shared indexed search of (scenario, method, bound) looks only for paths no longer than
    ``length`` (Levels.tighten), where there is one: a feasible path that long is known, so no longer one is of use
    (the reasoning of _tighten_first)."""
    graph = _indexed(scenario, method, bound)
    if graph is not None:
        graph.tighten(length)


def _indexed(scenario: Scenario, method: str, bound: float):
    """The shared search's Levels graph for (scenario, method, bound), where it is the indexed one; else None."""
    entry = _entry(scenario, method, bound)
    return None if entry is None else getattr(entry[0], "__self__", None)


def tightened(scenario: Scenario, method: str = "auto", bound: float = math.inf) -> float | None:
    """The bound the shared search for (scenario, method, bound) was tightened to (_tighten_first, _tighten_to,
    tighten_shared), or None where it was not: a level it found no path at was then none shorter than a feasible
    path known."""
    graph = _indexed(scenario, method, bound)
    return graph.bound if graph is not None and graph.bound < bound else None


def forget_tightened() -> None:
    """Drop every shared search whose bound was tightened (_tighten_first): the next search of those keys starts a
    fresh graph (within its own bound, where optimum() is told not to tighten it)."""
    for key in [k for k, (search, _) in _SEARCHES.items() if getattr(search, "__self__", None) is not None
                and search.__self__.bound < k[2]]:
        del _SEARCHES[key]


def searched(scenario: Scenario, method: str = "auto", bound: float = math.inf) -> dict:
    """The levels shared_search has searched for ``scenario``'s geometry: t -> (L2(t), pieces), or the
    ValueError it raised (mstlbo.search.corridor checks every one against its bound)."""
    entry = _entry(scenario, method, bound)
    return {} if entry is None else dict(entry[1])


def shortest_round(scenario: Scenario, which: str, method: str = "auto", bound: float = math.inf):
    """(length, pieces) of the 2D optimum round every obstacle (``which`` 'all') or round those that cannot
    be overflown ('blocking'), from the scene's shared search; raises ValueError where there is none."""
    return shared_search(scenario, method, bound)(-math.inf if which == "all" else _levels(scenario)[-1])


def _searcher(scenario: Scenario, pole_ceil, prism_ceil, blocking, prisms_blocking, top: float, method: str = "auto",
              bound: float = math.inf):
    """search(t) -> (L2(t), pieces): the 2D optimum round the blocking obstacles and those whose
    ceiling is above t (t <= top), or ValueError where there is none. Where there are INDEXED_FROM
    circles or more (``method`` 'auto'), or asked ('indexed'), one lazily built graph over a spatial
    index serves every t (mstlbo.search.visibility.Levels); else, or asked ('dense'), the whole graph in
    numpy is built for each t (_shortest_among)."""
    corners = convex_corners_each(scenario.polygons)  # once, all at once (a town's 2,700 one by one: 0.1 s; issue 33)
    n_circles = len(scenario.obstacles) + sum(len(c) for c in corners)
    if not (method == "indexed" or (method == "auto" and n_circles >= INDEXED_FROM and indexed_available())):
        return lambda t: _shortest_among(scenario, blocking | (pole_ceil > t), prisms_blocking | (prism_ceil > t),
                                         "dense" if method == "auto" else method)
    from . import visibility  # loaded here (numba's JIT where not built ahead of time), never for the small scenes

    m = scenario.safety_margin
    wall_ceil = np.where(prisms_blocking, np.inf, prism_ceil)
    centers = np.concatenate([scenario.centers.reshape(-1, 2), *corners]).reshape(-1, 2)
    radii = np.concatenate([scenario.safe_radii, np.full(sum(len(c) for c in corners), m)])
    circle_ceil = np.concatenate([np.where(blocking, np.inf, pole_ceil), np.repeat(wall_ceil, [len(c) for c in corners])])
    graph = visibility.Levels(scenario.start[:2], scenario.goal[:2], centers, radii, circle_ceil, len(scenario.obstacles),
                              (scenario.lower[:2], scenario.upper[:2]), [np.asarray(q.xy, float) for q in scenario.polygons],
                              wall_ceil, m, top=top, bound=bound)
    return graph.search


def _upper_bound(scenario: Scenario, path: np.ndarray, enter: np.ndarray, top: float):
    """A feasible 3D path over the densified 2D polyline ``path`` (round every obstacle whose
    ceiling is above the level it was searched at; ``enter``, ``top``: its _crossings at that level),
    and its length. Its altitude is the larger of the line from start to goal and a
    trapezoid: up to ``h`` (the highest ceiling among the obstacles the path crosses, plus
    OVERFLY_CLEARANCE, at most the band's top) before the first segment that enters one of their safe
    ranges, level to the end of the last, down to the goal (vertical at start or goal where the
    crossing begins or ends there). Every crossed safe range is passed above its ceiling, every other
    one is missed in plan, and the band holds both altitudes."""
    start, goal = scenario.start, scenario.goal
    if not enter.any():
        return _length3(path), path
    h = min(top + OVERFLY_CLEARANCE, scenario.z_max)
    xy = path[:, :2]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    first, last = int(np.argmax(enter)), len(enter) - 1 - int(np.argmax(enter[::-1]))
    s1, s2 = s[first], s[last + 1]
    ramp_up = start[2] + (h - start[2]) * np.divide(s, s1, out=np.ones_like(s), where=s1 > 0)
    ramp_down = goal[2] + (h - goal[2]) * np.divide(s[-1] - s, s[-1] - s2, out=np.ones_like(s), where=s[-1] > s2)
    z = np.maximum(path[:, 2], np.where(s < s1, ramp_up, np.where(s > s2, ramp_down, h)))
    pts = np.column_stack([xy, z])
    # The ends stay where they are: a crossing that starts (ends) at the start (goal) climbs (descends) vertically.
    pts = np.vstack([start[None], pts, goal[None]])
    keep = np.ones(len(pts), bool)
    keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-12
    pts = pts[keep]
    return _length3(pts), pts


# The upper bound's path is cut into pieces this long (m; at most UPPER_PIECES of them) so that its
# climbs begin and end near the safe ranges it crosses.
UPPER_STEP, UPPER_PIECES = 0.25, 20_000


def _densified(path: np.ndarray) -> np.ndarray:
    """The polyline with every segment cut into equal pieces of at most UPPER_STEP (or total/UPPER_PIECES)."""
    seg = np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1)
    step = max(UPPER_STEP, float(seg.sum()) / UPPER_PIECES)
    parts = [path[:1]]
    for a, b, n in zip(path[:-1], path[1:], np.maximum(1, np.ceil(seg / step)).astype(int)):
        parts.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.vstack(parts)


def _length3(path) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def _crossings(path: np.ndarray, scenario: Scenario, t: float):
    """(S,) which segments of the polyline enter (in plan, within OVERFLY_CLEARANCE) the safe range
    of an obstacle whose ceiling is at most ``t``, and the highest such ceiling they meet."""
    return _crossed(segment_ceilings(path, scenario, t))


def _crossed(ceil: np.ndarray):
    """_crossings from the polyline's segment_ceilings."""
    enter = np.isfinite(ceil)
    return enter, float(ceil.max()) if enter.any() else -math.inf


def segment_ceilings(path: np.ndarray, scenario: Scenario, t: float) -> np.ndarray:
    """(S,) per segment of the polyline, the highest ceiling among the obstacles of ceilings up to ``t`` whose safe
    range it enters in plan (within OVERFLY_CLEARANCE); -inf where it enters none. A pole's distance is measured
    only to the segments that come within the largest reach of it (_near_pairs: the others cannot enter its safe
    range), each as segment_axis_distance measures it over the whole polyline."""
    import types

    m = scenario.safety_margin
    out = np.full(len(path) - 1, -math.inf)
    heights = scenario.heights
    poles = np.nonzero(heights + m <= t)[0]
    if len(poles) and len(path) > 1:
        reach = scenario.safe_radii[poles] + OVERFLY_CLEARANCE
        centers = scenario.centers[poles]
        seg, disc = _near_pairs(path, centers, reach)
        flat = np.column_stack([path[:, :2], np.zeros(len(path))])
        order = np.argsort(disc, kind="stable")
        seg, disc = seg[order], disc[order]
        cuts = np.flatnonzero(np.diff(disc)) + 1
        for s, k in zip(np.split(seg, cuts), disc[np.concatenate([[0], cuts])] if len(disc) else ()):
            d = segment_axis_distance(flat[s], flat[s + 1], centers[k:k + 1], np.full(1, np.inf))[:, 0]
            s = s[d < reach[k]]
            out[s] = np.maximum(out[s], heights[poles[k]] + m)
    walls = [q for q in scenario.polygons if q.height + m <= t]
    walls = [walls[k] for k in _near_prisms(path, walls, m + OVERFLY_CLEARANCE)]
    if walls:
        flat = np.column_stack([path[:, :2], np.full(len(path), -1.0)])  # below every ceiling
        hit = prism_gaps(flat, types.SimpleNamespace(safety_margin=m, polygons=walls)) < OVERFLY_CLEARANCE
        out = np.maximum(out, np.where(hit, np.array([q.height + m for q in walls])[None], -math.inf).max(axis=1))
    return out


# _near_pairs queries the STRtree with runs of this many consecutive segments (one linestring each): a densified
# path's thousands of short segments as one geometry each cost more to make than to query.
NEAR_RUN = 16


def _near_pairs(path: np.ndarray, centers: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(segments, discs): every pair of a segment of the 2D polyline (two points or more) and a disc (centers, reach)
    that come within the largest reach of each other, and some more (then checked exactly by the caller). Found with a
    shapely STRtree of the discs' centres, queried with runs of NEAR_RUN consecutive segments: a disc within that
    reach of a run is paired with each of its segments. The discs paired are those the polyline comes within that
    reach of (_near_path)."""
    import shapely

    n = len(path) - 1
    if not len(reach) or n < 1:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    tree = shapely.STRtree(shapely.points(centers))
    first = np.arange(0, n, NEAR_RUN)
    points = np.minimum(first + NEAR_RUN, n) - first + 1  # each run's points, its last shared with the next run
    at = np.repeat(first - (np.cumsum(points) - points), points) + np.arange(int(points.sum()))
    runs = shapely.linestrings(path[at, :2], indices=np.repeat(np.arange(len(first)), points))
    run, disc = tree.query(runs, predicate="dwithin", distance=float(reach.max()))
    each = points[run] - 1
    seg = np.repeat(first[run] - (np.cumsum(each) - each), each) + np.arange(int(each.sum()))
    return seg.astype(np.int64), np.repeat(disc, each).astype(np.int64)


def _near_path(path: np.ndarray, centers: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """Indices of the discs (centers, reach) that the 2D polyline comes within the largest reach of, ascending
    (then checked exactly by the caller)."""
    import shapely

    if not len(reach):
        return np.zeros(0, np.int64)
    if len(path) > 1:
        return np.unique(_near_pairs(path, centers, reach)[1])
    tree = shapely.STRtree(shapely.points(centers))
    return np.sort(tree.query(shapely.Point(path[0, :2]), predicate="dwithin", distance=float(reach.max())))


def _shortest_among(scenario: Scenario, poles: np.ndarray, prisms_kept: np.ndarray, method: str = "auto"):
    """``shortest_2d`` among the poles and prisms selected by the two masks; the same graph searched
    lazily over a spatial index (mstlbo.search.visibility) where there are INDEXED_FROM circles or more
    (``method`` 'auto'), or as asked: 'dense' (the whole graph, numpy) or 'indexed'."""
    walls = [q for q, keep in zip(scenario.polygons, prisms_kept) if keep]
    centers, radii = scenario.centers[poles], scenario.safe_radii[poles]
    n_poles = len(radii)
    if walls:
        corners = np.concatenate([convex_corners(q) for q in walls])
        centers = np.concatenate([centers, corners])
        radii = np.concatenate([radii, np.full(len(corners), scenario.safety_margin)])
    box = (scenario.lower[:2], scenario.upper[:2])
    if method == "indexed" or (method == "auto" and len(radii) >= INDEXED_FROM and indexed_available()):
        from . import visibility  # loaded here (numba's JIT where not built ahead of time), never for the small scenes

        return visibility.shortest_indexed(scenario.start[:2], scenario.goal[:2], centers, radii, n_poles, box,
                                           [np.asarray(q.xy, float) for q in walls], scenario.safety_margin)
    prisms = polygon_arrays(scenario, polygons=walls) if walls else None
    return shortest_2d(scenario.start[:2], scenario.goal[:2], centers, radii, box, prisms)


def indexed_available() -> bool:
    """Whether the indexed search can run (built ahead of time, mstlbo.cost.aot, or numba installed), without
    importing numba."""
    import importlib.util

    from ..cost import kernels  # loaded already (PathProblem's): it says whether the extension serves

    return kernels.SOURCE == "ahead of time" or importlib.util.find_spec("numba") is not None


def _clears(path: np.ndarray, scenario: Scenario, which: np.ndarray, which_prisms=None) -> bool:
    """Whether ``path`` keeps clear of the obstacles selected by ``which`` (with their ceilings)
    and of the prisms selected by ``which_prisms`` (only those near the path are measured)."""
    import types

    idx = np.nonzero(which)[0]
    idx = idx[_near_path(path, scenario.centers[idx], scenario.safe_radii[idx] + OVERFLY_CLEARANCE)]
    ceil = (scenario.heights + scenario.safety_margin)[idx]
    d = segment_axis_distance(path[:-1], path[1:], scenario.centers[idx], ceil)
    if not np.all(d - scenario.safe_radii[idx] >= OVERFLY_CLEARANCE):
        return False
    if which_prisms is not None and np.any(which_prisms):
        walls = [q for q, w in zip(scenario.polygons, which_prisms) if w]
        near = _near_prisms(path, walls, scenario.safety_margin + OVERFLY_CLEARANCE)
        sub = types.SimpleNamespace(safety_margin=scenario.safety_margin, polygons=[walls[k] for k in near])
        return bool(np.all(prism_gaps(path, sub) >= OVERFLY_CLEARANCE))
    return True


def _near_prisms(path: np.ndarray, prisms, reach: float) -> np.ndarray:
    """Indices of the prisms whose footprint the 2D polyline comes within ``reach`` of (STRtree)."""
    import shapely

    if not len(prisms):
        return np.zeros(0, np.int64)
    tree = shapely.STRtree([q.shape for q in prisms])
    return np.sort(tree.query(shapely.LineString(path[:, :2]), predicate="dwithin", distance=reach))


# ---------------------------------------------------------------- 2D tangent visibility graph

def shortest_2d(start, goal, centers, radii, box, prisms=None):
    """Length of the shortest 2D path from ``start`` to ``goal`` avoiding the open disks (and the
    open grown polygons of ``prisms``, a PolygonArrays whose corner circles are among the disks),
    staying inside ``box`` = (lower, upper), and its pieces: ('seg', p, q) or
    ('arc', c, r, theta0, dtheta).

    Raises ValueError when no path exists.
    """
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    centers = np.asarray(centers, float).reshape(-1, 2)
    radii = np.asarray(radii, float)
    for name, p in (("start", start), ("goal", goal)):
        if np.any(np.hypot(*(p - centers).T) < radii - TOLERANCE):
            raise ValueError(f"no collision-free path: the {name} lies inside a safe range")
    if prisms is not None:
        for name, p in (("start", start), ("goal", goal)):
            if np.any(_prism_sd(p[None], p[None], prisms) < prisms.margin - TOLERANCE):
                raise ValueError(f"no collision-free path: the {name} lies inside a safe range")
    if _segments_free(start[None], goal[None], centers, radii, box, prisms)[0]:
        return float(np.linalg.norm(goal - start)), [("seg", start, goal)]
    graph = _Graph(start, goal)
    _add_tangents(graph, centers, radii, box, prisms)
    _add_arcs(graph, centers, radii, box, prisms)
    return graph.dijkstra()


class _Graph:
    """Nodes 0 (start) and 1 (goal) plus tangent points; edges carry their geometric piece."""

    def __init__(self, start, goal):
        self.points = [start, goal]
        self.circle = [-1, -1]  # the circle a node lies on (-1: start/goal)
        self.angle = [0.0, 0.0]
        self.adj: list[list[tuple[int, float, tuple]]] = [[], []]

    def node(self, point, circle=-1, angle=0.0) -> int:
        self.points.append(point)
        self.circle.append(circle)
        self.angle.append(angle)
        self.adj.append([])
        return len(self.points) - 1

    def edge(self, u, v, w, piece, reverse):
        self.adj[u].append((v, w, piece))
        self.adj[v].append((u, w, reverse))

    def dijkstra(self):
        dist = [math.inf] * len(self.points)
        prev: list[tuple[int, tuple] | None] = [None] * len(self.points)
        dist[0] = 0.0
        heap = [(0.0, 0)]
        while heap:
            d, u = heapq.heappop(heap)
            if u == 1:
                break
            if d > dist[u]:
                continue  # a stale entry: u was settled with a shorter distance
            for v, w, piece in self.adj[u]:
                if d + w < dist[v]:
                    dist[v], prev[v] = d + w, (u, piece)
                    heapq.heappush(heap, (d + w, v))
        if math.isinf(dist[1]):
            raise ValueError("no collision-free path from start to goal: the obstacles close off the area")
        pieces, v = [], 1
        while v != 0:
            v, piece = prev[v]
            pieces.append(piece)
        return dist[1], pieces[::-1]


def _tangents(c1, r1, c2, r2, inner):
    """Common tangents of circles (c1, r1), (c2, r2), vectorised over rows: two per pair (signs).

    ``n`` is the unit normal of the line; the tangent points are c1 + r1 n and c2 -/+ r2 n (inner /
    outer). A point is a circle of radius 0. Returns (p1, p2, n1, n2, ok) stacked over both signs,
    n1/n2 the directions from each centre to its tangent point.
    """
    d = c2 - c1
    dist = np.hypot(d[:, 0], d[:, 1])
    ratio = (r1 + r2 if inner else r1 - r2) / np.where(dist > 0, dist, 1.0)
    # A point lying on its circle (ratio 1 up to rounding) still has its one tangent: the point.
    ratio = np.where((np.abs(ratio) > 1) & (np.abs(ratio) < 1 + 1e-9), np.sign(ratio), ratio)
    ok = (dist > 0) & (np.abs(ratio) <= 1)
    u = d / np.where(dist > 0, dist, 1.0)[:, None]
    perp = np.stack([-u[:, 1], u[:, 0]], axis=1)
    h = np.sqrt(np.clip(1 - ratio**2, 0, None))[:, None]
    out = []
    for s in (1.0, -1.0):
        n = ratio[:, None] * u + s * h * perp
        n2 = -n if inner else n
        out.append((c1 + r1[:, None] * n, c2 + r2[:, None] * n2, n, n2))
    p1, p2, n1, n2 = (np.concatenate(z) for z in zip(*out))
    return p1, p2, n1, n2, np.concatenate([ok, ok])


def _prism_sd(a, b, prisms):
    """(E, P) 2D distance from segments a->b to the footprints (0 when they enter one)."""
    z = np.zeros((len(a), 1))
    return segment_prism_sd(np.hstack([a, z]), np.hstack([b, z]), prisms, near=prisms.margin, depth=False)


def _segments_free(a, b, centers, radii, box, prisms=None):
    """(E,) whether each 2D segment a->b stays out of every open disk (and grown polygon) and
    inside the box."""
    if len(a) * max(len(radii), 1) > CHUNK:  # many circles (detailed footprints): bound the (E, K) temporaries
        step = max(1, CHUNK // max(len(radii), 1))
        return np.concatenate([_segments_free(a[i:i + step], b[i:i + step], centers, radii, box, prisms)
                               for i in range(0, len(a), step)])
    lo, hi = box
    inside = np.all((a >= lo - TOLERANCE) & (a <= hi + TOLERANCE) & (b >= lo - TOLERANCE) & (b <= hi + TOLERANCE), axis=1)
    if len(radii) == 0:
        return inside
    z = np.zeros((len(a), 1))
    d = segment_axis_distance(np.hstack([a, z]), np.hstack([b, z]), centers, np.full(len(radii), np.inf))
    free = inside & np.all(d >= radii - TOLERANCE, axis=1)
    if prisms is not None:
        idx = np.nonzero(free)[0]
        free[idx] = np.all(_prism_sd(a[idx], b[idx], prisms) >= prisms.margin - TOLERANCE, axis=1)
    return free


def _add_tangents(graph: _Graph, centers, radii, box, prisms=None):
    """Every free tangent segment: start/goal to each circle, and inner + outer between circles."""
    k = len(radii)
    i, j = np.triu_indices(k, 1)
    cands = []  # (p1, p2, n1, n2, ok, circle of p1 (or -1/-2 for start/goal), circle of p2)
    for inner in (False, True):
        cands.append((*_tangents(centers[i], radii[i], centers[j], radii[j], inner), np.tile(i, 2), np.tile(j, 2)))
    idx = np.arange(k)
    for node, p in ((0, graph.points[0]), (1, graph.points[1])):
        pts = np.broadcast_to(p, (k, 2))
        cands.append((*_tangents(centers, radii, pts, np.zeros(k), False), np.tile(idx, 2), np.full(2 * k, -1 - node)))
    p1, p2, n1, n2, ok, k1, k2 = (np.concatenate(z) for z in zip(*cands))
    free = ok.copy()
    free[ok] = _segments_free(p1[ok], p2[ok], centers, radii, box, prisms)
    for e in np.nonzero(free)[0]:
        u = _end_node(graph, p1[e], k1[e], n1[e])
        v = _end_node(graph, p2[e], k2[e], n2[e])
        w = float(np.hypot(*(p2[e] - p1[e])))
        graph.edge(u, v, w, ("seg", p1[e], p2[e]), ("seg", p2[e], p1[e]))


def _end_node(graph: _Graph, point, circle, normal) -> int:
    if circle < 0:
        return -1 - int(circle)  # -1 -> start (node 0), -2 -> goal (node 1)
    return graph.node(point, int(circle), math.atan2(normal[1], normal[0]) % TWO_PI)


def _blocked_intervals(centers, radii, box):
    """Per circle, the open angular intervals (mid, half-width) of it that lie inside another disk
    or outside the box: a point at angle t is blocked iff cos(t - mid) > cos(half-width)."""
    lo, hi = box
    out = []
    for c, r in zip(centers, radii):
        mids, cosw = [], []
        for q, rq in zip(centers, radii):
            d = float(np.hypot(*(q - c)))
            if d == 0.0:
                continue  # concentric: a disk inside this circle never touches it; one outside
                # (rq > r) contains it, but then no tangent point on it survives the segment test
            # |p - q| < rq - tol  <=>  cos(t - phi) > (r^2 + d^2 - (rq - tol)^2) / (2 r d)
            mids.append(math.atan2(q[1] - c[1], q[0] - c[0]))
            cosw.append((r * r + d * d - (rq - TOLERANCE) ** 2) / (2 * r * d))
        # The box side with outward normal phi at distance h from the centre: blocked where
        # r cos(t - phi) > h + tol.
        for phi, h in ((math.pi, c[0] - lo[0]), (0.0, hi[0] - c[0]), (-math.pi / 2, c[1] - lo[1]), (math.pi / 2, hi[1] - c[1])):
            mids.append(phi)
            cosw.append((h + TOLERANCE) / r)
        out.append((np.array(mids), np.array(cosw)))
    return out


def _arc_free(theta0, dtheta, mids, cosw):
    """Whether the CCW arc [theta0, theta0 + dtheta] misses every blocked interval."""
    half = np.arccos(np.clip(cosw, -1.0, 1.0))
    live = cosw < 1.0  # cosw >= 1: the interval is empty
    if np.any(live & (cosw <= -1.0)):
        return False  # the whole circle is blocked
    begin = (mids - half - theta0) % TWO_PI  # interval start, measured CCW from theta0
    hits = (begin < dtheta) | (begin + 2 * half > TWO_PI)  # starts within the arc, or covers theta0
    return not np.any(live & hits)


def _add_arcs(graph: _Graph, centers, radii, box, prisms=None):
    """Arcs between angularly consecutive tangent points on each circle, where free."""
    blocked = _blocked_intervals(centers, radii, box)
    on_circle: dict[int, list[int]] = {}
    for v, c in enumerate(graph.circle):
        if c >= 0:
            on_circle.setdefault(c, []).append(v)
    for c, nodes in on_circle.items():
        if len(nodes) < 2:
            continue
        nodes.sort(key=lambda v: graph.angle[v])
        r, ctr = float(radii[c]), centers[c]
        if prisms is not None:
            # Only prisms whose bounding circle comes within the margin of this circle can come within
            # the margin of an arc on it (the segment checks prune the same way, segment_prism_sd).
            near = np.hypot(*(prisms.centers - ctr).T) < r + prisms.bounds + prisms.margin
            e0, e1 = prisms.e0[prisms.mask & near[:, None]], prisms.e1[prisms.mask & near[:, None]]
        for a, b in zip(nodes, nodes[1:] + nodes[:1]):
            t0 = graph.angle[a]
            dt = (graph.angle[b] - t0) % TWO_PI
            if not _arc_free(t0, dt, *blocked[c]):
                continue
            if prisms is not None and len(e0) and arc_edge_distance(ctr, r, t0, dt, e0, e1).min() < prisms.margin - TOLERANCE:
                continue
            graph.edge(a, b, r * dt, ("arc", ctr, r, t0, dt), ("arc", ctr, r, t0 + dt, -dt))


def arc_edge_distance(ctr, r, t0, dt, e0, e1) -> np.ndarray:
    """(E,) exact least distance from the CCW arc (centre, radius, from angle t0 through dt) to each
    segment e0->e1. Where x(theta) on the arc is nearest a segment, either theta is an end of the
    arc, or x - q is normal to the circle with q the nearest point of the segment, so that q, the
    centre and x are collinear (q an end of the segment, or x - centre parallel to its normal),
    or the arc crosses the segment (distance 0): those angles are all the candidates."""
    ctr = np.asarray(ctr, float)
    a, b = e0 - ctr, e1 - ctr
    ab = b - a
    normal = np.arctan2(ab[:, 0], -ab[:, 1])
    cand = [np.full(len(a), t0), np.full(len(a), t0 + dt)]
    for ang in (np.arctan2(a[:, 1], a[:, 0]), np.arctan2(b[:, 1], b[:, 0]), normal):
        cand += [ang, ang + math.pi]
    theta = np.stack(cand, axis=1)  # (E, 8)
    within = ((theta - t0) % TWO_PI) <= dt + 1e-12
    within[:, :2] = True
    x, y = r * np.cos(theta), r * np.sin(theta)
    d = _point_segment(x, y, a[:, 0:1], a[:, 1:2], b[:, 0:1], b[:, 1:2])
    d = np.where(within, d, np.inf).min(axis=1)
    # Crossings: |a + s ab| = r for s in [0, 1], at an angle inside the arc.
    qa, qb, qc = (ab * ab).sum(1), 2 * (a * ab).sum(1), (a * a).sum(1) - r * r
    disc = qb * qb - 4 * qa * qc
    root = np.sqrt(np.clip(disc, 0, None))
    for sgn in (-1.0, 1.0):
        s = (-qb + sgn * root) / np.where(qa > 0, 2 * qa, 1.0)
        px, py = a[:, 0] + s * ab[:, 0], a[:, 1] + s * ab[:, 1]
        hit = (disc >= 0) & (qa > 0) & (s >= 0) & (s <= 1) & (((np.arctan2(py, px) - t0) % TWO_PI) <= dt)
        d = np.where(hit, 0.0, d)
    return d


# ---------------------------------------------------------------- polyline

def _arc_points(ctr, r, t0, dt):
    """Interior vertices of a polygon circumscribing the arc (chords tangent to the circle), so the
    polyline never cuts into the safe range; the arc's ends are the neighbouring segment ends."""
    n = max(1, math.ceil(abs(dt) * r / ARC_STEP))
    step = dt / n
    t = t0 + step * (np.arange(n) + 0.5)
    rr = r / math.cos(step / 2)
    return ctr + rr * np.stack([np.cos(t), np.sin(t)], axis=1)


def _polyline(pieces, start, goal) -> np.ndarray:
    """(M, 3) ENU points along the pieces, altitude linear in horizontal distance."""
    pts = [start[:2]]
    for piece in pieces:
        if piece[0] == "seg":
            pts.extend([piece[1], piece[2]])
        else:
            pts.extend(_arc_points(*piece[1:]))
    pts.append(goal[:2])
    xy = np.array(pts, float)
    keep = np.ones(len(xy), bool)
    keep[1:] = np.hypot(*np.diff(xy, axis=0).T) > 1e-12  # drop the duplicated joints
    xy = xy[keep]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    frac = s / s[-1] if s[-1] > 0 else np.zeros_like(s)
    z = start[2] + frac * (goal[2] - start[2])
    return np.column_stack([xy, z])
