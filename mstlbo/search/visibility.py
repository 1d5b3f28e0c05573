"""The tangent visibility graph searched lazily over a spatial index: the exact 2D optimum of
mstlbo.search.optimum at map scale (issue 22).

The graph is that of :func:`mstlbo.search.optimum.shortest_2d` (its docstring says why it is exact): nodes
are the tangent points of the free common tangents of the circles (poles' safe ranges and the
circles of radius margin round the buildings' convex corners) and of start and goal; edges are those
tangents and the free arcs between angularly consecutive tangent points of a circle. Built whole it
takes K^2 tangents each tested against K obstacles. Here:

* *Lazy*: A* (straight-line distance to the goal, a consistent heuristic, so the first time the goal
  is popped its distance is the optimum) pops nodes; the first time a node of circle ``c`` is
  popped, ``c`` is *expanded*: its tangents to every circle not yet expanded are made and tested
  (those to circles expanded before were made by them), so from then on every edge of every node of
  ``c`` exists, arcs included, and popping in A*'s order is exact. Circles the search never reaches
  (beyond the ellipse of start, goal and the optimum's length) are never expanded.
* *Indexed*: every free-segment test walks only the cells of a uniform grid the segment crosses;
  each cell lists the blockers (pole safe discs, footprint edges grown by the margin) whose
  bounding box, grown by their clearance, overlaps it, so a blocker near the segment is always met.
  A tangent point inside a footprint (deep enough to be farther than the margin from its edges) is
  caught by a point-in-polygon test over the footprints listed in the point's cell.
* *Culled*: a circle ``d`` is skipped, before its four tangents are made, where the segment between
  the two centres passes deeper than the larger radius ``R`` into a pole's safe disc, or into a
  footprint (deeper than ``R - margin``). Every tangent segment between the two circles lies, at each
  parameter t, within (1 - t) r_c + t r_d <= R of the centres' segment at t, so it enters that
  obstacle's safe range. Round each expanded circle, the discs and the footprints' triangles
  (shrunk by those depths) within HORIZON_REACH are projected onto BINS bearings: the nearest
  distance beyond which a bearing is closed (_horizon).
* *Bounded*: paths longer than ``bound`` are not searched for: the tangents between two circles that no
  such path can use are never made (the bound on a path through both, from their centres' distances to
  start and goal, is tested for BLOCK circles near each other at once first, _spatial_order: a block whose
  bound is above it is passed over whole, and so is one the horizon hides over every sector its box spans,
  _block_hidden), and nor are the nodes beyond it. The bound may be tightened between searches
  (Levels.tighten: the circles expanded from then on make fewer tangents, those made before stay, each a
  free one); mstlbo.search.optimum tightens it to the length of a feasible path that weighted A* finds
  first (Levels.search's ``weight``: a path at most that many times the shortest, found expanding far
  fewer circles), then to the top level's own path's, then (for the path round every obstacle) the best
  known. An exact search at the top level bounds the way to the circle it expands, and to those not
  expanded yet, by A*'s own order too (no sooner than the popped node's distance plus heuristic, less the
  heuristic there: _search), which once the search has detoured rules out more of those tangents; and a circle's
  bearing is tested against the horizon of its sector first (_diamond, SECTORS), its arc tangent and bin only
  where that does not hide it.
* *Every level at once*: the overflight branch and bound of mstlbo.search.optimum searches the same map at
  several levels t (the blockers kept: those whose ceiling is above t). Each edge and tangent point
  is made once with its *level*, the highest ceiling among the blockers it enters (inf for one that
  cannot be overflown, or the box left; -inf for none), and a search at t uses the edges of level
  <= t between circles whose ceiling is above t (:class:`Levels`). That is the graph of the blockers
  kept at t but for tangent points of other levels on its circles, which only cut its arcs into
  pieces, so each search is exact, and what a circle's expansion made serves every later search. Only
  blockers that cannot be overflown occlude in the culling.
* *Compiled*: all of it is numba functions. The three Python calls (``AOT_ENTRIES``: the start's and
  goal's levels, the empty graph, the search) are served by the extension mstlbo.cost.aot builds ahead of
  time with the planner's kernels, the others compiled inside them, so a map's plan imports no numba;
  where it is not built (or ``PLAN_AND_FLY_AOT=0``) numba's JIT serves, cached on disk after the first
  compile, and without numba mstlbo.search.optimum keeps its dense graph in numpy.

The tests hold it to :func:`mstlbo.search.optimum.shortest_2d` (the whole graph, numpy) on random maps of
poles and buildings (tests/test_optimum.py).
"""
from __future__ import annotations

import math

import numpy as np

from ..cost import aot

_AOT = aot.load()  # the extension mstlbo.cost.kernels loads too (None: numba's JIT serves, as for the kernels)
njit = None
if _AOT is None:
    try:
        from numba import njit
    except ImportError:  # pragma: no cover - numba is a dependency; without it optimum uses the dense graph
        pass

# Segments may touch their own circles; the same tolerance as mstlbo.search.optimum (m).
TOLERANCE = 1.0e-7
TWO_PI = 2.0 * math.pi
# Grid cell size: this many times the mean spacing of the blockers, within these bounds (m).
CELL_SPACING, CELL_MIN, CELL_MAX = 1.5, 2.0, 50.0

AVAILABLE = _AOT is not None or njit is not None
SOURCE = "ahead of time" if _AOT is not None else "numba JIT" if njit is not None else "none (numpy only)"
# The functions Python calls (Levels): mstlbo.cost.aot exports these; the others are compiled inside them.
AOT_ENTRIES = ("_new_state", "_point_level", "_search")


def _jit(fn):
    if _AOT is not None:
        return _AOT.get(fn)  # an entry's compiled code behind its guard; fn itself for the others (never called)
    return njit(cache=True, nogil=True)(fn) if njit is not None else fn


def _jit_leaf(fn):
    """_jit without numba's reference counting inside (_nrt=False): for the tests of a point, segment or occluder that
    allocate nothing and only read the arrays they are given, called millions of times a search; each call counted
    every array argument in and out (a fifth of a town's search, issue 33)."""
    if _AOT is not None:
        return _AOT.get(fn)
    return njit(cache=True, nogil=True, _nrt=False)(fn) if njit is not None else fn


# ---------------------------------------------------------------- primitives

@_jit
def _pt_seg(px, py, ax, ay, bx, by):
    dx, dy = bx - ax, by - ay
    den = dx * dx + dy * dy
    t = 0.0
    if den > 0.0:
        t = ((px - ax) * dx + (py - ay) * dy) / den
        t = min(max(t, 0.0), 1.0)
    ex, ey = ax + t * dx - px, ay + t * dy - py
    return math.sqrt(ex * ex + ey * ey)


@_jit
def _orient(ax, ay, bx, by, px, py):
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


@_jit
def _seg_seg(ax, ay, bx, by, cx, cy, dx, dy):
    """Distance between segments ab and cd (0 where they cross)."""
    o1, o2 = _orient(ax, ay, bx, by, cx, cy), _orient(ax, ay, bx, by, dx, dy)
    o3, o4 = _orient(cx, cy, dx, dy, ax, ay), _orient(cx, cy, dx, dy, bx, by)
    if ((o1 > 0 and o2 < 0) or (o1 < 0 and o2 > 0)) and ((o3 > 0 and o4 < 0) or (o3 < 0 and o4 > 0)):
        return 0.0
    return min(min(_pt_seg(ax, ay, cx, cy, dx, dy), _pt_seg(bx, by, cx, cy, dx, dy)),
               min(_pt_seg(cx, cy, ax, ay, bx, by), _pt_seg(dx, dy, ax, ay, bx, by)))


@_jit
def _cell_range(lo, hi, g0, cs, n):
    a = int(math.floor((lo - g0) / cs))
    b = int(math.floor((hi - g0) / cs))
    return max(a, 0), min(b, n - 1)


# ---------------------------------------------------------------- the grid

