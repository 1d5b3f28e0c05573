"""The path-planning problem: decision vector, the paper's cost (eq. 1-4) and the geometric check.

A solution is the ``n`` interior waypoints flattened as ``[e1, n1, u1, e2, n2, u2, ...]`` (D = 3n),
bounded by the working area and the altitude band. The path is start, waypoints, goal: L = n + 1
segments. Every function here takes a whole population, an (N, D) array, with no Python loop over
individuals.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import kernels, polygons
from .polygons import half_perimeters, polygon_arrays, polygon_penalty, prism_gap_bounds, prism_gaps
from ..world.scenario import Scenario

COLLISION_MODELS = ("segment", "paper")
BACKENDS = ("auto", "numba", "numpy")
# How the compiled cost finds the obstacles a segment may cut into: "grid" (CostGrid), "none" (every
# obstacle, the plain loop), "auto": the grid from GRID_FROM obstacles on.
INDEXES = ("auto", "grid", "none")
# From this many obstacles (poles + prisms) on, the cost visits only those near each segment
# (CostGrid). Below it the plain loop over every obstacle is faster (a scene of 50 costs 1.3-2x more
# per evaluation with the grid, one of 61 plans 25 % faster: docs/benchmarks.md, "The cost over a
# grid"), and the paper's scenes and the built-in one keep the plain loop and their plans bit for bit.
GRID_FROM = 60
# Safe ranges are listed grown by this much, and each segment's walk widened by it (metres): rounding in
# the cell arithmetic (1e-13 m on a 10 km map) can then never leave out a pair whose penalty is not 0.
GRID_SLACK = 1.0e-6
# At most this many cells (the cell grows on a map that would need more).
GRID_MAX_CELLS = 1 << 22
# The paper's J3 is infinite for a segment at or below the ground; a large finite value keeps the
# arithmetic finite and still dwarfs every other term (metres of altitude violation per segment).
GROUND_PENALTY = 1.0e4
# The feasibility check accepts a clearance this much short of the safe range: the penalty's
# optimum lies exactly on the safe circle, where rounding decides the side (metres).
CLEARANCE_TOLERANCE = 1.0e-3


@dataclass(frozen=True)
class Weights:
    """b1 (length), b2 (collision) and b3 (altitude) of eq. (1)."""

    length: float = 1.0
    collision: float | None = None  # None: auto, see default_collision_weight
    altitude: float = 100.0


def default_collision_weight(scenario: Scenario, prisms=None) -> float:
    """b2 such that pushing a segment 1 m into any safe range costs at least 10 m of length.

    J2 is normalised by L*K, so the penalty per metre of penetration into obstacle k is
    b2 / (r_S_k * L * K); a fixed b2 would let a long path through many obstacles cut corners.
    A prism's scale is margin + inradius (mstlbo.cost.polygons); crossing a prism at its deepest point
    must also cost more than going round it, at most half its grown perimeter: a thin wall's
    depth alone would not. ``prisms``: the scenario's polygon_arrays where the caller has them.
    """
    k = scenario.n_obstacles
    if k == 0:
        return 1.0
    lk = (scenario.n_waypoints + 1) * k
    if not scenario.polygons:
        return 10.0 * lk * float(scenario.safe_radii.max())
    scale = max(scenario.safe_radii.max(initial=0.0), (prisms or polygon_arrays(scenario)).rho.max())
    return lk * max(10.0 * float(scale), float(half_perimeters(scenario).max()))


def segment_axis_distance(a, b, centers, ceilings, model="segment"):
    """Horizontal distance from each obstacle axis to each path segment: shape (..., L, K).

    ``a``, ``b``: (..., L, 3) segment ends; ``centers`` (K, 2); ``ceilings`` (K,): the altitude up to
    which the obstacle counts (height + margin; inf for poles taller than the box). Only the part of
    the segment below the ceiling counts; a segment entirely above it is at distance +inf.
    ``model='paper'`` measures to the segment's midpoint, as eq. (3) is written.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    # Contiguous (..., L, 1) components against (K,) obstacle arrays: strided views cost 3x here.
    ax, ay, az = (np.ascontiguousarray(a[..., i])[..., None] for i in range(3))
    bx, by, bz = (np.ascontiguousarray(b[..., i])[..., None] for i in range(3))
    c = np.asarray(centers, float)
    cx, cy = c[:, 0], c[:, 1]
    ceil = np.asarray(ceilings, float)
    if model == "paper":
        mx, my = 0.5 * (ax + bx) - cx, 0.5 * (ay + by) - cy
        d = np.sqrt(mx * mx + my * my)
        return np.where(0.5 * (az + bz) <= ceil, d, np.inf)
    if model != "segment":
        raise ValueError(f"collision model must be one of {COLLISION_MODELS}, got {model!r}")
    abx, aby = bx - ax, by - ay
    denom = abx * abx + aby * aby
    inv = 1.0 / np.where(denom > 0, denom, 1.0)
    # The hot path of every optimiser: (..., L, K) arrays updated in place, no temporaries.
    acx, acy = cx - ax, cy - ay
    t = acx * abx
    t += acy * aby
    t *= inv
    if np.all(np.isinf(ceil)):
        np.maximum(t, 0.0, out=t)
        np.minimum(t, 1.0, out=t)
        empty = None
    else:
        # The sub-interval of t in [0, 1] where z(t) <= ceiling.
        dz = bz - az
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = (ceil - az) / dz
        lo = np.where(dz < 0, np.clip(tc, 0.0, 1.0), 0.0)
        hi = np.where(dz > 0, np.clip(tc, 0.0, 1.0), 1.0)
        empty = np.where(dz == 0, az > ceil, ((dz > 0) & (tc < 0)) | ((dz < 0) & (tc > 1)))
        t = np.minimum(np.maximum(t, lo), hi)
    px = t * abx
    px -= acx
    px *= px
    t *= aby
    t -= acy
    t *= t
    px += t
    d = np.sqrt(px, out=px)
    return d if empty is None else np.where(empty, np.inf, d)


