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
from .polygons import half_perimeters, polygon_arrays, polygon_penalty, prism_gaps
from .scenario import Scenario

COLLISION_MODELS = ("segment", "paper")
BACKENDS = ("auto", "numba", "numpy")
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


def default_collision_weight(scenario: Scenario) -> float:
    """b2 such that pushing a segment 1 m into any safe range costs at least 10 m of length.

    J2 is normalised by L*K, so the penalty per metre of penetration into obstacle k is
    b2 / (r_S_k * L * K); a fixed b2 would let a long path through many obstacles cut corners.
    A prism's scale is margin + inradius (mstlbo.polygons); crossing a prism at its deepest point
    must also cost more than going round it, at most half its grown perimeter: a thin wall's
    depth alone would not.
    """
    k = scenario.n_obstacles
    if k == 0:
        return 1.0
    lk = (scenario.n_waypoints + 1) * k
    if not scenario.polygons:
        return 10.0 * lk * float(scenario.safe_radii.max())
    scale = max(scenario.safe_radii.max(initial=0.0), polygon_arrays(scenario).rho.max())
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
class PathProblem:
    """A scenario seen as a box-bounded minimisation over (N, D) populations."""

    scenario: Scenario
    collision: str = "segment"
    weights: Weights = field(default_factory=Weights)
    # 'numba': the compiled kernel (mstlbo/kernels.py); 'numpy': the reference below; 'auto': the
    # kernel where numba is installed. Both give the same terms to 1e-9 (tests/test_kernels.py).
    backend: str = "auto"
    # Feasibility first: every row with a penalty costs more than any row without (J plus a constant
    # above every penalty-free J), so the least cost collides only where nothing else was found. For
    # the polish of a run whose least J collided (mstlbo.restarts); the paper's cost otherwise.
    feasibility_first: bool = False

    def __post_init__(self):
        if self.collision not in COLLISION_MODELS:
            raise ValueError(f"collision model must be one of {COLLISION_MODELS}, got {self.collision!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.backend == "numba" and not kernels.AVAILABLE:
            raise ValueError("backend 'numba' needs numba installed (pip install numba)")
        if self.weights.collision is None:
            w = Weights(self.weights.length, default_collision_weight(self.scenario), self.weights.altitude)
            object.__setattr__(self, "weights", w)
        # The scenario's arrays, built once: the cost runs thousands of times a second.
        object.__setattr__(self, "_centers", self.scenario.centers)
        object.__setattr__(self, "_inv_safe", 1.0 / self.scenario.safe_radii)
        object.__setattr__(self, "_ceilings", self.ceilings)
        object.__setattr__(self, "_prisms", polygon_arrays(self.scenario) if self.scenario.polygons else None)
        # The kernel computes the poles' terms (_pole_terms); prisms are added to them in terms(). cost()
        # takes the kernel's weighted sum whole only where there are no prisms.
        kernel = self.backend == "numba" or (self.backend == "auto" and kernels.AVAILABLE)
        sc = self.scenario
        # Each segment of a penalty-free path lies in the box, so its J (b1 x its length) is below this.
        diagonal = float(np.linalg.norm(sc.upper - sc.lower))
        object.__setattr__(self, "_penalty_floor", self.weights.length * (self.n_waypoints + 1) * diagonal)
        object.__setattr__(self, "_kernel", kernel and kernels.kernel_args(
            sc.start, sc.goal, self._centers, self._inv_safe, self._ceilings, sc.z_min, sc.z_max, self.collision == "paper"))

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
            pen = polygons.polygon_penalty_x(x, sc.start, sc.goal, self._prisms, self.collision)
        else:
            p = self.paths(x)
            pen = polygon_penalty(p[:, :-1], p[:, 1:], self._prisms, self.collision)
        t["collision"] = (t["collision"] * (n_seg * len(sc.obstacles)) + pen) / (n_seg * sc.n_obstacles)
        return t

    def _pole_terms(self, x) -> dict[str, np.ndarray]:
        """The terms with the poles alone (J2 normalised by their count)."""
        if self._kernel:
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
        the numpy backend)."""
        if not self._kernel or self._prisms is not None:
            return None
        w = self.weights
        return (*self._kernel, w.length, w.collision, w.altitude, self._penalty_floor if self.feasibility_first else 0.0)

    def evaluate(self, x) -> tuple[np.ndarray, np.ndarray]:
        """J of eq. (1) for each row, and each row's J2 + J3: 0 where neither penalty applies (the
        Evaluator keeps the best such row, mstlbo.budget)."""
        if self._kernel and self._prisms is None:
            w = self.weights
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
        pg = prism_gaps(p, scenario)
        reasons += [f"segment {seg} passes {-pg[seg, k]:.3f} m inside the safe range of polygon {scenario.polygons[k].name!r}"
                    for seg, k in zip(*np.nonzero(pg < -tolerance))]
        gap = np.hstack([gap, pg])
    return float(gap.min()), reasons