def build_grid(disk_x, disk_y, disk_r, ex0, ey0, ex1, ey1, margin, poly_lo, poly_hi, box):
    """The uniform grid over the box (grown by the largest clearance): CSR lists of the blockers
    (discs 0..D-1, then edges D..) and of the footprints (by bounding box) per cell."""
    lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
    n_items = len(disk_r) + len(ex0)
    grow = max(float(disk_r.max(initial=0.0)), margin) + 1.0
    g0 = lo - grow
    extent = (hi + grow) - g0
    spacing = math.sqrt(extent[0] * extent[1] / max(n_items, 1))
    cs = min(max(CELL_SPACING * spacing, CELL_MIN), CELL_MAX, max(extent.max(), 1e-6))
    nx, ny = int(extent[0] // cs) + 1, int(extent[1] // cs) + 1
    item_lo = np.concatenate([np.column_stack([disk_x - disk_r, disk_y - disk_r]),
                              np.column_stack([np.minimum(ex0, ex1) - margin, np.minimum(ey0, ey1) - margin])]).reshape(-1, 2)
    item_hi = np.concatenate([np.column_stack([disk_x + disk_r, disk_y + disk_r]),
                              np.column_stack([np.maximum(ex0, ex1) + margin, np.maximum(ey0, ey1) + margin])]).reshape(-1, 2)
    start, items = _csr(item_lo, item_hi, g0, cs, nx, ny)
    pstart, pitems = _csr(np.asarray(poly_lo, float).reshape(-1, 2), np.asarray(poly_hi, float).reshape(-1, 2), g0, cs, nx, ny)
    return (float(g0[0]), float(g0[1]), float(cs), nx, ny, start, items, pstart, pitems)


def _csr(lo, hi, g0, cs, nx, ny):
    """Cell -> items whose box [lo, hi] overlaps it, as (start (nx*ny + 1,), items)."""
    i0 = np.clip(np.floor((lo[:, 0] - g0[0]) / cs).astype(np.int64), 0, nx - 1)
    i1 = np.clip(np.floor((hi[:, 0] - g0[0]) / cs).astype(np.int64), 0, nx - 1)
    j0 = np.clip(np.floor((lo[:, 1] - g0[1]) / cs).astype(np.int64), 0, ny - 1)
    j1 = np.clip(np.floor((hi[:, 1] - g0[1]) / cs).astype(np.int64), 0, ny - 1)
    w, h = i1 - i0 + 1, j1 - j0 + 1
    counts = w * h
    owners = np.repeat(np.arange(len(lo), dtype=np.int64), counts)
    local = np.arange(counts.sum(), dtype=np.int64) - np.repeat(np.cumsum(counts) - counts, counts)
    hk = np.repeat(h, counts)
    cells = (np.repeat(i0, counts) + local // hk) * ny + np.repeat(j0, counts) + local % hk
    order = np.argsort(cells, kind="stable")
    start = np.zeros(nx * ny + 1, np.int64)
    np.add.at(start, cells + 1, 1)
    return np.cumsum(start), owners[order]


# ---------------------------------------------------------------- tests against the grid
#
# Every test returns a *level*: the highest ceiling among the blockers the point, segment or arc
# enters (-inf: none; inf: a blocker that cannot be overflown, or the box left). At level t, where
# only the blockers with a ceiling above t are kept, it is free iff its level is <= t. A test stops
# as soon as its level reaches ``cap`` (from there on its answer is not needed), and skips blockers
# that cannot raise it.

@_jit
def _point_level(px, py, dx, dy, dr, dceil, ex0, ey0, ex1, ey1, eceil, margin, pe0, pe1, pceil, box, grid, cap):
    """The level of a point: the highest ceiling among the open discs, grown footprints it lies in."""
    g0x, g0y, cs, nx, ny, start, items, pstart, pitems = grid
    return _point_level_at(px, py, dx, dy, dr, dceil, ex0, ey0, ex1, ey1, eceil, margin, pe0, pe1, pceil, box, g0x, g0y, cs, nx,
                           ny, start, items, pstart, pitems, cap)


@_jit_leaf
def _point_level_at(px, py, dx, dy, dr, dceil, ex0, ey0, ex1, ey1, eceil, margin, pe0, pe1, pceil, box, g0x, g0y, cs, nx, ny,
                    start, items, pstart, pitems, cap):
    """_point_level with the grid's parts passed one by one (taking them out of its tuple costs a reference count
    each, for each of the millions of points a search tests)."""
    if px < box[0] - TOLERANCE or px > box[2] + TOLERANCE or py < box[1] - TOLERANCE or py > box[3] + TOLERANCE:
        return np.inf
    ix, _ = _cell_range(px, px, g0x, cs, nx)
    iy, _ = _cell_range(py, py, g0y, cs, ny)
    cell = ix * ny + iy
    n_disk = len(dr)
    level = -np.inf
    for q in range(start[cell], start[cell + 1]):
        k = items[q]
        if k < n_disk:
            if dceil[k] > level and math.hypot(px - dx[k], py - dy[k]) < dr[k] - TOLERANCE:
                level = dceil[k]
        else:
            e = k - n_disk
            if eceil[e] > level and _pt_seg(px, py, ex0[e], ey0[e], ex1[e], ey1[e]) < margin - TOLERANCE:
                level = eceil[e]
        if level >= cap:
            return level
    for q in range(pstart[cell], pstart[cell + 1]):
        p = pitems[q]
        if pceil[p] <= level:
            continue
        inside = False
        for e in range(pe0[p], pe1[p]):  # crossing number
            y0, y1 = ey0[e], ey1[e]
            if (y0 > py) != (y1 > py):
                if px < ex0[e] + (py - y0) * (ex1[e] - ex0[e]) / (y1 - y0):
                    inside = not inside
        if inside:
            level = pceil[p]
            if level >= cap:
                return level
    return level


@_jit_leaf
def _segment_level(ax, ay, bx, by, dx, dy, dr, dceil, ex0, ey0, ex1, ey1, eceil, margin, box, g0x, g0y, cs, nx, ny, start, items,
                   stamp, cur, cap):
    """The level of a segment against the open discs, grown footprint edges and the box (its ends
    are tested apart, by _point_level). Walks the grid's columns the segment spans and in each the
    rows of its y-range there. (The grid's parts one by one, as _point_level_at.)"""
    if (min(ax, bx) < box[0] - TOLERANCE or max(ax, bx) > box[2] + TOLERANCE
            or min(ay, by) < box[1] - TOLERANCE or max(ay, by) > box[3] + TOLERANCE):
        return np.inf
    n_disk = len(dr)
    level = -np.inf
    x0, x1 = min(ax, bx), max(ax, bx)
    i0, i1 = _cell_range(x0, x1, g0x, cs, nx)
    slope_ok = bx != ax
    eps = 1e-9 * cs
    for ix in range(i0, i1 + 1):
        sx0 = max(x0, g0x + ix * cs)
        sx1 = min(x1, g0x + (ix + 1) * cs)
        if slope_ok:
            ya = ay + (sx0 - ax) * (by - ay) / (bx - ax)
            yb = ay + (sx1 - ax) * (by - ay) / (bx - ax)
        else:
            ya, yb = ay, by
        j0, j1 = _cell_range(min(ya, yb) - eps, max(ya, yb) + eps, g0y, cs, ny)
        for iy in range(j0, j1 + 1):
            cell = ix * ny + iy
            for q in range(start[cell], start[cell + 1]):
                k = items[q]
                if stamp[k] == cur:
                    continue
                stamp[k] = cur
                if k < n_disk:
                    if dceil[k] > level and _pt_seg(dx[k], dy[k], ax, ay, bx, by) < dr[k] - TOLERANCE:
                        level = dceil[k]
                else:
                    e = k - n_disk
                    if eceil[e] > level and _seg_seg(ax, ay, bx, by, ex0[e], ey0[e], ex1[e], ey1[e]) < margin - TOLERANCE:
                        level = eceil[e]
                if level >= cap:
                    return level
    return level



@_jit
def _arc_edge_distance(cx, cy, r, t0, dt, ax, ay, bx, by):
    """Least distance from the CCW arc (centre, radius, t0 through dt) to segment a->b: the same
    candidates as mstlbo.search.optimum.arc_edge_distance (arc ends, the angles of the segment's ends and
    of its normal and their opposites, and crossings)."""
    a0, a1, b0, b1 = ax - cx, ay - cy, bx - cx, by - cy
    abx, aby = b0 - a0, b1 - a1
    normal = math.atan2(abx, -aby)
    best = math.inf
    cands = (t0, t0 + dt, math.atan2(a1, a0), math.atan2(a1, a0) + math.pi, math.atan2(b1, b0),
             math.atan2(b1, b0) + math.pi, normal, normal + math.pi)
    for k in range(8):
        th = cands[k]
        if k >= 2 and ((th - t0) % TWO_PI) > dt + 1e-12:
            continue
        best = min(best, _pt_seg(r * math.cos(th), r * math.sin(th), a0, a1, b0, b1))
    qa = abx * abx + aby * aby
    qb = 2.0 * (a0 * abx + a1 * aby)
    qc = a0 * a0 + a1 * a1 - r * r
    disc = qb * qb - 4.0 * qa * qc
    if disc >= 0.0 and qa > 0.0:
        root = math.sqrt(disc)
        for sgn in (-1.0, 1.0):
            s = (-qb + sgn * root) / (2.0 * qa)
            if 0.0 <= s <= 1.0:
                px, py = a0 + s * abx, a1 + s * aby
                if ((math.atan2(py, px) - t0) % TWO_PI) <= dt:
                    return 0.0
    return best





@_jit
def _arc_hit(mid, cosw, t0, dt):
    """Whether the CCW arc from t0 through dt meets the open angular interval cos(t - mid) > cosw."""
    if cosw >= 1.0:
        return False
    if cosw <= -1.0:
        return True
    half = math.acos(cosw)
    begin = (mid - half - t0) % TWO_PI
    return begin < dt or begin + 2.0 * half > TWO_PI


@_jit
def _arc_level(c, t0, dt, ccx, ccy, ccr, dx, dy, dr, dceil, ex0, ey0, ex1, ey1, eceil, margin, box, grid, cap):
    """The level of the CCW arc of circle c from t0 through dt: against the other open discs (their
    blocked angular intervals, as mstlbo.search.optimum._blocked_intervals), the box, and the footprint
    edges (closer than the margin)."""
    x, y, r = ccx[c], ccy[c], ccr[c]
    g0x, g0y, cs, nx, ny, start, items, pstart, pitems = grid
    n_disk = len(dr)
    if (_arc_hit(math.pi, (x - box[0] + TOLERANCE) / r, t0, dt) or _arc_hit(0.0, (box[2] - x + TOLERANCE) / r, t0, dt)
            or _arc_hit(-math.pi / 2, (y - box[1] + TOLERANCE) / r, t0, dt) or _arc_hit(math.pi / 2, (box[3] - y + TOLERANCE) / r, t0, dt)):
        return np.inf
    level = -np.inf
    i0, i1 = _cell_range(x - r, x + r, g0x, cs, nx)
    j0, j1 = _cell_range(y - r, y + r, g0y, cs, ny)
    for ix in range(i0, i1 + 1):
        for iy in range(j0, j1 + 1):
            cell = ix * ny + iy
            for q in range(start[cell], start[cell + 1]):
                k = items[q]
                if k < n_disk:
                    if dceil[k] <= level:
                        continue
                    d = math.hypot(dx[k] - x, dy[k] - y)
                    if d == 0.0:
                        continue
                    cosw = (r * r + d * d - (dr[k] - TOLERANCE) ** 2) / (2.0 * r * d)
                    if _arc_hit(math.atan2(dy[k] - y, dx[k] - x), cosw, t0, dt):
                        level = dceil[k]
                else:
                    e = k - n_disk
                    if eceil[e] > level and _arc_edge_distance(x, y, r, t0, dt, ex0[e], ey0[e], ex1[e], ey1[e]) < margin - TOLERANCE:
                        level = eceil[e]
                if level >= cap:
                    return level
    return level



# ---------------------------------------------------------------- occlusion culling

BINS = 1024  # angular bins of the horizon round an expanded circle
HORIZON_REACH = 300.0  # occluders farther than this (m) are left out of it (the tangents there are tested): 120 m and 600 m were slower on the benchmark towns


SECTORS = 1024  # sectors of the bearings by their diamond angle (_diamond), each a few of the horizon's bins


@_jit
def _diamond(x, y):
    """The diamond angle of (x, y) in [0, 4): increasing with the bearing as it goes round from the x axis, counter-
    clockwise, without an arc tangent (-1 for the zero vector)."""
    ax, ay = abs(x), abs(y)
    s = ax + ay
    if s == 0.0:
        return -1.0
    if y >= 0.0:
        return y / s if x >= 0.0 else 1.0 + ax / s
    return 2.0 + ay / s if x < 0.0 else 3.0 + x / s


@_jit
def _diamond_bearing(p):
    """The bearing (radians, unwrapped: p of -4..0 or 4..8 a turn below or above) whose diamond angle is p."""
    turns = math.floor(p / 4.0)
    q = p - 4.0 * turns
    if q < 1.0:
        x, y = 1.0 - q, q
    elif q < 2.0:
        x, y = -(q - 1.0), 2.0 - q
    elif q < 3.0:
        x, y = q - 3.0, -(q - 2.0)
    else:
        x, y = q - 3.0, q - 4.0
    th = math.atan2(y, x)
    if th < 0.0:
        th += TWO_PI
    return th + turns * TWO_PI


@_jit
def _sector_bins():
    """(SECTORS, 2) per sector of the diamond angle, the first and last horizon bin (unwrapped: taken modulo BINS)
    that a bearing in it, or in either neighbour, can fall in, with a bin to spare either side: far more than the
    rounding of the diamond angle and of the bearing's bin."""
    out = np.empty((SECTORS, 2), np.int64)
    step = 4.0 / SECTORS
    for j in range(SECTORS):
        out[j, 0] = int(math.floor(_diamond_bearing((j - 1) * step) * (BINS / TWO_PI))) - 1
        out[j, 1] = int(math.floor(_diamond_bearing((j + 2) * step) * (BINS / TWO_PI))) + 1
    return out


@_jit_leaf
def _cover(far, lo, hi, dist):
    """far[k] = min(far[k], dist) for every bin strictly inside the angular interval (lo, hi), lo in
    [0, 2 pi), hi - lo < 2 pi."""
    w = TWO_PI / BINS
    k0 = int(math.floor(lo / w)) + 1
    k1 = int(math.ceil(hi / w)) - 1  # bins [k w, (k + 1) w) with lo < k w and (k + 1) w < hi
    for k in range(k0, k1):
        kk = k % BINS
        if dist < far[kk]:
            far[kk] = dist


@_jit_leaf
def _occlude_disk(far, ox, oy, x, y, r, shrink):
    rr = r - shrink
    if rr <= 0.0:
        return
    vx, vy = x - ox, y - oy
    dd = math.hypot(vx, vy)
    if dd <= rr:
        return
    mid = math.atan2(vy, vx) % TWO_PI
    half = math.asin(rr / dd)
    _cover(far, (mid - half) % TWO_PI, (mid - half) % TWO_PI + 2.0 * half, dd + rr)


@_jit_leaf
def _occlude_triangle(far, ox, oy, tri, tri_in, tri_rho, t, depth):
    rho = tri_rho[t]
    if rho <= depth:
        return
    f = (rho - depth) / rho
    ix, iy = tri_in[t, 0], tri_in[t, 1]
    ref = math.atan2(iy - oy, ix - ox)
    lo, hi, dmax = math.inf, -math.inf, 0.0
    inside = True
    for j in range(3):
        x = ix + f * (tri[t, j, 0] - ix)
        y = iy + f * (tri[t, j, 1] - iy)
        a = (math.atan2(y - oy, x - ox) - ref + math.pi) % TWO_PI - math.pi
        lo, hi = min(lo, a), max(hi, a)
        dmax = max(dmax, math.hypot(x - ox, y - oy))
        x2 = ix + f * (tri[t, (j + 1) % 3, 0] - ix)
        y2 = iy + f * (tri[t, (j + 1) % 3, 1] - iy)
        if _orient(x, y, x2, y2, ox, oy) <= 0.0:  # o on the outer side of an edge (counter-clockwise)
            inside = False
    if inside or hi - lo >= math.pi:
        return  # o inside it (then its own points are blocked anyway), or a bearing range not an interval
    _cover(far, (ref + lo) % TWO_PI, (ref + lo) % TWO_PI + (hi - lo), dmax)


@_jit
def _horizon(ox, oy, shrink, dx, dy, dr, tri, tri_in, tri_rho, margin, far, grid, ostart, oitems, obound, reach):
    """The culling horizon round centre o: far[k] is a distance beyond which the segment from o to any
    point whose bearing lies in bin k passes through the interior of a pole's safe disc shrunk by
    ``shrink``, or a footprint point deeper than ``shrink - margin`` (inside a triangle of the
    footprint shrunk by that much about its incentre). With shrink >= the radii of both circles,
    every tangent segment between them is then blocked (the module docstring, 'Culled'). The
    occluders (listed by the cell of their centre) are taken ring by ring of cells round o, up to
    ``reach`` metres, and no further once every bin is closed nearer than the next ring (an occluder
    farther than that cannot close a bin nearer: its farthest point is farther than its centre).
    A cell is passed over where its occluders can close no bin nearer than it is already closed
    (``obound``, _occluder_bounds): each sets the bins it closes to at least its centre's distance from o,
    which is at least the cell centre's less obound[cell, 0], and closes only bins inside the cone from o
    of the disc of radius obound[cell, 1] round the cell's centre. The horizon is the same, bin for bin;
    a town's far cells lie mostly behind the buildings nearer (issue 33: a quarter of the horizons' time)."""
    far[:] = np.inf
    g0x, g0y, cs, nx, ny, start, items, pstart, pitems = grid
    n_disk = len(dr)
    depth = max(shrink - margin + TOLERANCE, TOLERANCE)
    ci, _ = _cell_range(ox, ox, g0x, cs, nx)
    cj, _ = _cell_range(oy, oy, g0y, cs, ny)
    rings = int(reach / cs) + 1
    w = TWO_PI / BINS
    open_bin = 0
    for ring in range(rings + 1):
        for ix in range(ci - ring, ci + ring + 1):
            if ix < 0 or ix >= nx:
                continue
            step = 1 if (ix == ci - ring or ix == ci + ring) else 2 * ring
            for iy in range(cj - ring, cj + ring + 1, max(step, 1)):
                if iy < 0 or iy >= ny:
                    continue
                cell = ix * ny + iy
                if ostart[cell] == ostart[cell + 1]:
                    continue
                vx, vy = g0x + (ix + 0.5) * cs - ox, g0y + (iy + 0.5) * cs - oy
                dc = math.hypot(vx, vy)
                near = dc - obound[cell, 0]
                if obound[cell, 1] < dc and near > 0.0:
                    half = math.asin(obound[cell, 1] / dc)
                    mid = math.atan2(vy, vx)
                    closed = True
                    for k in range(int(math.floor((mid - half) / w)) - 1, int(math.floor((mid + half) / w)) + 2):
                        if far[k % BINS] > near:  # (a bin to spare either side, over the rounding)
                            closed = False
                            break
                    if closed:
                        continue
                for q in range(ostart[cell], ostart[cell + 1]):
                    k = oitems[q]
                    if k < n_disk:
                        _occlude_disk(far, ox, oy, dx[k], dy[k], dr[k], shrink)
                    else:
                        _occlude_triangle(far, ox, oy, tri, tri_in, tri_rho, k - n_disk, depth)
        # Every bin closed within this ring? (far.max() <= ring * cs, found the sooner from the bin that was open last
        # time: the bins only close, and one open then is likely open still. far.max() over the 1,024 bins each ring
        # was 2.5 % of a town's search.)
        limit = ring * cs
        for i in range(BINS):
            if far[(open_bin + i) % BINS] > limit:
                open_bin = (open_bin + i) % BINS
                break
        else:
            break



# ---------------------------------------------------------------- the search

BLOCK = 32  # circles near each other whose tangents an expansion passes over together (the bound or the horizon)


def _spatial_order(ccx, ccy, cell) -> np.ndarray:
    """The circles' numbers along a Z-order curve over cells of ``cell`` metres (the grid's): BLOCK consecutive ones
    lie near each other, so that a block's box is small and is often hidden whole behind a building (_block_hidden).
    In the circles' own order (the trees, then the footprints' corners) a block's box spans a street or a town."""
    ix = np.floor((ccx - ccx.min()) / cell).astype(np.int64)
    iy = np.floor((ccy - ccy.min()) / cell).astype(np.int64)
    key = np.zeros(len(ccx), np.int64)
    for b in range(21):  # the bits interleaved (2 x 21 bits: cells of a grid 2 million wide)
        key |= ((ix >> b) & 1) << (2 * b) | ((iy >> b) & 1) << (2 * b + 1)
    return np.argsort(key, kind="stable").astype(np.int64)


@_jit_leaf
def _block_hidden(cx, cy, x0, y0, x1, y1, near, coarse) -> bool:
    """Whether every circle whose centre lies in the box (x0, y0)-(x1, y1), ``near`` or more from (cx, cy), is hidden by
    the coarse horizon (_expand's ``coarse``) as its own test would find it: both horizons are nearer than ``near``
    over every sector the box spans as seen from the centre. Not where the centre is in the box or the box spans the
    bearing 0 (its sectors wrap round)."""
    if near <= 0.0 or (x1 > cx and y0 <= cy <= y1):
        return False
    p_lo, p_hi = 4.0, 0.0
    for x, y in ((x0, y0), (x1, y0), (x0, y1), (x1, y1)):
        p = _diamond(x - cx, y - cy)
        p_lo, p_hi = min(p_lo, p), max(p_hi, p)
    lo = min(int(p_lo * (SECTORS / 4.0)), SECTORS - 1)
    hi = min(int(p_hi * (SECTORS / 4.0)), SECTORS - 1)
    limit = near * (1.0 - 1e-9)  # (a circle's own distance, rounded, may be below the box's)
    for j in range(lo, hi + 1):
        if max(coarse[0, j], coarse[1, j]) >= limit:
            return False
    return True


def _blocks(ccx, ccy, ccr, sdist, gdist) -> np.ndarray:
    """(ceil(n / BLOCK), 6) per BLOCK consecutive circles: their centres' bounding box (x0, y0, x1, y1) and the least
    |s d| - 2 r_d and |d g| - 2 r_d over them (_expand)."""
    n = len(ccx)
    m = -(-n // BLOCK)
    pad = m * BLOCK - n

    def grouped(a, fill):
        return np.concatenate([a, np.full(pad, fill)]).reshape(m, BLOCK)

    out = np.column_stack([grouped(ccx, np.inf).min(axis=1), grouped(ccy, np.inf).min(axis=1), grouped(ccx, -np.inf).max(axis=1),
                           grouped(ccy, -np.inf).max(axis=1), grouped(sdist - 2.0 * ccr, np.inf).min(axis=1),
                           grouped(gdist - 2.0 * ccr, np.inf).min(axis=1)])
    return np.ascontiguousarray(out, dtype=np.float64)


@_jit
def _grow_f(a, n, fill):
    if n < len(a):
        return a
    b = np.full(2 * len(a), fill)
    b[:len(a)] = a
    return b


@_jit
def _grow_rows(a, n):
    if n < len(a):
        return a
    b = np.empty((2 * len(a), a.shape[1]))
    b[:len(a)] = a
    return b


@_jit
def _grow_i(a, n):
    if n < len(a):
        return a
    b = np.full(2 * len(a), -1, a.dtype)
    b[:len(a)] = a
    return b


@_jit
def _new_state(ccx, ccy, start_level, goal_level):
    """The graph, empty but for start (node 0, circle K) and goal (node 1, circle K + 1)."""
    n_circ = len(ccx)
    cap, ecap = 1024, 4096
    px, py, pang, plevel = np.empty(cap), np.empty(cap), np.zeros(cap), np.full(cap, -np.inf)
    pcirc, head, circ_next = np.full(cap, -1, np.int64), np.full(cap, -1, np.int64), np.full(cap, -1, np.int64)
    circ_head = np.full(n_circ, -1, np.int64)
    expanded = np.zeros(n_circ, np.bool_)
    e_to, e_kind, e_next = np.full(ecap, -1, np.int64), np.full(ecap, -1, np.int64), np.full(ecap, -1, np.int64)
    e_w, e_level = np.zeros(ecap), np.zeros(ecap)
    counts = np.zeros(8, np.int64)  # nodes, edges, circles expanded, pairs past the culling, tangents tested, kept
    counts[0] = 2
    pcirc[0], pcirc[1] = n_circ - 2, n_circ - 1
    px[0], py[0], px[1], py[1] = ccx[n_circ - 2], ccy[n_circ - 2], ccx[n_circ - 1], ccy[n_circ - 1]
    plevel[0], plevel[1] = start_level, goal_level
    return (px, py, pang, plevel, pcirc, head, circ_next, circ_head, expanded, e_to, e_kind, e_next, e_w, e_level, counts)


@_jit
def _reserve(state, nodes, edges):
    """``state`` with room for ``nodes`` more nodes and ``edges`` more edges: its node and edge arrays doubled until they
    fit (_put_node and _put_edge then only write; the graph's other arrays never grow)."""
    px, py, pang, plevel, pcirc, head, circ_next, circ_head, expanded, e_to, e_kind, e_next, e_w, e_level, counts = state
    while counts[0] + nodes > len(px):
        v = len(px)
        px, py, pang, plevel = _grow_f(px, v, 0.0), _grow_f(py, v, 0.0), _grow_f(pang, v, 0.0), _grow_f(plevel, v, 0.0)
        pcirc, head, circ_next = _grow_i(pcirc, v), _grow_i(head, v), _grow_i(circ_next, v)
    while counts[1] + edges > len(e_to):
        n = len(e_to)
        e_to, e_kind, e_next = _grow_i(e_to, n), _grow_i(e_kind, n), _grow_i(e_next, n)
        e_w, e_level = _grow_f(e_w, n, 0.0), _grow_f(e_level, n, 0.0)
    return (px, py, pang, plevel, pcirc, head, circ_next, circ_head, expanded, e_to, e_kind, e_next, e_w, e_level, counts)


@_jit_leaf
def _put_edge(e_to, e_kind, e_next, e_w, e_level, head, counts, a, b, w, kind, level):
    """Edge a -> b (of length w, kind and level) into the graph's arrays, which have room for it (_reserve)."""
    n = counts[1]
    e_to[n], e_w[n], e_kind[n], e_level[n] = b, w, kind, level
    e_next[n] = head[a]
    head[a] = n
    counts[1] = n + 1


@_jit_leaf
def _put_node(px, py, pang, plevel, pcirc, head, circ_next, circ_head, counts, x, y, ang, level, circ):
    """A tangent point of circle ``circ`` into the graph's arrays, which have room for it (_reserve); its node."""
    v = counts[0]
    px[v], py[v], pang[v], plevel[v], pcirc[v] = x, y, ang, level, circ
    head[v] = -1
    circ_next[v] = circ_head[circ]
    circ_head[circ] = v
    counts[0] = v + 1
    return v


@_jit_leaf
def _own_blocked(px, py, e_prev, e_next, ex0, ey0, ex1, ey1, eceil, margin, cap):
    """Whether a point of a corner's circle lies inside its own grown footprint, closer than the margin to one
    of the corner's two edges, with a ceiling at or above ``cap`` (_point_level would say the same)."""
    if e_prev < 0:
        return False
    for e in (e_prev, e_next):
        if eceil[e] >= cap and _pt_seg(px, py, ex0[e], ey0[e], ex1[e], ey1[e]) < margin - TOLERANCE:
            return True
    return False


@_jit
def _expand(c, state, ccx, ccy, ccr, cact, dx, dy, dr, dceil, ex0, ey0, ex1, ey1, eceil, margin, pe0, pe1, pceil, box, grid,
            tri, tri_in, tri_rho, ostart, oitems, obound, top_cap, stamp, bound, sdist, gdist, own_prev, own_next, blocks, order,
            far_small, far_big, floor, coarse, sectors, r_max):
    """Every edge of circle c, for every level: its tangents to each circle not expanded yet (the
    others made theirs with c) and the arcs between angularly consecutive tangent points of c, each
    with its level; those whose level is at or above ``top_cap`` or the ceiling of one of their
    circles (never part of a graph searched) are left out, and so are the tangents to the circles d
    that no path of length ``bound`` or less can use: one through a point of c and one of d is at
    least min(|s c| + |d g|, |s d| + |c g|) + |c d| - 2 (r_c + r_d) long (``sdist``, ``gdist``: each
    circle's centre's distance to start and goal). ``own_prev``/``own_next``: a building corner's circle's
    two footprint edges (-1: not a corner's), which rule out most of its tangent points in two distances
    (_own_blocked) before a point's whole cell is tested. ``blocks``: per BLOCK circles consecutive in ``order``
    (_spatial_order: near each other), their centres' bounding box and the least |s d| - 2 r_d and |d g| - 2 r_d
    (_blocks), so that a block none of whose circles the bound lets through is passed over whole: the bound above,
    with |c d| at least the distance from c to the box, is no more than any of its circles' own; and so is a block
    that the horizon hides whole (_block_hidden). The tangents kept are put in the graph in the order of their
    circles' numbers, as the loop over the circles in that order put them before. ``floor``: where the search
    expanding c is exact A* at the graph's top level, the distance plus heuristic of the node of c it popped (a little less, for rounding; else
    -inf): a path reaches a point p of c or of a circle not expanded yet no sooner than ``floor`` - |p g| (_search),
    which bounds it more tightly than |s p| once the search has detoured. ``coarse`` (2, SECTORS): filled here, per
    sector of the bearings (_diamond), the farthest of ``far_small``'s and ``far_big``'s horizons over the bins
    ``sectors`` gives it (its own and its neighbours', with a bin to spare), so that most circles hidden behind
    the horizon are passed over without the arc tangent of their bearing (the same ones: where a sector's horizon
    does not hide a circle, its bin's is tested). ``r_max``: the largest of ``ccr`` (_search's, once a search)."""
    n_circ = len(ccr)
    K = n_circ - 2
    counts = state[14]
    # Taken out of the graph's tuple once (the tuple's arrays, read inside the loops, cost a reference count each
    # time); _reserve grows only the node and edge arrays, never these.
    expanded = state[8]
    expanded[c] = True
    g0x, g0y, cs, gnx, gny, gstart, gitems, gpstart, gpitems = grid
    counts[2] += 1
    small = max(margin, 0.0)  # corner circles, start and goal
    # Tangents from c to every circle not expanded yet, but for those hidden behind an obstacle that
    # cannot be overflown, for every tangent (two horizons: circles as small as the margin's, and the rest).
    _horizon(ccx[c], ccy[c], max(ccr[c], small) + TOLERANCE, dx, dy, dr, tri, tri_in, tri_rho, margin, far_small, grid,
             ostart, oitems, obound, HORIZON_REACH)
    _horizon(ccx[c], ccy[c], max(ccr[c], r_max) + TOLERANCE, dx, dy, dr, tri, tri_in, tri_rho, margin, far_big, grid,
             ostart, oitems, obound, HORIZON_REACH)
    for j in range(SECTORS):
        m_small, m_big = 0.0, 0.0
        for k in range(sectors[j, 0], sectors[j, 1] + 1):
            kk = k % BINS
            m_small = max(m_small, far_small[kk])
            m_big = max(m_big, far_big[kk])
        coarse[0, j], coarse[1, j] = m_small, m_big
    cx0, cy0 = ccx[c], ccy[c]
    slack = bound * 1e-9 + 1e-6  # over the rounding of the circles' own tests
    s_c = max(sdist[c], floor - gdist[c])  # (the least distance to a point of c, plus r_c)
    kept = 0  # the tangents kept: their ends, normals and levels, and the other circle
    kept_f = np.empty((256, 11))
    kept_d = np.empty(256, np.int64)
    for blk in range(len(blocks)):
        qx, qy = min(max(cx0, blocks[blk, 0]), blocks[blk, 2]), min(max(cy0, blocks[blk, 1]), blocks[blk, 3])
        near = math.hypot(cx0 - qx, cy0 - qy)
        if bound < np.inf:
            if min(s_c + blocks[blk, 5], gdist[c] + blocks[blk, 4]) + near - 2.0 * ccr[c] > bound + slack:
                continue
        if _block_hidden(cx0, cy0, blocks[blk, 0], blocks[blk, 1], blocks[blk, 2], blocks[blk, 3], near, coarse):
            continue
        for i in range(blk * BLOCK, min((blk + 1) * BLOCK, n_circ)):
            d = order[i]
            if d == c or expanded[d]:
                continue
            bx0, by0 = ccx[d] - ccx[c], ccy[d] - ccy[c]
            dist2 = bx0 * bx0 + by0 * by0
            if bound < np.inf and (min(s_c + gdist[d], max(sdist[d], floor - gdist[d]) + gdist[c])
                                   + math.sqrt(dist2) - 2.0 * (ccr[c] + ccr[d]) > bound):
                continue
            # The sector of d's bearing first, without the arc tangent: hidden beyond the farthest of its bins' horizons.
            p = _diamond(bx0, by0)
            if p >= 0.0:
                f = coarse[0 if ccr[d] <= small else 1, min(int(p * (SECTORS / 4.0)), SECTORS - 1)]
                if f * f < dist2:
                    continue
            bearing = math.atan2(by0, bx0)
            if bearing < 0.0:
                bearing += TWO_PI
            k = min(int(bearing * (BINS / TWO_PI)), BINS - 1)
            f = far_small[k] if ccr[d] <= small else far_big[k]
            if f * f < dist2:  # hidden for every tangent (far is inf where open)
                continue
            counts[3] += 1
            cap = min(min(cact[c], cact[d]), top_cap)
            r1, r2 = ccr[c], ccr[d]
            dd = math.hypot(bx0, by0)
            if dd <= 0.0:
                continue
            ux, uy = bx0 / dd, by0 / dd
            for inner in (False, True):
                if inner and (r1 == 0.0 or r2 == 0.0):
                    continue  # a point's inner and outer tangents are the same lines
                ratio = (r1 + r2 if inner else r1 - r2) / dd
                if abs(ratio) > 1.0 and abs(ratio) < 1.0 + 1e-9:
                    ratio = 1.0 if ratio > 0 else -1.0
                if abs(ratio) > 1.0:
                    continue
                h = math.sqrt(max(1.0 - ratio * ratio, 0.0))
                for s in (1.0, -1.0):
                    if s < 0 and h == 0.0 and (r1 == 0.0 or r2 == 0.0):
                        continue  # the one tangent twice
                    nx_ = ratio * ux - s * h * uy
                    ny_ = ratio * uy + s * h * ux
                    n2x, n2y = (-nx_, -ny_) if inner else (nx_, ny_)
                    ax_, ay_ = ccx[c] + r1 * nx_, ccy[c] + r1 * ny_
                    bx_, by_ = ccx[d] + r2 * n2x, ccy[d] + r2 * n2y
                    counts[4] += 1
                    # The ends first: a test of one grid cell each, where the segment's walks many (a tangent
                    # point inside a footprint or another safe range rules the tangent out before its walk).
                    if _own_blocked(ax_, ay_, own_prev[c], own_next[c], ex0, ey0, ex1, ey1, eceil, margin, cap):
                        continue
                    if _own_blocked(bx_, by_, own_prev[d], own_next[d], ex0, ey0, ex1, ey1, eceil, margin, cap):
                        continue
                    la = _point_level_at(ax_, ay_, dx, dy, dr, dceil, ex0, ey0, ex1, ey1, eceil, margin, pe0, pe1, pceil, box,
                                         g0x, g0y, cs, gnx, gny, gstart, gitems, gpstart, gpitems, cap)
                    if la >= cap:
                        continue
                    lb = _point_level_at(bx_, by_, dx, dy, dr, dceil, ex0, ey0, ex1, ey1, eceil, margin, pe0, pe1, pceil, box,
                                         g0x, g0y, cs, gnx, gny, gstart, gitems, gpstart, gpitems, cap)
                    if lb >= cap:
                        continue
                    counts[6] += 1
                    level = _segment_level(ax_, ay_, bx_, by_, dx, dy, dr, dceil, ex0, ey0, ex1, ey1, eceil, margin, box, g0x,
                                           g0y, cs, gnx, gny, gstart, gitems, stamp, counts[6], cap)
                    if level >= cap:
                        continue
                    level = max(level, max(la, lb))
                    counts[5] += 1
                    if kept == len(kept_d):
                        kept_f = _grow_rows(kept_f, kept)
                        kept_d = _grow_i(kept_d, kept)
                    kept_f[kept, 0], kept_f[kept, 1], kept_f[kept, 2], kept_f[kept, 3] = ax_, ay_, nx_, ny_
                    kept_f[kept, 4], kept_f[kept, 5], kept_f[kept, 6], kept_f[kept, 7] = bx_, by_, n2x, n2y
                    kept_f[kept, 8], kept_f[kept, 9], kept_f[kept, 10] = la, lb, level
                    kept_d[kept] = d
                    kept += 1
    if kept > 1:  # in the order of the circles' numbers (stable: each circle's tangents in the order tested)
        by = np.argsort(kept_d[:kept], kind="mergesort")
        kept_f[:kept] = kept_f[by]
        kept_d[:kept] = kept_d[by]
    # The tangents kept, into the graph in the order found (the nodes and edges as if added one by one above: the
    # loops above leave the graph's tuple alone, which each assignment inside them cost 15 reference counts), room made
    # for all of them first, so that each is only written (a call with the graph's tuple counted its 15 arrays in and
    # out: 632,000 of them across a 10,000-obstacle town).
    state = _reserve(state, 2 * kept, 2 * kept)
    px, py, pang, plevel, pcirc, head, circ_next, circ_head, _exp, e_to, e_kind, e_next, e_w, e_level, _counts = state
    for k in range(kept):
        ax_, ay_, nx_, ny_ = kept_f[k, 0], kept_f[k, 1], kept_f[k, 2], kept_f[k, 3]
        bx_, by_, n2x, n2y = kept_f[k, 4], kept_f[k, 5], kept_f[k, 6], kept_f[k, 7]
        la, lb, level = kept_f[k, 8], kept_f[k, 9], kept_f[k, 10]
        d = kept_d[k]
        if c >= K:
            a_ = c - K  # start (0) or goal (1)
        else:
            a_ = _put_node(px, py, pang, plevel, pcirc, head, circ_next, circ_head, counts, ax_, ay_,
                           math.atan2(ny_, nx_) % TWO_PI, la, c)
        if d >= K:
            b_ = d - K
        else:
            b_ = _put_node(px, py, pang, plevel, pcirc, head, circ_next, circ_head, counts, bx_, by_,
                           math.atan2(n2y, n2x) % TWO_PI, lb, d)
        w = math.hypot(bx_ - ax_, by_ - ay_)
        _put_edge(e_to, e_kind, e_next, e_w, e_level, head, counts, a_, b_, w, 0, level)
        _put_edge(e_to, e_kind, e_next, e_w, e_level, head, counts, b_, a_, w, 0, level)
    # Arcs between angularly consecutive tangent points of c (of every level), with their levels.
    if c < K:
        m = 0
        v = circ_head[c]
        while v >= 0:
            m += 1
            v = circ_next[v]
        if m >= 2:
            on = np.empty(m, np.int64)
            v, k = circ_head[c], 0
            while v >= 0:
                on[k] = v
                k += 1
                v = circ_next[v]
            ang = np.empty(m)
            for k in range(m):
                ang[k] = pang[on[k]]
            on = on[np.argsort(ang, kind="mergesort")]
            cap = min(cact[c], top_cap)
            state = _reserve(state, 0, 2 * m)
            e_to, e_kind, e_next, e_w, e_level = state[9], state[10], state[11], state[12], state[13]
            for k in range(m):
                a_, b_ = on[k], on[(k + 1) % m]
                t0 = pang[a_]
                dt = (pang[b_] - t0) % TWO_PI
                level = max(plevel[a_], plevel[b_])
                if level >= cap:
                    continue
                level = max(level, _arc_level(c, t0, dt, ccx, ccy, ccr, dx, dy, dr, dceil, ex0, ey0, ex1, ey1, eceil, margin, box,
                                              grid, cap))
                if level >= cap:
                    continue
                w = ccr[c] * dt
                _put_edge(e_to, e_kind, e_next, e_w, e_level, head, counts, a_, b_, w, 1, level)
                _put_edge(e_to, e_kind, e_next, e_w, e_level, head, counts, b_, a_, w, -1, level)
    return state


@_jit
def _search(t, state, ccx, ccy, ccr, cact, dx, dy, dr, dceil, ex0, ey0, ex1, ey1, eceil, margin, pe0, pe1, pceil, box, grid,
            tri, tri_in, tri_rho, ostart, oitems, obound, top_cap, stamp, bound, sdist, gdist, own_prev, own_next, blocks, order, weight,
            most, at_top):
    """A* at level t (the blockers with a ceiling above t kept: the edges of level <= t among the
    circles whose ceiling is above t) over the lazily built graph ``state``, which it extends and
    returns. Circles 0..K-1, K = start (a point), K + 1 = goal. Returns (state, length, pred node,
    pred edge): the goal is node 1, the start node 0; length inf: no path. ``weight`` > 1: weighted A*
    (nodes popped by distance + weight x the heuristic), whose path is at most ``weight`` times the
    shortest, found expanding fewer circles; ``most`` >= 0: it gives up (length inf) once it has expanded
    more circles than that. A node is still kept only where its distance plus the heuristic is within
    ``bound``. ``at_top``: t is the graph's top level (no search will be at a higher one).

    Where the search is exact A* (``weight`` 1) at the top level, the node u that expands circle c tells the
    expansion a floor (_expand): every node not popped yet has its shortest distance plus the heuristic at least
    u's, f(u) (consistent heuristic; the lazily made edges are those of every path within the bound), and no node
    of c or of a circle not expanded yet was popped before u; so a path reaches any point p of those circles no
    sooner than f(u) - |p g|, at this level and (with more blockers) at every lower one."""
    n_circ = len(ccr)
    gx, gy = ccx[n_circ - 1], ccy[n_circ - 1]
    far_small = np.empty(BINS)
    far_big = np.empty(BINS)
    coarse = np.empty((2, SECTORS))
    sectors = _sector_bins()
    r_max = ccr.max()  # (once here: every expansion's horizon for the larger circles needs it)
    n = len(state[0])
    dist = np.full(n, np.inf)
    pred = np.full(n, -1, np.int64)
    pedge = np.full(n, -1, np.int64)
    done = np.zeros(n, np.bool_)
    dist[0] = 0.0
    # The open nodes: a binary heap of (key, node) in two arrays, ordered by key then node as heapq orders the tuples
    # (no two entries are equal: a node is pushed again only with a shorter distance), so popped in the same order;
    # heapq's list cost a reference count per push and pop, millions a search.
    hk = np.empty(1024)
    hv = np.empty(1024, np.int64)
    hk[0], hv[0] = weight * math.hypot(state[0][0] - gx, state[1][0] - gy), 0
    hn = 1
    expanded = 0
    # The graph's arrays, taken out of its tuple again only where an expansion may have grown them (each taking
    # costs a reference count, and this loop pops hundreds of thousands of nodes).
    px, py, pcirc, head, e_to, e_next, e_w, e_level = state[0], state[1], state[4], state[5], state[9], state[11], state[12], state[13]
    is_expanded = state[8]
    while hn > 0:
        u = hv[0]
        hn -= 1
        if hn > 0:  # the last entry sifted down from the root
            key, w = hk[hn], hv[hn]
            i = 0
            while True:
                j = 2 * i + 1
                if j >= hn:
                    break
                if j + 1 < hn and (hk[j + 1] < hk[j] or (hk[j + 1] == hk[j] and hv[j + 1] < hv[j])):
                    j += 1
                if hk[j] < key or (hk[j] == key and hv[j] < w):
                    hk[i], hv[i] = hk[j], hv[j]
                    i = j
                else:
                    break
            hk[i], hv[i] = key, w
        if done[u]:
            continue
        done[u] = True
        if u == 1:
            break
        c = pcirc[u]
        if not is_expanded[c]:
            expanded += 1
            if most >= 0 and expanded > most:
                return state, np.inf, pred[:state[14][0]].copy(), pedge[:state[14][0]].copy()
            floor = -np.inf
            if weight == 1.0 and at_top:
                f = dist[u] + math.hypot(px[u] - gx, py[u] - gy)
                floor = f - (1e-9 * abs(f) + 1e-6)  # over the rounding of the distances summed
            state = _expand(c, state, ccx, ccy, ccr, cact, dx, dy, dr, dceil, ex0, ey0, ex1, ey1, eceil, margin, pe0, pe1, pceil,
                            box, grid, tri, tri_in, tri_rho, ostart, oitems, obound, top_cap, stamp, bound, sdist, gdist, own_prev,
                            own_next, blocks, order, far_small, far_big, floor, coarse, sectors, r_max)
            if len(state[0]) > len(dist):
                m = len(dist)
                dist, pred, pedge = _grow_f(dist, m, np.inf), _grow_i(pred, m), _grow_i(pedge, m)
                while len(dist) < len(state[0]):
                    m = len(dist)
                    dist, pred, pedge = _grow_f(dist, m, np.inf), _grow_i(pred, m), _grow_i(pedge, m)
                done2 = np.zeros(len(dist), np.bool_)
                done2[:len(done)] = done
                done = done2
            px, py, pcirc, head, e_to, e_next, e_w, e_level = (state[0], state[1], state[4], state[5], state[9], state[11], state[12],
                                                               state[13])
        e = head[u]
        while e >= 0:
            if e_level[e] <= t:
                v = e_to[e]
                if cact[pcirc[v]] > t:
                    nd = dist[u] + e_w[e]
                    if nd < dist[v]:
                        h = math.hypot(px[v] - gx, py[v] - gy)
                        if nd + h <= bound:  # (a path through v is at least this long)
                            dist[v], pred[v], pedge[v] = nd, u, e
                            if hn == len(hk):
                                hk, hv = _grow_f(hk, hn, 0.0), _grow_i(hv, hn)
                            key = nd + weight * h
                            i = hn
                            hn += 1
                            while i > 0:  # sifted up
                                j = (i - 1) >> 1
                                if key < hk[j] or (key == hk[j] and v < hv[j]):
                                    hk[i], hv[i] = hk[j], hv[j]
                                    i = j
                                else:
                                    break
                            hk[i], hv[i] = key, v
            e = e_next[e]
    n_nodes = state[14][0]
    return state, dist[1], pred[:n_nodes].copy(), pedge[:n_nodes].copy()



def _triangles(rings):
    """The footprints cut into triangles (shapely's constrained Delaunay triangulation), with each
    triangle's incentre and inradius, for the culling horizon; none where shapely cannot (< 2.1)."""
    import shapely

    tri = np.zeros((0, 3, 2))
    if rings and hasattr(shapely, "constrained_delaunay_triangles"):
        # Every footprint's triangles, in order, their outlines' coordinates at once (a loop over the 10,000 parts
        # of a town's 2,700 footprints was 0.12 s of it, issue 33): each a closed ring of four points.
        # The footprints made at once (one ring each, closed as shapely.Polygon closes it; 2,700 one by one: 0.05 s).
        sizes = [len(r) for r in rings]
        shells = shapely.linearrings(np.concatenate(rings), indices=np.repeat(np.arange(len(rings)), sizes))
        parts = shapely.get_parts(shapely.get_parts(shapely.constrained_delaunay_triangles(shapely.polygons(shells))))
        xy = shapely.get_coordinates(shapely.get_exterior_ring(parts))
        if len(xy) == 4 * len(parts):
            tri = np.asarray(xy, float).reshape(len(parts), 4, 2)[:, :3]
        else:  # (not seen) a part that is no triangle: taken as before, by its first three points
            tri = np.array([np.asarray(t.exterior.coords)[:3] for t in parts], float).reshape(-1, 3, 2)
    if not len(tri):
        return np.zeros((0, 3, 2)), np.zeros((0, 2)), np.zeros(0)
    side = np.stack([np.hypot(*(tri[:, (j + 1) % 3] - tri[:, (j + 2) % 3]).T) for j in range(3)], axis=1)  # opposite vertex j
    per = side.sum(axis=1)
    tri_in = (side[:, :, None] * tri).sum(axis=1) / np.where(per > 0, per, 1.0)[:, None]
    u, v = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
    tri_rho = 2.0 * area / np.where(per > 0, per, 1.0)
    return np.ascontiguousarray(tri), np.ascontiguousarray(tri_in), tri_rho




def _occluder_bounds(ostart, oitems, dx, dy, dr, tri, tri_in, grid) -> np.ndarray:
    """(cells, 2) per cell of the grid, of the occluders _horizon lists there (``ostart``, ``oitems``): the farthest
    of their centres (a pole's, a triangle's incentre) from the cell's centre, and the farthest of their points
    (a centre's distance plus the pole's radius, or the triangle's farthest vertex from its incentre); 0 where
    none. (A point may be listed in a cell of the grid's edge that does not hold it, hence distances.)"""
    g0x, g0y, cs, nx, ny = grid[0], grid[1], grid[2], grid[3], grid[4]
    out = np.zeros((nx * ny, 2))
    if not len(oitems):
        return out
    n_disk = len(dr)
    cell = np.repeat(np.arange(nx * ny), np.diff(ostart))
    pole = oitems < n_disk
    t = np.where(pole, 0, oitems - n_disk)
    k = np.where(pole, oitems, 0)
    if len(tri):
        reach = np.hypot(*(tri - tri_in[:, None, :]).transpose(2, 0, 1)).max(axis=1)
        px = np.where(pole, dx[k] if n_disk else 0.0, tri_in[t, 0])
        py = np.where(pole, dy[k] if n_disk else 0.0, tri_in[t, 1])
        ext = np.where(pole, dr[k] if n_disk else 0.0, reach[t])
    else:
        px, py, ext = dx[k], dy[k], dr[k]
    d = np.hypot(px - (g0x + (cell // ny + 0.5) * cs), py - (g0y + (cell % ny + 0.5) * cs))
    np.maximum.at(out[:, 0], cell, d)
    np.maximum.at(out[:, 1], cell, d + ext)
    return out


def _ring_neighbours(pe0, pe1):
    """For the footprints' vertices one after another (footprint w's are pe0[w]:pe1[w]), each one's previous and next
    vertex's index round its own footprint."""
    n = int(pe1[-1]) if len(pe1) else 0
    before, after = np.arange(-1, n - 1, dtype=np.int64), np.arange(1, n + 1, dtype=np.int64)
    before[pe0], after[pe1 - 1] = pe1 - 1, pe0
    return before, after


def _corner_edges(corners, xy0, around, n_circ: int, pole_count: int):
    """Per circle, the indices of the two footprint edges that meet at its corner (the one into it, the one out),
    -1 for the others: where the corner circles are the footprints' convex corners in order (mstlbo.search.optimum's),
    else -1 for all of them. ``xy0``, ``around``: the footprints' vertices one after another and their
    _ring_neighbours."""
    prev, nxt = np.full(n_circ, -1, np.int64), np.full(n_circ, -1, np.int64)
    if not len(xy0):
        return prev, nxt
    before, after = around
    u = xy0 - xy0[before]
    v = xy0[after] - xy0
    convex = np.nonzero(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0] > 1e-12)[0]  # as polygons.convex_corners_outward
    if len(convex) != len(corners) or not np.array_equal(xy0[convex], corners):
        return prev, nxt
    prev[pole_count:pole_count + len(convex)], nxt[pole_count:pole_count + len(convex)] = before[convex], convex
    return prev, nxt


class Levels:
    """The exact 2D shortest paths of mstlbo.search.optimum.shortest_2d among the blockers kept at each
    level t (those whose ceiling is above t), every level searched over one lazily built graph.

    ``centers``/``radii``: the circles, the first ``pole_count`` of them the poles' safe discs
    (blockers), the rest the corner circles of ``walls`` (footprints as (V, 2) counter-clockwise
    arrays, grown by ``margin``); ``circle_ceil``, ``pole_ceil`` (the first pole_count of
    circle_ceil) and ``wall_ceil``: their ceilings, inf for those that cannot be overflown.
    ``top``: the highest level that will be searched (edges above it are never made). ``bound``: only
    paths no longer than this are searched for (the tangents and nodes no such path can use are never
    made, _expand): a search that finds none says there is no path.

    Why one graph serves every level: a tangent, arc or tangent point is made once, with its level,
    the highest ceiling among the blockers it enters (inf: one that cannot be overflown, or the box
    left; -inf: none); at level t the graph is the edges of level <= t between circles whose
    ceiling is above t. That is the tangent graph of the blockers kept at t (shortest_2d's), but
    for tangent points of other levels lying on its circles, which only cut its arcs into pieces,
    and what a circle's expansion makes (all its edges, every level) holds for every later search."""

    def __init__(self, start, goal, centers, radii, circle_ceil, pole_count, box, walls=(), wall_ceil=(), margin=0.0,
                 top=-math.inf, bound=math.inf):
        centers = np.asarray(centers, float).reshape(-1, 2)
        radii = np.asarray(radii, float)
        self.start, self.goal = np.asarray(start, float), np.asarray(goal, float)
        ccx = np.concatenate([centers[:, 0], [self.start[0], self.goal[0]]])
        ccy = np.concatenate([centers[:, 1], [self.start[1], self.goal[1]]])
        ccr = np.concatenate([radii, [0.0, 0.0]])
        cact = np.concatenate([np.asarray(circle_ceil, float).reshape(-1), [np.inf, np.inf]])
        dx, dy, dr = centers[:pole_count, 0].copy(), centers[:pole_count, 1].copy(), radii[:pole_count].copy()
        dceil = cact[:pole_count].copy()
        rings = [np.asarray(w, float) for w in walls]
        wall_ceil = np.asarray(wall_ceil, float).reshape(-1)
        sizes = np.array([len(w) for w in rings], np.int64)
        pe1 = np.cumsum(sizes).astype(np.int64)
        pe0 = (pe1 - sizes).astype(np.int64)
        around = _ring_neighbours(pe0, pe1)  # each vertex's neighbours round its footprint
        if rings:
            xy0 = np.concatenate(rings)
            xy1 = xy0[around[1]]
            poly_lo = np.minimum.reduceat(xy0, pe0, axis=0)
            poly_hi = np.maximum.reduceat(xy0, pe0, axis=0)
            eceil = np.repeat(wall_ceil, sizes)
        else:
            xy0 = xy1 = np.empty((0, 2))
            poly_lo = poly_hi = np.empty((0, 2))
            eceil = np.empty(0)
        ex0, ey0, ex1, ey1 = (np.ascontiguousarray(a) for a in (xy0[:, 0], xy0[:, 1], xy1[:, 0], xy1[:, 1]))
        lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
        grid = build_grid(dx, dy, dr, ex0, ey0, ex1, ey1, margin, poly_lo, poly_hi, (lo, hi))
        # The culling horizon: only blockers that no level overflies occlude (mstlbo.search.visibility, 'Culled').
        tri, tri_in, tri_rho = _triangles([w for w, cl in zip(rings, wall_ceil) if cl == np.inf])
        g0 = np.array([grid[0], grid[1]])
        tall = np.nonzero(dceil == np.inf)[0]
        occ = np.concatenate([np.column_stack([dx[tall], dy[tall]]), tri_in]).reshape(-1, 2)
        ostart, owners = _csr(occ, occ, g0, grid[2], grid[3], grid[4])
        oitems = np.concatenate([tall, pole_count + np.arange(len(tri), dtype=np.int64)]).astype(np.int64)[owners]
        box4 = np.array([lo[0], lo[1], hi[0], hi[1]])
        args = (dx, dy, dr, dceil, ex0, ey0, ex1, ey1, eceil, float(margin), pe0, pe1, wall_ceil.copy(), box4, grid)
        self._start_level, self._goal_level = (
            _point_level(p[0], p[1], *args, np.inf) for p in (self.start, self.goal))
        self._circles = (ccx, ccy, ccr, cact)
        sdist, gdist = np.hypot(ccx - self.start[0], ccy - self.start[1]), np.hypot(ccx - self.goal[0], ccy - self.goal[1])
        own_prev, own_next = _corner_edges(centers[pole_count:], xy0, around, len(ccx), pole_count)
        obound = _occluder_bounds(ostart, oitems, dx, dy, dr, tri, tri_in, grid)
        self._head = args + (tri, tri_in, tri_rho, ostart, oitems, obound, float(np.nextafter(top, np.inf)),
                             np.zeros(len(dr) + len(ex0), np.int64))
        order = _spatial_order(ccx, ccy, grid[2])
        self._tail = (sdist, gdist, own_prev, own_next, _blocks(ccx[order], ccy[order], ccr[order], sdist[order], gdist[order]),
                      order)
        self.bound = float(bound)
        self._top = float(top)
        self._state = _new_state(ccx, ccy, self._start_level, self._goal_level)

    @property
    def _args(self):
        """_search's arguments after the graph and the circles (an exact search, within the bound)."""
        return self._head + (self.bound,) + self._tail + (1.0, -1, False)

    def tighten(self, bound: float) -> None:
        """From now on only paths no longer than ``bound`` (where it is below the bound so far) are searched for:
        the circles expanded from then on make only the tangents such a path can use, and a search that finds
        none raises ValueError. What was made before serves as it is (more edges, each a free one)."""
        self.bound = min(self.bound, float(bound))

    @property
    def counts(self):
        """(nodes, edges, circles expanded, circle pairs past the culling, tangents tested, tangents kept)."""
        return tuple(int(v) for v in self._state[14][:6])

    def search(self, t: float = -math.inf, weight: float = 1.0, most: int = -1):
        """(length, pieces) of the shortest path at level t (<= top) like shortest_2d; raises
        ValueError when no path exists (within the bound). ``weight`` > 1: a path at most that many times
        the shortest, found expanding fewer circles (weighted A*), or ValueError where it has expanded more
        than ``most`` (>= 0) circles first."""
        for name, level in (("start", self._start_level), ("goal", self._goal_level)):
            if level > t:
                raise ValueError(f"no collision-free path: the {name} lies inside a safe range")
        self._state, length, pred, pedge = _search(float(t), self._state, *self._circles, *self._head, self.bound, *self._tail,
                                                   float(weight), int(most), bool(t >= self._top))
        if not math.isfinite(length):
            raise ValueError("no collision-free path from start to goal: the obstacles close off the area")
        px, py, pang, pcirc = self._state[0], self._state[1], self._state[2], self._state[4]
        e_kind = self._state[10]
        ccx, ccy, ccr, _ = self._circles
        pieces, v = [], 1
        while v != 0:
            u = int(pred[v])
            kind = int(e_kind[pedge[v]])
            if kind == 0:
                pieces.append(("seg", np.array([px[u], py[u]]), np.array([px[v], py[v]])))
            else:
                c = int(pcirc[v])
                dt = (pang[v] - pang[u]) % TWO_PI if kind == 1 else -((pang[u] - pang[v]) % TWO_PI)
                prev = pieces[-1] if pieces else None
                if prev is not None and prev[0] == "arc" and prev[5] == c and (prev[4] > 0) == (dt > 0):
                    # the same arc, cut by a tangent point of another level: joined (walking backwards)
                    pieces[-1] = ("arc", prev[1], prev[2], float(pang[u]), prev[4] + float(dt), c)
                else:
                    pieces.append(("arc", np.array([ccx[c], ccy[c]]), float(ccr[c]), float(pang[u]), float(dt), c))
            v = u
        return float(length), [p[:5] for p in pieces[::-1]]


def shortest_indexed(start, goal, centers, radii, pole_count, box, walls=(), margin=0.0):
    """The exact 2D shortest path of mstlbo.search.optimum.shortest_2d over the indexed lazy graph, every
    circle and wall a blocker (see Levels). Returns (length, pieces) like shortest_2d; raises
    ValueError when no path exists."""
    return Levels(start, goal, centers, radii, np.full(len(radii), np.inf), pole_count, box, walls, np.full(len(walls), np.inf),
                  margin).search()


def warm_up() -> None:
    """Compile (or load from numba's cache) the search with the types mstlbo.search.optimum calls it with:
    a pole that can be overflown, one that cannot and a building, searched at two levels. mstlbo.cost.aot
    builds what this compiles (at an editable install, build_backend/aot_backend.py), so that the
    first large map neither waits for the compiler nor imports numba."""
    square = np.array([[4.0, -1.0], [6.0, -1.0], [6.0, 1.0], [4.0, 1.0]])
    centers = np.concatenate([[[2.0, 0.2], [8.0, -0.3]], square])
    radii = np.array([0.5, 0.6, 0.5, 0.5, 0.5, 0.5])
    graph = Levels((0.0, 0.0), (10.0, 0.0), centers, radii, np.array([3.0, np.inf, np.inf, np.inf, np.inf, np.inf]), 2,
                   ((-2.0, -5.0), (12.0, 5.0)), [square], np.array([np.inf]), 0.5, top=3.0)
    graph.search(3.0)
    graph.search(-math.inf)