def altitude_violation(z, z_min, z_max):
    """delta of eq. (4) for altitudes ``z`` (any shape), with the infinite case made finite."""
    z = np.asarray(z, float)
    v = np.maximum(z - z_max, 0.0) + np.maximum(z_min - z, 0.0)
    return np.where(z <= 0.0, GROUND_PENALTY, v)


@dataclass(frozen=True)
class CostGrid:
    """A uniform grid over the map listing, per cell, the obstacles whose penalty region overlaps it,
    ascending (CSR: cell c's obstacles are items[start[c]:start[c + 1]]; c = row * nx + column). The
    compiled cost walks the cells each segment crosses (kernels._grid_candidates)."""

    x0: float
    y0: float
    cell: float  # metres
    nx: int
    ny: int
    start: np.ndarray  # (nx * ny + 1,) int64
    items: np.ndarray  # int64

    @property
    def args(self) -> tuple:
        """The kernels' arguments: origin, 1 / cell, nx, ny, the walk's pad in cells, start, items."""
        return (float(self.x0), float(self.y0), 1.0 / self.cell, int(self.nx), int(self.ny), GRID_SLACK / self.cell,
                self.start, self.items)


def cost_grid(boxes: np.ndarray, circles: np.ndarray, area: tuple, cell: float | None = None) -> CostGrid:
    """The grid of the items whose penalty is 0 outside both their box (K, 4: xmin, ymin, xmax, ymax)
    and their circle (K, 3: x, y, radius): a cell lists an item where it overlaps both, grown by
    GRID_SLACK. ``area`` (lower xy, upper xy): what the grid covers besides the items. ``cell``: the
    cell's side (default: half the median of the boxes' shorter sides, at least 1 m: about a pole's
    safe radius, a quarter of a building; measured on street-grid towns, docs/benchmarks.md)."""
    boxes = np.asarray(boxes, float).reshape(-1, 4) + np.array([-1.0, -1.0, 1.0, 1.0]) * GRID_SLACK
    circles = np.asarray(circles, float).reshape(-1, 3)
    k = len(boxes)
    lo = np.minimum(np.asarray(area[0], float)[:2], boxes[:, :2].min(axis=0, initial=np.inf))
    hi = np.maximum(np.asarray(area[1], float)[:2], boxes[:, 2:].max(axis=0, initial=-np.inf))
    if cell is None:
        cell = max(1.0, 0.5 * float(np.median(np.minimum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1])))) if k else 1.0
    span = np.maximum(hi - lo, 1e-9)
    cell = max(float(cell), float(np.sqrt(span[0] * span[1] / GRID_MAX_CELLS)))
    nx, ny = (int(v) for v in np.maximum(np.ceil(span / cell), 1))
    x0, y0 = float(lo[0]), float(lo[1])
    i0 = np.clip(np.floor((boxes[:, 0] - x0) / cell), 0, nx - 1).astype(np.int64)
    i1 = np.clip(np.floor((boxes[:, 2] - x0) / cell), 0, nx - 1).astype(np.int64)
    j0 = np.clip(np.floor((boxes[:, 1] - y0) / cell), 0, ny - 1).astype(np.int64)
    j1 = np.clip(np.floor((boxes[:, 3] - y0) / cell), 0, ny - 1).astype(np.int64)
    ni, nj = i1 - i0 + 1, j1 - j0 + 1
    count = ni * nj
    item = np.repeat(np.arange(k, dtype=np.int64), count)
    local = np.arange(int(count.sum()), dtype=np.int64) - np.repeat(np.cumsum(count) - count, count)
    ci = i0[item] + local % ni[item]
    cj = j0[item] + local // ni[item]
    # The circle overlaps the cell: the distance from its centre to the cell's rectangle.
    cx, cy, r = circles[item, 0], circles[item, 1], circles[item, 2] + GRID_SLACK
    dx = np.maximum(np.maximum(x0 + ci * cell - cx, cx - (x0 + (ci + 1) * cell)), 0.0)
    dy = np.maximum(np.maximum(y0 + cj * cell - cy, cy - (y0 + (cj + 1) * cell)), 0.0)
    keep = dx * dx + dy * dy <= r * r
    c = (cj * nx + ci)[keep]
    item = item[keep]
    order = np.lexsort((item, c))
    start = np.zeros(nx * ny + 1, np.int64)
    np.cumsum(np.bincount(c, minlength=nx * ny), out=start[1:])
    return CostGrid(x0, y0, float(cell), nx, ny, start, np.ascontiguousarray(item[order], dtype=np.int64))


