"""The tangent visibility graph searched lazily over a spatial index: the exact 2D optimum of
mstlbo.optimum at map scale (issue 22).

The graph is that of :func:`mstlbo.optimum.shortest_2d` (its docstring says why it is exact): nodes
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
* *Compiled*: all of it is one numba function (cached on disk after the first compile).

The tests hold it to :func:`mstlbo.optimum.shortest_2d` (the whole graph, numpy) on random maps of
poles and buildings (tests/test_optimum.py).
"""
from __future__ import annotations

import heapq
import math

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency; without it optimum uses the dense graph
    njit = None

# Segments may touch their own circles; the same tolerance as mstlbo.optimum (m).
TOLERANCE = 1.0e-7
TWO_PI = 2.0 * math.pi
# Grid cell size: this many times the mean spacing of the blockers, within these bounds (m).
CELL_SPACING, CELL_MIN, CELL_MAX = 1.5, 2.0, 50.0

AVAILABLE = njit is not None


def _jit(fn):
    return njit(cache=True, nogil=True)(fn) if AVAILABLE else fn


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

@_jit
def _point_free(px, py, dx, dy, dr, ex0, ey0, ex1, ey1, margin, pe0, pe1, box, grid):
    """Whether a point lies outside every open disc, every grown footprint and inside the box."""
    if px < box[0] - TOLERANCE or px > box[2] + TOLERANCE or py < box[1] - TOLERANCE or py > box[3] + TOLERANCE:
        return False
    g0x, g0y, cs, nx, ny, start, items, pstart, pitems = grid
    ix, _ = _cell_range(px, px, g0x, cs, nx)
    iy, _ = _cell_range(py, py, g0y, cs, ny)
    cell = ix * ny + iy
    n_disk = len(dr)
    for q in range(start[cell], start[cell + 1]):
        k = items[q]
        if k < n_disk:
            if math.hypot(px - dx[k], py - dy[k]) < dr[k] - TOLERANCE:
                return False
        else:
            e = k - n_disk
            if _pt_seg(px, py, ex0[e], ey0[e], ex1[e], ey1[e]) < margin - TOLERANCE:
                return False
    for q in range(pstart[cell], pstart[cell + 1]):
        p = pitems[q]
        inside = False
        for e in range(pe0[p], pe1[p]):  # crossing number
            y0, y1 = ey0[e], ey1[e]
            if (y0 > py) != (y1 > py):
                if px < ex0[e] + (py - y0) * (ex1[e] - ex0[e]) / (y1 - y0):
                    inside = not inside
        if inside:
            return False
    return True


@_jit
def _segment_free(ax, ay, bx, by, dx, dy, dr, ex0, ey0, ex1, ey1, margin, box, grid, stamp, cur):
    """Whether the segment stays out of every open disc and grown footprint edge and in the box
    (its ends checked apart, by _point_free). Walks the grid's columns the segment spans and in each
    the rows of its y-range there."""
    if (min(ax, bx) < box[0] - TOLERANCE or max(ax, bx) > box[2] + TOLERANCE
            or min(ay, by) < box[1] - TOLERANCE or max(ay, by) > box[3] + TOLERANCE):
        return False
    g0x, g0y, cs, nx, ny, start, items, pstart, pitems = grid
    n_disk = len(dr)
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
                    if _pt_seg(dx[k], dy[k], ax, ay, bx, by) < dr[k] - TOLERANCE:
                        return False
                else:
                    e = k - n_disk
                    if _seg_seg(ax, ay, bx, by, ex0[e], ey0[e], ex1[e], ey1[e]) < margin - TOLERANCE:
                        return False
    return True