def pole_grid(scenario: Scenario, cell: float | None = None) -> CostGrid:
    """The poles' grid: a pole's penalty is 0 outside its safe disc."""
    c, r = scenario.centers.reshape(-1, 2), scenario.safe_radii
    boxes = np.column_stack([c - r[:, None], c + r[:, None]])
    return cost_grid(boxes, np.column_stack([c, r]), (scenario.lower, scenario.upper), cell)


def prism_boxes(scenario: Scenario, margin: float) -> np.ndarray:
    """(P, 4) each footprint's box (xmin, ymin, xmax, ymax) grown by ``margin``: a prism's penalty is 0
    outside it."""
    return np.array([[*(np.min(q.xy, axis=0) - margin), *(np.max(q.xy, axis=0) + margin)] for q in scenario.polygons],
                    float).reshape(-1, 4)


def prism_grid(scenario: Scenario, arrays, cell: float | None = None) -> CostGrid:
    """The prisms' grid: a prism's penalty is 0 farther than the margin from its footprint, so outside
    the footprint's box grown by the margin and outside its bounding circle grown by it."""
    m = arrays.margin
    circles = np.column_stack([arrays.centers, arrays.bounds + m])
    return cost_grid(prism_boxes(scenario, m), circles, (scenario.lower, scenario.upper), cell)


@dataclass(frozen=True)
class PathProblem:
    """A scenario seen as a box-bounded minimisation over (N, D) populations."""

    scenario: Scenario
    collision: str = "segment"
    weights: Weights = field(default_factory=Weights)
    # 'numba': the compiled kernel (mstlbo/cost/kernels.py); 'numpy': the reference below; 'auto': the
    # kernel where numba is installed. Both give the same terms to 1e-9 (tests/test_kernels.py).
    backend: str = "auto"
    # Feasibility first: every row with a penalty costs more than any row without (J plus a constant
    # above every penalty-free J), so the least cost collides only where nothing else was found. For
    # the polish of a run whose least J collided (mstlbo.optimise.restarts); the paper's cost otherwise.
    feasibility_first: bool = False
    # How the compiled cost finds the obstacles near each segment (INDEXES); the same cost to 1e-12.
    index: str = "auto"
    # The grids' cell side (metres); None: cost_grid's default, from the obstacles' sizes.
    grid_cell: float | None = None

    def __post_init__(self):
        if self.collision not in COLLISION_MODELS:
            raise ValueError(f"collision model must be one of {COLLISION_MODELS}, got {self.collision!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.index not in INDEXES:
            raise ValueError(f"index must be one of {INDEXES}, got {self.index!r}")
        if self.backend == "numba" and not kernels.AVAILABLE:
            raise ValueError("backend 'numba' needs numba installed (pip install numba)")
        # The scenario's arrays, built once: the cost runs thousands of times a second.
        object.__setattr__(self, "_prisms", polygon_arrays(self.scenario) if self.scenario.polygons else None)
        if self.weights.collision is None:
            w = Weights(self.weights.length, default_collision_weight(self.scenario, self._prisms), self.weights.altitude)
            object.__setattr__(self, "weights", w)
        object.__setattr__(self, "_centers", self.scenario.centers)
        object.__setattr__(self, "_inv_safe", 1.0 / self.scenario.safe_radii)
        object.__setattr__(self, "_ceilings", self.ceilings)
        # The kernel computes the poles' terms (_pole_terms); prisms are added to them in terms(). cost()
        # takes the kernel's weighted sum whole only where there are no prisms.
        kernel = self.backend == "numba" or (self.backend == "auto" and kernels.AVAILABLE)
        sc = self.scenario
        # Each segment of a penalty-free path lies in the box, so its J (b1 x its length) is below this.
        diagonal = float(np.linalg.norm(sc.upper - sc.lower))
        object.__setattr__(self, "_penalty_floor", self.weights.length * (self.n_waypoints + 1) * diagonal)
        object.__setattr__(self, "_kernel", kernel and kernels.kernel_args(
            sc.start, sc.goal, self._centers, self._inv_safe, self._ceilings, sc.z_min, sc.z_max, self.collision == "paper"))
        # The grids over the map (CostGrid), for the compiled cost only: the numpy reference visits every pair.
        grid = bool(self._kernel) and (self.index == "grid" or (self.index == "auto" and sc.n_obstacles >= GRID_FROM))
        object.__setattr__(self, "_pole_grid", pole_grid(sc, self.grid_cell).args if grid and len(sc.obstacles) else None)
        object.__setattr__(self, "_prism_grid", (prism_boxes(sc, sc.safety_margin + GRID_SLACK),
                                                 *prism_grid(sc, self._prisms, self.grid_cell).args)
                           if grid and self._prisms is not None and polygons.AVAILABLE else None)

    def feasibility_first_twin(self) -> PathProblem:
        """This problem with ``feasibility_first`` (what dataclasses.replace gives), sharing its arrays and grids,
        which do not depend on it, instead of building them again (on a town's map 0.1-0.2 s; the polish of a run
        whose least cost collided, mstlbo.optimise.restarts)."""
        if self.feasibility_first:
            return self
        import copy

        twin = copy.copy(self)
        object.__setattr__(twin, "feasibility_first", True)
        return twin

    @property
    def indexed(self) -> bool:
        """Whether the cost visits only the obstacles near each segment (the grids, CostGrid)."""
        return self._pole_grid is not None or self._prism_grid is not None

    @property
    def n_waypoints(self) -> int:
        return self.scenario.n_waypoints

    @property
    def dim(self) -> int:
        return 3 * self.n_waypoints

    @property
    def lower(self) -> np.ndarray:
        return np.tile(self.scenario.lower, self.n_waypoints)

    @property
    def upper(self) -> np.ndarray:
        return np.tile(self.scenario.upper, self.n_waypoints)

    @property
    def ceilings(self) -> np.ndarray:
        """Height + margin per obstacle; inf where that reaches the band's top, since no waypoint
        in the decision box can pass over it (and the inf case is the fast path)."""
        c = self.scenario.heights + self.scenario.safety_margin
        return np.where(c >= self.scenario.z_max, np.inf, c)

    def paths(self, x) -> np.ndarray:
        """(N, D) decision vectors -> (N, n + 2, 3) paths, start and goal included."""
        x = np.atleast_2d(np.asarray(x, float))
        p = np.empty((x.shape[0], self.n_waypoints + 2, 3))
        p[:, 0] = self.scenario.start
        p[:, 1:-1] = x.reshape(x.shape[0], self.n_waypoints, 3)
        p[:, -1] = self.scenario.goal
        return p

    def terms(self, x) -> dict[str, np.ndarray]:
        """J1 (length, m), J2 (collision, 0..1) and J3 (altitude violation) for each row of x."""
        t = self._pole_terms(x)
        if self._prisms is None:
            return t
        # J2 is the mean over L segments and K = poles + prisms of each pair's penalty.
        sc, n_seg = self.scenario, self.n_waypoints + 1
        if polygons.AVAILABLE:
            pen = polygons.polygon_penalty_x(x, sc.start, sc.goal, self._prisms, self.collision, self._prism_grid)
        else:
            p = self.paths(x)
            pen = polygon_penalty(p[:, :-1], p[:, 1:], self._prisms, self.collision)
        t["collision"] = (t["collision"] * (n_seg * len(sc.obstacles)) + pen) / (n_seg * sc.n_obstacles)
        return t

    def _pole_terms(self, x) -> dict[str, np.ndarray]:
        """The terms with the poles alone (J2 normalised by their count)."""
        if self._kernel:
            if self._pole_grid is not None:
                return kernels.terms_grid(x, self._kernel, self._pole_grid)
            return kernels.terms(x, *self._kernel)
        p = self.paths(x)
        a, b = p[:, :-1], p[:, 1:]
        step = b - a
        step *= step
        length = np.sqrt(step.sum(axis=-1)).sum(axis=1)
        if self._centers.size:
            d = segment_axis_distance(a, b, self._centers, self._ceilings, self.collision)
            d *= self._inv_safe
            np.subtract(1.0, d, out=d)
            np.maximum(d, 0.0, out=d)
            collision = d.sum(axis=(1, 2)) / (d.shape[1] * d.shape[2])
        else:
            collision = np.zeros(p.shape[0])
        sc = self.scenario
        if self.collision == "paper":
            z_seg = 0.5 * (a[..., 2] + b[..., 2])  # eq. (4): the segment's height, at its centre
            delta = altitude_violation(z_seg, sc.z_min, sc.z_max)
        else:  # the worse end: a segment leaves the band exactly where one of its ends does
            z = p[..., 2]
            if z.min() >= sc.z_min and z.max() <= sc.z_max:  # always so inside the decision box
                return {"length": length, "collision": collision, "altitude": np.zeros(len(p))}
            dp = altitude_violation(z, sc.z_min, sc.z_max)
            delta = np.maximum(dp[:, :-1], dp[:, 1:])
        return {"length": length, "collision": collision, "altitude": delta.sum(axis=1)}

    def combine(self, terms: dict[str, np.ndarray]) -> np.ndarray:
        w = self.weights
        return w.length * terms["length"] + w.collision * terms["collision"] + w.altitude * terms["altitude"]

    def cost(self, x) -> np.ndarray:
        """J of eq. (1) for each row: shape (N,)."""
        return self.evaluate(x)[0]

    def compiled_spec(self) -> tuple | None:
        """The cost kernel's arguments, weights and feasibility-first constant, for an optimiser step
        compiled whole (kernels.mstlbo_step); None where the cost is not the kernel's alone (prisms,
        the numpy backend, the grid over a map: the optimiser's loop in Python then, the same arithmetic)."""
        if not self._kernel or self._prisms is not None or self._pole_grid is not None:
            return None
        w = self.weights
        return (*self._kernel, w.length, w.collision, w.altitude, self._penalty_floor if self.feasibility_first else 0.0)

    def evaluate(self, x) -> tuple[np.ndarray, np.ndarray]:
        """J of eq. (1) for each row, and each row's J2 + J3: 0 where neither penalty applies (the
        Evaluator keeps the best such row, mstlbo.optimise.budget)."""
        if self._kernel and self._prisms is None:
            w = self.weights
            if self._pole_grid is not None:
                f, violation = kernels.evaluate_grid(x, self._kernel, self._pole_grid, (w.length, w.collision, w.altitude))
            else:
                f, violation = kernels.evaluate(x, self._kernel, (w.length, w.collision, w.altitude))
        else:
            t = self.terms(x)
            f, violation = self.combine(t), t["collision"] + t["altitude"]
        if self.feasibility_first:
            f = np.where(violation > 0.0, f + self._penalty_floor, f)
        return f, violation


@dataclass(frozen=True)
class Feasibility:
    feasible: bool
    min_clearance: float  # metres from the path to the nearest safe-range circle (negative: inside)
    reasons: tuple[str, ...]


def check_path(scenario: Scenario, path, tolerance: float = CLEARANCE_TOLERANCE) -> Feasibility:
    """Geometric check of one path ((M, 3) ENU points), apart from any cost weights.

    Every segment keeps at least radius + margin from every obstacle axis (where it is below the
    obstacle's height + margin), and every point stays inside the area and the altitude band.
    """
    p = np.asarray(path, float)
    clearance, reasons = clearance_check(scenario, p, tolerance)
    lo, hi = scenario.lower, scenario.upper
    tol = 1e-6
    for i, q in enumerate(p):
        if not (lo[0] - tol <= q[0] <= hi[0] + tol and lo[1] - tol <= q[1] <= hi[1] + tol):
            reasons.append(f"point {i} lies outside the area")
        if not lo[2] - tol <= q[2] <= hi[2] + tol:
            reasons.append(f"point {i} at {q[2]:.2f} m is outside the altitude band [{lo[2]}, {hi[2]}]")
    return Feasibility(not reasons, clearance, tuple(reasons))


def clearance_check(scenario: Scenario, path, tolerance: float = CLEARANCE_TOLERANCE) -> tuple[float, list[str]]:
    """The obstacle part of check_path alone, for any polyline (take-off climbs and returns that
    leave the altitude band included): (minimum clearance to the safe ranges, reasons it fails)."""
    p = np.asarray(path, float)
    if not scenario.n_obstacles or len(p) < 2:
        return math.inf, []
    d = segment_axis_distance(p[:-1], p[1:], scenario.centers, scenario.heights + scenario.safety_margin)
    gap = d - scenario.safe_radii
    reasons = [f"segment {seg} passes {-gap[seg, k]:.3f} m inside the safe range of obstacle {k}"
               for seg, k in zip(*np.nonzero(gap < -tolerance))]
    if scenario.polygons:
        # Measured with shapely only where it can matter (on a map, a few pairs of thousands): the pairs
        # whose lower bound is below every pair's upper bound (the least gap is among them) or below
        # -tolerance (every pair that fails is); the others keep their lower bound, above both.
        lower, upper = prism_gap_bounds(p, scenario)
        need = lower <= max(float(upper.min(initial=math.inf)), -tolerance)
        pg = np.where(need, prism_gaps(p, scenario, pairs=need), lower)
        reasons += [f"segment {seg} passes {-pg[seg, k]:.3f} m inside the safe range of polygon {scenario.polygons[k].name!r}"
                    for seg, k in zip(*np.nonzero(pg < -tolerance))]
        gap = np.hstack([gap, pg])
    return float(gap.min()), reasons