@_jit
def _arc_edge_distance(cx, cy, r, t0, dt, ax, ay, bx, by):
    """Least distance from the CCW arc (centre, radius, t0 through dt) to segment a->b: the same
    candidates as mstlbo.optimum.arc_edge_distance (arc ends, the angles of the segment's ends and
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
def _arc_free(c, t0, dt, ccx, ccy, ccr, dx, dy, dr, ex0, ey0, ex1, ey1, margin, box, grid):
    """Whether the CCW arc of circle c from t0 through dt stays out of the other open discs (their
    blocked angular intervals, as mstlbo.optimum._blocked_intervals), inside the box and farther
    than the margin from every footprint edge."""
    x, y, r = ccx[c], ccy[c], ccr[c]
    g0x, g0y, cs, nx, ny, start, items, pstart, pitems = grid
    n_disk = len(dr)

    def hit(mid, cosw):
        if cosw >= 1.0:
            return False
        if cosw <= -1.0:
            return True
        half = math.acos(cosw)
        begin = (mid - half - t0) % TWO_PI
        return begin < dt or begin + 2.0 * half > TWO_PI

    sides = ((math.pi, x - box[0]), (0.0, box[2] - x), (-math.pi / 2, y - box[1]), (math.pi / 2, box[3] - y))
    for s in range(4):
        if hit(sides[s][0], (sides[s][1] + TOLERANCE) / r):
            return False
    i0, i1 = _cell_range(x - r, x + r, g0x, cs, nx)
    j0, j1 = _cell_range(y - r, y + r, g0y, cs, ny)
    for ix in range(i0, i1 + 1):
        for iy in range(j0, j1 + 1):
            cell = ix * ny + iy
            for q in range(start[cell], start[cell + 1]):
                k = items[q]
                if k < n_disk:
                    d = math.hypot(dx[k] - x, dy[k] - y)
                    if d == 0.0:
                        continue
                    cosw = (r * r + d * d - (dr[k] - TOLERANCE) ** 2) / (2.0 * r * d)
                    if hit(math.atan2(dy[k] - y, dx[k] - x), cosw):
                        return False
                else:
                    e = k - n_disk
                    if _arc_edge_distance(x, y, r, t0, dt, ex0[e], ey0[e], ex1[e], ey1[e]) < margin - TOLERANCE:
                        return False
    return True


# ---------------------------------------------------------------- occlusion culling

BINS = 1024  # angular bins of the horizon round an expanded circle
HORIZON_REACH = 300.0  # occluders farther than this (m) are left out of it (the tangents there are tested): 120 m and 600 m were slower on the benchmark towns


@_jit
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


@_jit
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


@_jit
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
def _horizon(ox, oy, shrink, dx, dy, dr, tri, tri_in, tri_rho, margin, far, grid, ostart, oitems, reach):
    """The culling horizon round centre o: far[k] is a distance beyond which the segment from o to any
    point whose bearing lies in bin k passes through the interior of a pole's safe disc shrunk by
    ``shrink``, or a footprint point deeper than ``shrink - margin`` (inside a triangle of the
    footprint shrunk by that much about its incentre). With shrink >= the radii of both circles,
    every tangent segment between them is then blocked (the module docstring, 'Culled'). The
    occluders (listed by the cell of their centre) are taken ring by ring of cells round o, up to
    ``reach`` metres, and no further once every bin is closed nearer than the next ring (an occluder
    farther than that cannot close a bin nearer: its farthest point is farther than its centre)."""
    far[:] = np.inf
    g0x, g0y, cs, nx, ny, start, items, pstart, pitems = grid
    n_disk = len(dr)
    depth = max(shrink - margin + TOLERANCE, TOLERANCE)
    ci, _ = _cell_range(ox, ox, g0x, cs, nx)
    cj, _ = _cell_range(oy, oy, g0y, cs, ny)
    rings = int(reach / cs) + 1
    for ring in range(rings + 1):
        for ix in range(ci - ring, ci + ring + 1):
            if ix < 0 or ix >= nx:
                continue
            step = 1 if (ix == ci - ring or ix == ci + ring) else 2 * ring
            for iy in range(cj - ring, cj + ring + 1, max(step, 1)):
                if iy < 0 or iy >= ny:
                    continue
                cell = ix * ny + iy
                for q in range(ostart[cell], ostart[cell + 1]):
                    k = oitems[q]
                    if k < n_disk:
                        _occlude_disk(far, ox, oy, dx[k], dy[k], dr[k], shrink)
                    else:
                        _occlude_triangle(far, ox, oy, tri, tri_in, tri_rho, k - n_disk, depth)
        if far.max() <= ring * cs:
            break


# ---------------------------------------------------------------- the search

@_jit
def _grow_f(a, n):
    if n < len(a):
        return a
    b = np.empty(2 * len(a), a.dtype)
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
def _search(ccx, ccy, ccr, dx, dy, dr, ex0, ey0, ex1, ey1, margin, pe0, pe1, box, grid, tri, tri_in, tri_rho, ostart, oitems):
    """A* over the lazily built tangent graph. Circles 0..K-1, K = start (a point), K + 1 = goal.
    Returns (length, pred node, pred edge kind, node x, y, circle, angle, counts): kind 0 a segment,
    1 a CCW arc, -1 a CW arc; the goal is node 1, the start node 0; length inf: no path. counts:
    (circles expanded, circle pairs past the culling, tangents tested, tangents free), for profiling."""
    n_circ = len(ccr)
    K = n_circ - 2
    gx, gy = ccx[K + 1], ccy[K + 1]
    cap = 1024
    px = np.empty(cap)
    py = np.empty(cap)
    pcirc = np.full(cap, -1, np.int64)
    pang = np.zeros(cap)
    head = np.full(cap, -1, np.int64)
    circ_next = np.full(cap, -1, np.int64)  # the next node on the same circle
    circ_head = np.full(n_circ, -1, np.int64)
    ecap = 4096
    e_to = np.empty(ecap, np.int64)
    e_w = np.empty(ecap)
    e_kind = np.empty(ecap, np.int64)
    e_next = np.empty(ecap, np.int64)
    n_nodes, n_edges = 2, 0
    px[0], py[0], pcirc[0] = ccx[K], ccy[K], K
    px[1], py[1], pcirc[1] = gx, gy, K + 1
    expanded = np.zeros(n_circ, np.bool_)
    stamp = np.zeros(len(dr) + len(ex0), np.int64)
    cur = 0
    small = max(margin, 0.0)  # corner circles, start and goal
    r_max = ccr.max()
    far_small = np.empty(BINS)
    far_big = np.empty(BINS)
    n_pairs = n_tests = n_free = 0
    dist = np.full(cap, np.inf)
    pred = np.full(cap, -1, np.int64)
    pkind = np.zeros(cap, np.int64)
    done = np.zeros(cap, np.bool_)
    dist[0] = 0.0
    heap = [(math.hypot(px[0] - gx, py[0] - gy), np.int64(0))]
    while heap:
        _, u = heapq.heappop(heap)
        if done[u]:
            continue
        done[u] = True
        if u == 1:
            break
        c = pcirc[u]
        if not expanded[c]:
            expanded[c] = True
            # Tangents from c to every circle not expanded yet (the others made theirs with c), but for
            # those hidden behind an obstacle for every tangent (two horizons: circles as small as the
            # margin's, and the rest).
            _horizon(ccx[c], ccy[c], max(ccr[c], small) + TOLERANCE, dx, dy, dr, tri, tri_in, tri_rho, margin, far_small, grid,
                     ostart, oitems, HORIZON_REACH)
            _horizon(ccx[c], ccy[c], max(ccr[c], r_max) + TOLERANCE, dx, dy, dr, tri, tri_in, tri_rho, margin, far_big, grid,
                     ostart, oitems, HORIZON_REACH)
            for d in range(n_circ):
                if d == c or expanded[d]:
                    continue
                bx0, by0 = ccx[d] - ccx[c], ccy[d] - ccy[c]
                bearing = math.atan2(by0, bx0)
                if bearing < 0.0:
                    bearing += TWO_PI
                k = min(int(bearing * (BINS / TWO_PI)), BINS - 1)
                f = far_small[k] if ccr[d] <= small else far_big[k]
                if f * f < bx0 * bx0 + by0 * by0:  # hidden for every tangent (far is inf where open)
                    continue
                n_pairs += 1
                r1, r2 = ccr[c], ccr[d]
                vx, vy = ccx[d] - ccx[c], ccy[d] - ccy[c]
                dd = math.hypot(vx, vy)
                if dd <= 0.0:
                    continue
                ux, uy = vx / dd, vy / dd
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
                        cur += 1
                        n_tests += 1
                        if not _segment_free(ax_, ay_, bx_, by_, dx, dy, dr, ex0, ey0, ex1, ey1, margin, box, grid, stamp, cur):
                            continue
                        if not _point_free(ax_, ay_, dx, dy, dr, ex0, ey0, ex1, ey1, margin, pe0, pe1, box, grid):
                            continue
                        if not _point_free(bx_, by_, dx, dy, dr, ex0, ey0, ex1, ey1, margin, pe0, pe1, box, grid):
                            continue
                        n_free += 1
                        ends = np.empty(2, np.int64)
                        for side in range(2):
                            circ = c if side == 0 else d
                            if circ >= K:
                                ends[side] = circ - K  # start (0) or goal (1)
                                continue
                            v = n_nodes
                            n_nodes += 1
                            if v >= len(px):
                                px, py, pang, dist = _grow_f(px, v), _grow_f(py, v), _grow_f(pang, v), _grow_f(dist, v)
                                pcirc, head, circ_next = _grow_i(pcirc, v), _grow_i(head, v), _grow_i(circ_next, v)
                                pred, pkind = _grow_i(pred, v), _grow_i(pkind, v)
                                done2 = np.zeros(len(px), np.bool_)
                                done2[:v] = done[:v]
                                done = done2
                            if side == 0:
                                px[v], py[v], pang[v] = ax_, ay_, math.atan2(ny_, nx_) % TWO_PI
                            else:
                                px[v], py[v], pang[v] = bx_, by_, math.atan2(n2y, n2x) % TWO_PI
                            pcirc[v] = circ
                            head[v] = -1
                            dist[v] = np.inf
                            done[v] = False
                            circ_next[v] = circ_head[circ]
                            circ_head[circ] = v
                            ends[side] = v
                        w = math.hypot(bx_ - ax_, by_ - ay_)
                        for a_, b_ in ((ends[0], ends[1]), (ends[1], ends[0])):
                            if n_edges >= len(e_to):
                                e_to, e_kind, e_next = _grow_i(e_to, n_edges), _grow_i(e_kind, n_edges), _grow_i(e_next, n_edges)
                                e_w = _grow_f(e_w, n_edges)
                            e_to[n_edges], e_w[n_edges], e_kind[n_edges] = b_, w, 0
                            e_next[n_edges] = head[a_]
                            head[a_] = n_edges
                            n_edges += 1
            # Arcs between angularly consecutive tangent points of c, where free.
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
                    for k in range(m):
                        a_, b_ = on[k], on[(k + 1) % m]
                        t0 = pang[a_]
                        dt = (pang[b_] - t0) % TWO_PI
                        if not _arc_free(c, t0, dt, ccx, ccy, ccr, dx, dy, dr, ex0, ey0, ex1, ey1, margin, box, grid):
                            continue
                        w = ccr[c] * dt
                        for x_, y_, kind in ((a_, b_, 1), (b_, a_, -1)):
                            if n_edges >= len(e_to):
                                e_to, e_kind, e_next = _grow_i(e_to, n_edges), _grow_i(e_kind, n_edges), _grow_i(e_next, n_edges)
                                e_w = _grow_f(e_w, n_edges)
                            e_to[n_edges], e_w[n_edges], e_kind[n_edges] = y_, w, kind
                            e_next[n_edges] = head[x_]
                            head[x_] = n_edges
                            n_edges += 1
        e = head[u]
        while e >= 0:
            v = e_to[e]
            nd = dist[u] + e_w[e]
            if nd < dist[v]:
                dist[v], pred[v], pkind[v] = nd, u, e_kind[e]
                heapq.heappush(heap, (nd + math.hypot(px[v] - gx, py[v] - gy), v))
            e = e_next[e]
    return dist[1], pred[:n_nodes], pkind[:n_nodes], px[:n_nodes], py[:n_nodes], pcirc[:n_nodes], pang[:n_nodes], (expanded.sum(), n_pairs, n_tests, n_free)


def _triangles(rings):
    """The footprints cut into triangles (shapely's constrained Delaunay triangulation), with each
    triangle's incentre and inradius, for the culling horizon; none where shapely cannot (< 2.1)."""
    import shapely

    tris = []
    if rings and hasattr(shapely, "constrained_delaunay_triangles"):
        for part in shapely.get_parts(shapely.constrained_delaunay_triangles([shapely.Polygon(r) for r in rings])):
            for t in shapely.get_parts(part):
                xy = np.asarray(t.exterior.coords)[:3]
                tris.append(xy)
    if not tris:
        return np.zeros((0, 3, 2)), np.zeros((0, 2)), np.zeros(0)
    tri = np.array(tris, float)
    side = np.stack([np.hypot(*(tri[:, (j + 1) % 3] - tri[:, (j + 2) % 3]).T) for j in range(3)], axis=1)  # opposite vertex j
    per = side.sum(axis=1)
    tri_in = (side[:, :, None] * tri).sum(axis=1) / np.where(per > 0, per, 1.0)[:, None]
    u, v = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
    tri_rho = 2.0 * area / np.where(per > 0, per, 1.0)
    return np.ascontiguousarray(tri), np.ascontiguousarray(tri_in), tri_rho


def shortest_indexed(start, goal, centers, radii, pole_count, box, walls=(), margin=0.0):
    """The exact 2D shortest path of mstlbo.optimum.shortest_2d over the indexed lazy graph:
    circles ``centers``/``radii`` whose first ``pole_count`` are the poles' safe discs (blockers) and
    the rest corner circles of ``walls`` (footprints as (V, 2) counter-clockwise arrays), grown by
    ``margin``. Returns (length, pieces) like shortest_2d; raises ValueError when no path exists."""
    centers = np.asarray(centers, float).reshape(-1, 2)
    radii = np.asarray(radii, float)
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    ccx = np.concatenate([centers[:, 0], [start[0], goal[0]]])
    ccy = np.concatenate([centers[:, 1], [start[1], goal[1]]])
    ccr = np.concatenate([radii, [0.0, 0.0]])
    dx, dy, dr = centers[:pole_count, 0].copy(), centers[:pole_count, 1].copy(), radii[:pole_count].copy()
    rings = [np.asarray(w, float) for w in walls]
    pe1 = np.cumsum([len(w) for w in rings]).astype(np.int64)
    pe0 = (pe1 - np.array([len(w) for w in rings], np.int64)).astype(np.int64)
    if rings:
        xy0 = np.concatenate(rings)
        xy1 = np.concatenate([np.roll(w, -1, axis=0) for w in rings])
        poly_lo = np.array([w.min(axis=0) for w in rings])
        poly_hi = np.array([w.max(axis=0) for w in rings])
    else:
        xy0 = xy1 = np.empty((0, 2))
        poly_lo = poly_hi = np.empty((0, 2))
    ex0, ey0, ex1, ey1 = (np.ascontiguousarray(a) for a in (xy0[:, 0], xy0[:, 1], xy1[:, 0], xy1[:, 1]))
    lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
    grid = build_grid(dx, dy, dr, ex0, ey0, ex1, ey1, margin, poly_lo, poly_hi, (lo, hi))
    tri, tri_in, tri_rho = _triangles(rings)
    g0 = np.array([grid[0], grid[1]])
    occ = np.concatenate([np.column_stack([dx, dy]), tri_in]).reshape(-1, 2)
    ostart, oitems = _csr(occ, occ, g0, grid[2], grid[3], grid[4])
    box4 = np.array([lo[0], lo[1], hi[0], hi[1]])
    for name, p in (("start", start), ("goal", goal)):
        if not _point_free(p[0], p[1], dx, dy, dr, ex0, ey0, ex1, ey1, float(margin), pe0, pe1, box4, grid):
            raise ValueError(f"no collision-free path: the {name} lies inside a safe range")
    length, pred, kind, px, py, circ, ang, _ = _search(ccx, ccy, ccr, dx, dy, dr, ex0, ey0, ex1, ey1, float(margin),
                                                       pe0, pe1, box4, grid, tri, tri_in, tri_rho,
                                                       ostart, oitems)
    if not math.isfinite(length):
        raise ValueError("no collision-free path from start to goal: the obstacles close off the area")
    pieces, v = [], 1
    while v != 0:
        u = int(pred[v])
        a, b = np.array([px[u], py[u]]), np.array([px[v], py[v]])
        if kind[v] == 0:
            pieces.append(("seg", a, b))
        else:
            c = int(circ[v])
            ctr, r = np.array([ccx[c], ccy[c]]), float(ccr[c])
            dt = (ang[v] - ang[u]) % TWO_PI if kind[v] == 1 else -((ang[u] - ang[v]) % TWO_PI)
            pieces.append(("arc", ctr, r, float(ang[u]), float(dt)))
        v = u
    return float(length), pieces[::-1]
