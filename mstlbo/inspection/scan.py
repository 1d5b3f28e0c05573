"""The scan of one structure: photo positions and gimbal angles in layers round its footprint, and its roof.

A prism's faces are its footprint's edges. Each layer flies round the footprint at the standoff: along each face
on the line parallel to it, photos square on (gimbal pitch 0, the camera's yaw the face's inward normal) spread
evenly so that they cover the face end to end and a margin beyond either end (surface.edge_margin) with the front
overlap (camera.even_centres), and round each convex corner on the arc of the standoff's radius, without photos. A
pole's (a mast's, a tree's) face is its cylinder: photos on the circle of its radius plus the standoff, the camera
at its axis, as many as the front overlap of what one photo sees asks, and no fewer than the angle each covers at
the asked GSD on the surface, with the flight's margin, asks (``cylinder_half_angle``). Layers are spread evenly up
the face, from the margin below the ground to the margin above its height, with the side overlap, inside the
altitude band, the lowest and highest pitched towards the face's foot and top where the band holds them too far
from it (``layer_plan``); successive layers fly in opposite directions, so a layer starts where the last one ended.
The roof (where asked): lanes over the footprint and the margin beyond its edges at the standoff above it, the
camera pointing down (pitch -90), front overlap along a lane, side overlap between lanes. The margin is what a
photo taken 0.5 m and 1.5 degrees off needs to cover what it is planned to (surface.FLIGHT_POSITION_M,
FLIGHT_POINTING_DEG), by the judgement's own measure (mstlbo.inspection.surface).

Every photo position and every corner point is kept only outside every obstacle's safe range (margin plus the
flight allowance: the structure's own and every other) and inside the area and the band, the allowance inside their
edges (with_band_inset); those dropped are said
(``Scan.notes``). The legs between them are checked where the whole flight is assembled (mstlbo.inspection.tour).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..cost.problem import clearance_check
from ..world.errors import ScenarioError
from ..world.scenario import Scenario
from .camera import Spacing, even_centres
from .surface import (FLIGHT_POINTING_DEG, FLIGHT_POSITION_M, GSD_TOLERANCE, edge_margin, edge_tilt_deg,
                      frame_reach, plan_gsd_limit, wall_ratio)
from .surface import cylinder_half_angle as _cylinder_gsd_half_angle
from .targets import Target

# A corner's arc is flown in chords whose middle keeps at least this share of the way from the safe range out to
# the standoff (0: chords may touch the safe range, 1: none may cut inside the standoff).
ARC_KEEP = 0.5
# Two points this close (m) are one.
SAME_POINT = 1.0e-6
# The step (m) at which a layer's line is searched for the parts outside every safe range, where its photos go.
CLEAR_STEP = 0.05
# The step (m) at which a face is sampled for the parts trees hide from every photo placed (_fill_hidden).
FILL_STEP = 0.25
# The step (m) in which photos blocked at a layer's altitude by a lower safe range are raised above it (_ring_prism).
RAISE_STEP = 0.25
# The step (m) in which a line blocked at the standoff is tried nearer the face (_nearer).
NEAR_STEP = 0.25
# The area and band tolerance of check_path (m).
BOX_TOLERANCE = 1.0e-6
# A scan's first and last points keep this much more than the safe range from every obstacle, seen from above (m):
# they are a transit's start or goal, which the scenario's own check holds outside every safe range.
END_CLEARANCE = 1.0e-3


@dataclass(frozen=True)
class Photo:
    """One planned photo: where (ENU m), the camera's yaw (compass bearing of its axis, degrees clockwise from
    north) and pitch (degrees, 0 level, -90 straight down), what it covers (target, face, layer: -1 the roof), its
    distance to that surface along the axis (m) and the GSD expected there (cm/px)."""

    position: tuple[float, float, float]
    yaw_deg: float
    pitch_deg: float
    target: str
    face: str
    layer: int
    distance_m: float
    gsd_cm: float


@dataclass
class Scan:
    """A target's scan: its points in flight order, each (ENU position, Photo or None for a corner or climb
    point), the layers' altitudes, and what was left out (notes)."""

    target: Target
    points: list = field(default_factory=list)
    layers: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    asked: tuple | None = None  # (bottom, top) of the faces asked (asked_faces), None where not worked out
    # The fill of what the layers leave unseen (_fill_unseen), so that a mission-size budget can keep only its best
    # photos (mstlbo.inspection.tour): the points before it, each fill photo in the order the fill chose it with
    # the asked area (m2) it adds, where its note is among the notes, and the scenario its legs were checked in.
    unfilled: list | None = None
    fills: list = field(default_factory=list)
    fill_note: int | None = None
    fill_planning: Scenario | None = None

    @property
    def photos(self) -> list[Photo]:
        return [p for _, p in self.points if p is not None]

    @property
    def entry(self) -> np.ndarray:
        return np.asarray(self.points[0][0], float)

    @property
    def exit(self) -> np.ndarray:
        return np.asarray(self.points[-1][0], float)


def with_band_inset(planning: Scenario, inset: float) -> Scenario:
    """``planning`` with its altitude band narrowed by ``inset`` (the flight allowance) at both ends, and its area
    on every side: where a scan's photos, corner and climb points are held. A vehicle holding a photo at the band's very floor sits a centimetre below it as often as not
    (V4.7.0-dev SITL held the yard's shed layer at 2.00 m 0.01 m low, and its flight failed the analysis's
    altitude_band check), as it would cut a safe range planned exactly on its edge; the same allowance keeps both.
    The area's box is narrowed by ``inset`` on every horizontal edge too (issue 31: photos of a hall 5 m from the
    north edge placed 0.12 m inside it on 4.0.7 SITL, which overshot 0.007 m beyond it, and the fence, the area's
    polygon, landed it). The planned coverage (mstlbo.inspection.coverage) counts as reachable what a camera in this
    band and box can see."""
    if inset <= 0:
        return planning
    lower, upper = planning.lower + inset, planning.upper - inset
    thin = upper < lower  # an area or band narrower than twice the allowance: its middle
    lower[thin] = upper[thin] = 0.5 * (planning.lower[thin] + planning.upper[thin])
    return replace(planning, z_min=float(lower[2]), z_max=float(upper[2]), lower=lower, upper=upper)


def bearing(dx: float, dy: float) -> float:
    """The compass bearing (degrees clockwise from north, [0, 360)) of the direction east dx, north dy."""
    return math.degrees(math.atan2(dx, dy)) % 360.0


def check_standoff(spacing: Spacing, margin: float, allowance: float, source: str) -> None:
    """Refuse a standoff that is not beyond the safety margin plus the flight allowance: its photos would lie
    inside the structure's own safe range. One line naming the file and the field."""
    need = margin + allowance
    if spacing.standoff <= need:
        raise ScenarioError(source, "inspect.gsd_cm", f"the standoff is {spacing.standoff:.2f} m (GSD {spacing.gsd_cm:.3g} cm/px "
                            f"with the {spacing.camera.name} camera), not beyond the safety margin {margin:g} m plus the flight "
                            f"allowance {allowance:g} m: ask for a coarser GSD, or a standoff above {need:g} m")


def layer_plan(height: float, spacing: Spacing, z_min: float, z_max: float) -> tuple[list[float], list[float], float, float]:
    """The layers' altitudes and gimbal pitches for a face from the ground to ``height`` (inf: the box's top), and the
    part of the face they cover, (bottom, top). The footprints reach ``surface.edge_margin`` beyond the face's bottom
    and top (a photo 0.5 m low or 1.5 degrees off still sees the edge): the fewest layers at most ``spacing.layer``
    apart, photos ``spacing.footprint[1]`` high, spread evenly (camera.even_centres) from the margin below the
    ground to the margin above the top, inside the band [z_min, z_max]. Where the band holds the lowest layer too
    high for its frame to reach the margin below the ground (the flight allowance above the floor), its gimbal
    pitches down just enough (surface.edge_tilt_deg), held where the face's foot would be seen coarser than the
    planning GSD limit (surface.plan_gsd_limit); the highest likewise up to a top it cannot reach level; the layers
    between are spread from the tilted ones' inner edges, so neighbours keep the side overlap. The part the layers
    cannot see is left out (bottom > 0 or top < the height: scan_target says it)."""
    h = spacing.footprint[1]
    d, cam = spacing.standoff, spacing.camera
    m = edge_margin(d)
    ratio = plan_gsd_limit(spacing.gsd_cm, d) / spacing.gsd_cm
    top = height if math.isfinite(height) else z_max
    if z_min - 0.5 * h >= top:  # the whole face lies below what the lowest layer sees level: no layer (refused or said)
        return [], [], top, top
    a_want, b_want = -m, (top + m if math.isfinite(height) else z_max + 0.5 * h)

    def clamp(z):
        return min(max(z, z_min), z_max)

    def whole(t, face_m):
        """The tilt in whole degrees (V4.7.0-dev SITL keeps DO_GIMBAL_MANAGER_PITCHYAW's pitch so: -1.57 read back -1,
        and the mission failed its verification): up where the face's edge stays within the limit, else down."""
        if t <= 0.0:
            return 0.0
        up = math.ceil(t - 1e-9)
        far = min(face_m, frame_reach(cam, d, up)[0])  # the farthest part of the face the frame sees
        return float(up) if wall_ratio(cam, d, up, far)[0] <= ratio else float(math.floor(t))

    z0 = clamp(a_want + 0.5 * h)
    t0 = whole(edge_tilt_deg(cam, d, z0 - a_want, z0, ratio), z0) if z0 - 0.5 * h > a_want and z0 > 0 else 0.0
    z1 = clamp(b_want - 0.5 * h)
    t1 = (whole(edge_tilt_deg(cam, d, b_want - z1, top - z1, ratio), top - z1)
          if math.isfinite(height) and z1 + 0.5 * h < b_want and top > z1 else 0.0)
    t1 = min(t1, float(math.floor(spacing.up_deg)))  # no higher than the gimbal pitches up (the Solo's: level)
    low0, up0 = frame_reach(cam, d, t0)  # the lowest layer's reach down (towards its edge) and up
    down0 = -t0 if t0 else 0.0  # the lowest layer's pitch (not -0.0)
    up1, low1 = frame_reach(cam, d, t1)
    if z0 + up0 >= b_want:  # one layer sees it all, tilted down to the foot where it must be
        layers, pitches, bottom, high = [z0], [down0], z0 - low0, z0 + up0
    elif z1 == z0 and z1 - low1 <= a_want:  # or tilted up to the top
        layers, pitches, bottom, high = [z1], [t1], z1 - low1, z1 + up1
    else:
        # the layers between as if the tilted ends were level ones with the same inner edges
        e0, e1 = z0 + up0 - 0.5 * h, z1 - low1 + 0.5 * h
        n = max(2, math.ceil((e1 - e0) / spacing.layer - 1e-9) + 1)
        mids = [clamp(e0 + k * (e1 - e0) / (n - 1)) for k in range(1, n - 1)]
        layers, pitches = [z0, *mids, z1], [down0, *[0.0] * len(mids), t1]
        bottom, high = z0 - low0, z1 + up1
    seen, out = set(), []
    for z, t in zip(layers, pitches):
        key = (round(z, 9), round(t, 9))
        if key not in seen:
            seen.add(key)
            out.append(key)
    out.sort()
    return [z for z, _ in out], [t for _, t in out], max(0.0, bottom), min(top, high)


def asked_faces(height: float, spacing: Spacing, z_min: float, z_max: float) -> tuple[float, float]:
    """The part of a target's faces (walls, a pole's side) that is *asked* (docs/inspection.md, "The asked faces"):
    from ``bottom`` to ``top`` (m above the ground), what the camera can photograph at the asked GSD (the planning
    limit, surface.plan_gsd_limit) from inside the band [z_min, z_max] (already held the flight allowance inside
    its floor and top: with_band_inset), pitched towards the face's foot and top as layer_plan pitches its lowest
    and highest layers: layer_plan's own cover, so the planner's layers, its notes, plan.json's
    ``faces_asked_m``, the planned coverage and the judgement read one figure. Purely geometric (the band, the
    camera, the GSD): never from where photos were placed or dropped (a tree's safe range in the way does not shrink
    it). A face the band cannot see at all: (top, top), nothing asked. ``height`` inf: a structure taller than the
    box, asked up to what the band reaches."""
    _, _, bottom, top = layer_plan(height, spacing, z_min, z_max)
    return float(bottom), float(top)


def ceiling_for_whole(height: float, spacing: Spacing, z_min: float, z_max: float, inset: float = 0.0) -> float | None:
    """The least band ceiling (m, the band's own: ``inset`` added back) under which asked_faces reaches a face's
    top ``height``, to 0.1 m (None: inf height); bisection over layer_plan, whose cover grows with the ceiling."""
    if not math.isfinite(height):
        return None
    if asked_faces(height, spacing, z_min, z_max)[1] >= height - 1e-9:
        return z_max + inset
    lo, hi = z_max, height + edge_margin(spacing.standoff)  # a level layer there reaches the top and its margin
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if asked_faces(height, spacing, z_min, mid)[1] >= height - 1e-9 else (mid, hi)
    return math.ceil((hi + inset) * 10.0 - 1e-9) / 10.0


def layer_altitudes(height: float, spacing: Spacing, z_min: float, z_max: float) -> tuple[list[float], float, float]:
    """layer_plan's altitudes and the part of the face they cover, without the pitches."""
    layers, _, bottom, top = layer_plan(height, spacing, z_min, z_max)
    return layers, bottom, top


def cylinder_seen_half_angle(radius: float, spacing: Spacing) -> float:
    """Half the angle (radians, about the axis) of a cylinder of ``radius`` that one photo sees from the standoff, the
    camera level at the axis: where the frame's edge meets the surface (r sin a / (r + d - r cos a) = the half view's
    tangent), or the horizon (cos a = r / (r + d)) where that comes first. The front overlap is of what photos see."""
    r, d = radius, spacing.standoff
    limit = math.tan(spacing.camera.half_fov[0])
    horizon = math.acos(r / (r + d))

    def seen(a):
        return r * math.sin(a) / (r + d - r * math.cos(a))

    if seen(horizon) <= limit:
        return horizon
    lo, hi = 0.0, horizon
    for _ in range(80):  # seen() grows on [0, horizon]: bisection
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if seen(mid) <= limit else (lo, mid)
    return lo


def cylinder_half_angle(radius: float, spacing: Spacing, pitch_deg: float = 0.0, reach: float = 0.0) -> float:
    """Half the angle (radians, about the axis) of a cylinder of ``radius`` that one photo covers at the asked GSD,
    with the flight's margin: the surface's GSD (the pixel's longer side there, surface.pixel_gsd_cm) grows round the
    curve, so the angle ends where it reaches the judgement's limit (GSD_TOLERANCE x asked) from the planned position
    or from any FLIGHT_POSITION_M away from it, on the rows up to halfway to the next layer, inside the frame less
    FLIGHT_POINTING_DEG; never more than one photo sees. A top or bottom layer (``pitch_deg``) covers its rows out to
    the asked top or bottom too, ``reach`` above the camera (below: negative): its photos nearer together, so that
    the face's edge is covered between them (issue 31's forest mast: the strip under the asked top, midway between
    the top layer's photos, was seen at 1.25-1.26 x the asked GSD)."""
    r, d = radius, spacing.standoff
    a = _cylinder_gsd_half_angle(spacing.camera, r, d, GSD_TOLERANCE * spacing.gsd_cm, 0.5 * spacing.layer,
                                 FLIGHT_POSITION_M, FLIGHT_POINTING_DEG, pitch_deg, reach)
    return max(min(a, cylinder_seen_half_angle(r, spacing)), 0.05)


_ARRAYS: list = []  # [(scenario, arrays)]: the last scenario's obstacle arrays (Scenario builds them on each call)


def _arrays(planning: Scenario):
    """The obstacles' centres (M, 2), radii, safe radii and heights of ``planning``, built once per scenario."""
    if not _ARRAYS or _ARRAYS[0][0] is not planning:
        _ARRAYS[:] = [(planning, (planning.centers, planning.radii, planning.safe_radii, planning.heights))]
    return _ARRAYS[0][1]


def clear_points(planning: Scenario, xy: np.ndarray, z: float) -> np.ndarray:
    """Per point (N, 2) at altitude ``z``: inside the area and the band and outside every safe range of ``planning``
    (its margin already grown by the allowance), vectorised: where a layer's line may carry photos. Each photo placed
    from it is checked again with the project's clearance check (_fits), which decides."""
    import shapely

    xy = np.asarray(xy, float).reshape(-1, 2)
    lo, hi = planning.lower, planning.upper
    ok = ((xy[:, 0] >= lo[0]) & (xy[:, 0] <= hi[0]) & (xy[:, 1] >= lo[1]) & (xy[:, 1] <= hi[1])
          & (lo[2] - BOX_TOLERANCE <= z <= hi[2] + BOX_TOLERANCE))
    m = planning.safety_margin
    if not len(xy):
        return ok
    # Only what stands near the points' box and reaches up to z: a town's thousands of obstacles, checked at once.
    (x0, y0), (x1, y1) = xy.min(axis=0), xy.max(axis=0)
    if len(planning.obstacles):
        c, _, rs, heights = _arrays(planning)
        near = ((heights + m >= z) & (c[:, 0] + rs >= x0) & (c[:, 0] - rs <= x1)
                & (c[:, 1] + rs >= y0) & (c[:, 1] - rs <= y1))
        if near.any():
            gap = np.hypot(xy[:, None, 0] - c[near, 0], xy[:, None, 1] - c[near, 1]) - rs[near]
            ok &= (gap >= 0).all(axis=1)
    for q in planning.polygons:
        bx0, by0, bx1, by1 = q.shape.bounds
        if z <= q.height + m and bx0 - m <= x1 and bx1 + m >= x0 and by0 - m <= y1 and by1 + m >= y0:
            ok &= shapely.distance(q.shape, shapely.points(xy)) >= m
    return ok


def clear_runs(values: np.ndarray, ok: np.ndarray, inset: float) -> list[tuple[float, float]]:
    """The runs of ``values`` (sorted) where ``ok`` holds, each (first, last) moved ``inset`` inwards where it ends
    at a blocked sample (a safe range's edge found to the sampling step), not where the line itself ends."""
    runs, k, n = [], 0, len(values)
    while k < n:
        if not ok[k]:
            k += 1
            continue
        j = k
        while j + 1 < n and ok[j + 1]:
            j += 1
        a = values[k] + (inset if k > 0 else 0.0)
        b = values[j] - (inset if j < n - 1 else 0.0)
        if b >= a:
            runs.append((float(a), float(b)))
        k = j + 1
    return runs


def _poles_near(planning: Scenario, pts: np.ndarray, z_low: float) -> list:
    """The poles reaching above ``z_low`` whose trunks' discs reach into the box round ``pts`` (N, 2): the only
    ones that can stand on a sight line between those points."""
    if not len(planning.obstacles):
        return []
    (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
    c, r, _, heights = _arrays(planning)
    near = ((heights > z_low) & (c[:, 0] + r >= x0) & (c[:, 0] - r <= x1) & (c[:, 1] + r >= y0) & (c[:, 1] - r <= y1))
    return [planning.obstacles[k] for k in np.flatnonzero(near)]


def _hidden_by_poles(poles: list, cam, pts: np.ndarray, z_low: float) -> np.ndarray:
    """Per face point (N, 2): whether a pole of ``poles`` (a tree, seen as its trunk's disc, no margin) reaching
    above ``z_low`` stands on the sight line from ``cam`` (2,) to it, seen from above."""
    hidden = np.zeros(len(pts), bool)
    d = pts - np.asarray(cam, float)
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-12)
    for o in poles:
        if o.height <= z_low:
            continue
        c = np.array([o.east, o.north]) - np.asarray(cam, float)
        tt = np.clip((d @ c) / dd, 0.0, 1.0)
        hidden |= np.hypot(*(tt[:, None] * d - c).T) < o.radius
    return hidden


def _greedy_fill(reach: np.ndarray, clear: np.ndarray, seen_from, ahead, placed) -> list[int]:
    """The samples at which to add cameras so that every ``reach``-able sample is seen: ``placed`` the cameras'
    sample indices already there, ``seen_from(j)`` the samples a camera at sample j sees, ``ahead(k)`` the camera
    samples to try for sample k, farthest first (a camera at k itself sees k: k is reachable). Greedy, from the
    first sample left unseen: the farthest camera ahead that still sees it, until none is left."""
    covered = np.zeros(len(reach), bool)
    for j in placed:
        covered |= seen_from(j)
    added = []
    for _ in range(len(reach)):  # each round covers at least the sample it is placed for
        miss = np.flatnonzero(reach & ~covered)
        if not len(miss):
            break
        k = int(miss[0])
        best = next((j for j in ahead(k) if clear[j] and seen_from(j)[k]), k)
        added.append(best)
        covered |= seen_from(best)
        covered[k] = True
    return added


def _fill_hidden(planning: Scenario, a, t, normal, length: float, d: float, w: float, z: float, z_low: float,
                 centres: list) -> list:
    """More photo centres along a face where trees between the scan's line and the face hide parts of it from the
    photos placed: greedily (_greedy_fill), the first point of the face that a camera square on to it could see
    (its position clear at the layer's altitude ``z``, the sight line unhidden) but no photo sees gets a photo as
    far along as still sees it, until none is left. The trees are their trunks' discs reaching into the layer's
    strip (above ``z_low``); the project's camera model (mstlbo.inspection.coverage) checks the result in 3D."""
    fs = np.linspace(0.0, length, max(2, math.ceil(length / FILL_STEP) + 1))
    face = a + fs[:, None] * t
    line = face + d * normal
    poles = _poles_near(planning, np.vstack([face, line]), z_low)
    if not poles:
        return centres
    clear = clear_points(planning, line, z)

    def seen_from_s(c):
        ok = np.abs(fs - c) <= 0.5 * w
        idx = np.flatnonzero(ok)
        ok[idx] &= ~_hidden_by_poles(poles, a + c * t + d * normal, face[idx], z_low)
        return ok

    reach = clear.copy()
    for k in np.flatnonzero(clear):
        reach[k] = not _hidden_by_poles(poles, line[k], face[k:k + 1], z_low)[0]
    step = fs[1] - fs[0]
    placed = [int(np.argmin(np.abs(fs - c))) for c in centres]
    seen_cache = {}

    def seen_from(j):
        if j not in seen_cache:
            seen_cache[j] = seen_from_s(fs[j]) if j not in placed else seen_from_s(centres[placed.index(j)])
        return seen_cache[j]

    def ahead(k):
        return range(min(len(fs) - 1, k + int(0.5 * w / step)), k, -1)

    added = _greedy_fill(reach, clear, seen_from, ahead, placed)
    return sorted([*centres, *(float(fs[j]) for j in added)])


def _fill_hidden_pole(planning: Scenario, target: Target, spacing: Spacing, z: float, z_low: float, photos: list) -> list:
    """More photo angles round a pole where trees inside the standoff ring hide parts of its cylinder from the
    photos placed (_fill_hidden's rule round the circle): a camera at angle c sees the surface within the angle one
    photo covers (cylinder_half_angle) either side, where no tree's trunk stands on the sight line."""
    r, d = target.radius, spacing.standoff
    big = r + d
    cx, cy = target.center
    box = np.array([[cx - big, cy - big], [cx + big, cy + big]])
    others = [o for o in _poles_near(planning, box, z_low)
              if not (abs(o.east - cx) < 1e-9 and abs(o.north - cy) < 1e-9)
              and math.hypot(o.east - cx, o.north - cy) < big + o.radius]  # inside the ring: between camera and mast
    if not others:
        return photos
    n = max(12, math.ceil(2.0 * math.pi * r / FILL_STEP))
    ang = 2.0 * math.pi * np.arange(n) / n
    surf = np.column_stack([cx + r * np.cos(ang), cy + r * np.sin(ang)])
    cams = np.column_stack([cx + big * np.cos(ang), cy + big * np.sin(ang)])
    clear = clear_points(planning, cams, z)
    half = cylinder_half_angle(r, spacing)

    def hidden(cam, pts):
        out = np.zeros(len(pts), bool)
        dv = pts - cam
        dd = np.maximum(np.einsum("ij,ij->i", dv, dv), 1e-12)
        for o in others:
            c = np.array([o.east, o.north]) - cam
            tt = np.clip((dv @ c) / dd, 0.0, 1.0)
            out |= np.hypot(*(tt[:, None] * dv - c).T) < o.radius
        return out

    def seen_at(a0):
        ok = np.abs((ang - a0 + math.pi) % (2.0 * math.pi) - math.pi) <= half
        idx = np.flatnonzero(ok)
        ok[idx] &= ~hidden(np.array([cx + big * math.cos(a0), cy + big * math.sin(a0)]), surf[idx])
        return ok

    reach = clear.copy()
    for k in np.flatnonzero(clear):
        reach[k] = not hidden(cams[k], surf[k:k + 1])[0]
    cache = {}

    def seen_from(j):
        if j not in cache:
            cache[j] = seen_at(ang[j])
        return cache[j]

    covered_by_placed = np.zeros(n, bool)
    for a0 in photos:
        covered_by_placed |= seen_at(a0)
    # the greedy sweep starts where the placed photos leave a gap, so that it runs with the circle's order
    reach_left = reach & ~covered_by_placed
    if not reach_left.any():
        return photos
    k0 = int(np.flatnonzero(reach_left)[0])
    order = np.r_[k0:n, 0:k0]
    span = int(half / (2.0 * math.pi / n))

    def seen_rot(j):
        return seen_from(int(order[j]))[order]

    def ahead(k):
        return range(min(n - 1, k + span), k, -1)

    added = _greedy_fill(reach[order] & ~covered_by_placed[order], clear[order], seen_rot, ahead, [])
    return sorted([*photos, *(float(ang[order[j]]) for j in added)])


# The fill of what a target's layers leave unseen by the judgement's own camera model (_fill_unseen): the
# candidate positions' angles round a pole's axis, their distances to the axis (a prism's face) as shares of the
# standoff (down to just outside the target's own safe range), the altitude step, the least a photo must add (a
# share of the asked samples: a 4 s hold for a sliver is not worth it), the sideways turn of a prism's candidates,
# and the share of a face's asked part left unseen beyond which the plan says so.
UNSEEN_ANGLES = 72
UNSEEN_RADII = (1.0, 0.8, 0.6, 0.45, 0.3)
UNSEEN_Z_STEP = 2.0
UNSEEN_MIN_SHARE = 0.002
UNSEEN_YAW_DEG = 30.0
UNSEEN_SAY_SHARE = 0.05
BOUND_SLACK = 1.0  # the cheap bound's slack over the judgement's GSD limit (_unseen_bound)


def _fill_note(scan: Scan, kept: int) -> str:
    """The plan's line for the fill's photos (``kept`` of the scan's ``fills``)."""
    target = scan.target
    how = ("its side unseen at the asked GSD (round, nearer, above or below the trees' safe ranges in the way)"
           if target.kind == "pole" else "its faces unseen at the asked GSD (nearer, above or below, or turned past "
           "the safe ranges and the area's edge in the way)")
    n = len(scan.fills)
    count = f"{kept}" if kept == n else f"{kept} of the fill's {n}"
    return (f"{target.name}: {count} photo(s) added where the layers' photos leave parts of {how}"
            + ("" if kept == n else f" ({n - kept} left out for the mission's size)"))


def with_fills(scan: Scan, keep: int) -> Scan:
    """``scan`` with only the first ``keep`` of its fill's photos (in the order the fill chose them: each adds the
    most of what the ones before leave unseen), each put into the flight as the fill put it (_insert_photo on the
    points before the fill, in the same order: the same points as had the fill stopped there). Its note says how
    many of how many; the lines on what stays unseen are the whole fill's."""
    if scan.unfilled is None or keep >= len(scan.fills):
        return scan
    out = replace(scan, points=list(scan.unfilled), notes=list(scan.notes))
    for photo, _ in scan.fills[:keep]:
        if not _insert_photo(out, scan.fill_planning, photo):  # it was put once: the same points, the same legs
            raise AssertionError(f"{scan.target.name}: a fill photo that was put could not be put again")
    if scan.fill_note is not None:
        out.notes[scan.fill_note] = _fill_note(scan, keep)
    return out


def _margin_camera(camera):
    """``camera`` with its frame shrunk by FLIGHT_POINTING_DEG on every side, its pixels kept: what a photo taken that
    far off still sees of what it is planned to."""
    f, e = camera.focal_length_mm, math.radians(FLIGHT_POINTING_DEG)
    hx, hy = camera.half_fov
    sw, sh = 2.0 * f * math.tan(hx - e), 2.0 * f * math.tan(hy - e)
    return replace(camera, sensor_width_mm=sw, sensor_height_mm=sh,
                   image_width_px=camera.image_width_px * sw / camera.sensor_width_mm,
                   image_height_px=camera.image_height_px * sh / camera.sensor_height_mm)


def _fill_unseen(scan: Scan, spacing: Spacing, planning: Scenario) -> tuple[int, list]:
    """More photos where the scan's photos leave asked parts of a target's faces (a pole's side, a prism's walls)
    unseen at the asked GSD by the judgement's own camera model (mstlbo.inspection.surface: frames, sight lines past
    every obstacle, the pixel's longer side on the surface), with the flight's margin (the frame less
    FLIGHT_POINTING_DEG, the GSD of a photo FLIGHT_POSITION_M farther): the foot of a mast behind trees whose safe
    ranges hold the layers' photos out, the rows a top layer pitched up sees only near each photo, a wall whose
    line at the standoff runs outside the area or through trees' safe ranges. From the candidates
    (_unseen_candidates), greedily, the one that adds the most, kept only where it still adds it taken
    FLIGHT_POSITION_M off along each axis (by the cheap bound, _unseen_bound, near the model's own), until none
    adds UNSEEN_MIN_SHARE of the asked samples; lazily, the bound standing for a candidate's gain until the model is
    asked. Each is put into the flight where it lengthens it least along clear legs (_insert_photo). Returns how
    many were added, and per face whose asked part is still left unseen beyond UNSEEN_SAY_SHARE by the judgement's own
    measure (the planned photos, no margin), (face, share)."""
    from .surface import asked_mask, covered as _covered, occluders, photo_view, sample_step, target_faces

    target = scan.target
    if scan.asked is None or not scan.photos:
        return 0, []
    cam, d, gsd = spacing.camera, spacing.standoff, spacing.gsd_cm
    shrunk = _margin_camera(cam)
    insp = {"targets": [target.to_dict()]}
    w, h = spacing.footprint
    z_top = planning.z_max + 0.5 * h
    faces = [f for f in target_faces(insp, z_top, sample_step(insp, z_top, min(w, h))) if f.kind != "roof"]
    sel = asked_mask(faces, {target.name: scan.asked})  # the asked part, as the judgement's
    pts = np.vstack([f.points for f in faces])[sel]
    nrm = np.vstack([f.normals for f in faces])[sel]
    which = np.concatenate([np.full(len(f.points), k) for k, f in enumerate(faces)])[sel]  # each point's face
    if not len(pts):
        return 0, []
    xy = np.asarray(target.xy, float) if target.kind == "prism" else np.array([target.center])
    big = d + (target.radius if target.kind == "pole" else 0.0) + 1.0
    occ = occluders(planning, insp, z_top, (tuple(xy.min(axis=0) - big), tuple(xy.max(axis=0) + big)))

    def sees(c, yaw, pitch, idx):
        v = photo_view(shrunk, occ, pts[idx], nrm[idx], c, yaw, pitch)
        far = np.linalg.norm(pts[idx] - c, axis=1)
        return v.seen & _covered(v.gsd * (far + FLIGHT_POSITION_M) / far, gsd)

    every = np.arange(len(pts))
    done = np.zeros(len(pts), bool)
    for ph in scan.photos:
        done |= sees(np.asarray(ph.position, float), ph.yaw_deg, ph.pitch_deg, every)
    need = max(1, math.ceil(UNSEEN_MIN_SHARE * len(pts)))
    if (~done).sum() < need:
        return 0, []
    left = np.flatnonzero(~done)
    cands = _unseen_candidates(target, spacing, planning, pts[left], which[left])
    added = 0
    if cands:
        added, seen = _greedy_unseen(scan, spacing, planning, cands, pts[left], nrm[left], which[left], need,
                                     lambda c, yaw, pitch, on: sees(c, yaw, pitch, left[on]), shrunk, faces, pts)
        done[left[seen]] = True
    # what is left is said by the judgement's own measure (without the flight's margin, which holds a near photo's
    # GSD to one 0.5 m farther: seed 31101's hall face 2, 99.4 % as planned, was 16 % short with it)
    rest = np.flatnonzero(~done)
    for ph in scan.photos:
        v = photo_view(cam, occ, pts[rest], nrm[rest], np.asarray(ph.position, float), ph.yaw_deg, ph.pitch_deg)
        done[rest[v.seen & _covered(v.gsd, gsd)]] = True
    said = []
    for k, f in enumerate(faces):
        asked = which == k
        share = float((~done & asked).sum()) / max(1, int(asked.sum()))
        if share > UNSEEN_SAY_SHARE:
            said.append((f.face, share))
    return added, said


def _greedy_unseen(scan: Scan, spacing: Spacing, planning: Scenario, cands: list, pts, nrm, which, need: int, sees,
                   shrunk, faces, asked_pts) -> tuple[int, np.ndarray]:
    """_fill_unseen's greedy choice among ``cands`` of the photos that see the unseen points ``pts`` (their faces'
    indices ``which`` into ``faces``): lazily over the cheap bound, then the model (``sees(c, yaw, pitch, on)`` on
    the indices ``on`` of ``pts``), then the bound taken FLIGHT_POSITION_M off. Returns how many were added and
    which of ``pts`` they see. The trunks the bound counts are those near ``asked_pts`` (every asked point) and the
    candidates."""
    target = scan.target
    cx, cy = np.asarray(target.xy, float).mean(axis=0) if target.kind == "prism" else target.center
    poles = [o for o in _poles_near(planning, np.vstack([asked_pts[:, :2], [c[:2] for c, *_ in cands]]), 0.0)
             if not (abs(o.east - cx) < 1e-9 and abs(o.north - cy) < 1e-9)]
    gsd = spacing.gsd_cm
    est = _unseen_bound(shrunk, gsd, cands, pts, nrm, poles)
    # each candidate's row: the bound, then what the camera model gives (1), then what it gives taken off (2); each
    # only on the points the row before holds (the model's own is near the bound and, where checked, within it)
    state = np.zeros(len(cands), int)
    todo = np.ones(len(pts), bool)
    value = est.sum(axis=1)  # what each row adds to what is left
    added = 0
    offsets = [np.array(v, float) * FLIGHT_POSITION_M for v in
               ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))]
    while True:
        k = int(np.argmax(value))  # lazily: the bound until the model's own is the best
        if value[k] < need:
            break
        c, yaw, pitch, dist = cands[k]
        on = np.flatnonzero(est[k])
        if state[k] == 0:
            est[k, on] = sees(c, yaw, pitch, on)
        elif state[k] == 1:  # what it still adds taken off (by the bound: it is near the model's own), kept only that
            off = _unseen_bound(shrunk, gsd, [(c + o, yaw, pitch, dist) for o in offsets], pts[on], nrm[on], poles)
            est[k, on] &= off.all(axis=0)
            if _fits(planning, c) is not None:
                est[k] = False
        state[k] += 1
        value[k] = int((est[k] & todo).sum())
        if state[k] < 3:
            continue
        newly = est[k] & todo
        layer = int(np.argmin(np.abs(np.asarray(scan.layers, float) - c[2]))) if scan.layers else 0
        face = faces[int(np.bincount(which[newly]).argmax())].face  # the face it sees most of
        photo = Photo((float(c[0]), float(c[1]), float(c[2])), yaw, pitch, target.name, face, layer, float(dist),
                      spacing.camera.gsd_cm(float(dist)))
        if not _insert_photo(scan, planning, photo):  # no clear leg to it: not taken
            est[k] = False
            value[k] = 0
            continue
        # what it adds, in m2 of the asked faces (each face's own cell): what a mission-size budget weighs it by
        scan.fills.append((photo, float(sum(faces[int(f)].cell_m2 for f in which[newly]))))
        todo &= ~newly
        value -= est[:, newly].sum(axis=1)
        added += 1
    return added, ~todo


def _unseen_candidates(target: Target, spacing: Spacing, planning: Scenario, pts: np.ndarray,
                       which: np.ndarray) -> list:
    """Where _fill_unseen may add a photo of the unseen points ``pts`` (of the faces ``which``): a pole's
    (_unseen_pole_candidates) or a prism's (_unseen_prism_candidates)."""
    if target.kind == "pole":
        return _unseen_pole_candidates(target, spacing, planning, pts[:, 2])
    return _unseen_prism_candidates(target, spacing, planning, pts, which)


def _unseen_rows(planning: Scenario, rows_z: np.ndarray):
    """The candidates' altitudes for rows at heights ``rows_z`` (in UNSEEN_Z_STEP), held in the band, each with the
    row it aims at (the nearest: beyond the band, pitched towards it)."""
    rows = np.unique(np.round(rows_z / UNSEEN_Z_STEP) * UNSEEN_Z_STEP)
    for z in np.unique(np.clip(rows, planning.z_min, planning.z_max)):
        yield float(z), float(rows[np.argmin(np.abs(rows - z))])


def _aim(aim: float, z: float, dist: float, up: float) -> float:
    """The pitch (whole degrees, at most ``up`` up: the spacing's up_deg) towards a row at ``aim`` from ``z``,
    ``dist`` away."""
    return float(round(min(math.floor(up), max(-90.0, math.degrees(math.atan2(aim - z, dist))))))


def _unseen_pole_candidates(target: Target, spacing: Spacing, planning: Scenario, rows_z: np.ndarray) -> list:
    """Where _fill_unseen may add a photo of a pole's rows at heights ``rows_z``: [(position, yaw, pitch,
    distance to the surface)], round the axis every UNSEEN_ANGLES-th of a turn, on circles from the standoff's in to
    just outside the pole's own safe range, at the rows' altitudes (_unseen_rows), pitched towards the nearest row
    where it lies beyond the band (_aim), the camera at the axis; only those outside every safe range
    (clear_points)."""
    d, (cx, cy) = spacing.standoff, target.center
    own = target.radius + planning.safety_margin + CLEAR_STEP
    radii = sorted({max(own, target.radius + f * d) for f in UNSEEN_RADII}, reverse=True)
    ang = 2.0 * math.pi * np.arange(UNSEEN_ANGLES) / UNSEEN_ANGLES
    cands = []
    for z, aim in _unseen_rows(planning, rows_z):
        for rr in radii:
            xy = np.column_stack([cx + rr * np.cos(ang), cy + rr * np.sin(ang)])
            pitch = _aim(aim, z, rr - target.radius, spacing.up_deg)
            for (x, y) in xy[clear_points(planning, xy, z)]:
                cands.append((np.array([x, y, z]), bearing(cx - x, cy - y), pitch, rr - target.radius))
    return cands


def _unseen_prism_candidates(target: Target, spacing: Spacing, planning: Scenario, pts: np.ndarray,
                             which: np.ndarray) -> list:
    """Where _fill_unseen may add a photo of a prism's unseen wall points ``pts`` (of the faces ``which``):
    [(position, yaw, pitch, distance to the face)], on lines parallel to each such face from the standoff's in to
    just outside its safe range (UNSEEN_RADII, and that edge itself), every half the photos' spacing along it, over
    the unseen part and half a photo's width beyond, at altitudes half that distance's photo height apart over the
    unseen rows, held in the band and pitched towards rows beyond it (_aim), the camera square on and turned
    UNSEEN_YAW_DEG either way (a part beside a tree or near the area's edge seen from along the face); only those
    outside every safe range (clear_points)."""
    d, (w, _) = spacing.standoff, spacing.footprint
    xy = np.asarray(target.xy, float)
    own = planning.safety_margin + CLEAR_STEP
    # and the line just outside the safe range: near the area's edge the only one inside it (seed 31101's hall,
    # 1.7 m from the edge less the allowance: its north face's west end seen from there, turned, past the corner)
    dists = sorted({own, *(max(own, f * d) for f in UNSEEN_RADII)}, reverse=True)
    cands = []
    for k in np.unique(which):
        a, b = xy[k], xy[(k + 1) % len(xy)]
        t = (b - a) / float(np.hypot(*(b - a)))
        normal = np.array([t[1], -t[0]])
        u = (pts[which == k, :2] - a) @ t
        ss = np.arange(u.min() - 0.5 * w, u.max() + 0.5 * w + 1e-9, 0.5 * spacing.along)
        square = bearing(-normal[0], -normal[1])
        rows = pts[which == k, 2]
        for dist in dists:
            # rows half a photo's height apart at that distance (a near photo's frame is short: 2 m steps left
            # strips between), each below or above the band aimed at from its edge
            step = 0.5 * spacing.footprint[1] * dist / d
            line = a + ss[:, None] * t + dist * normal
            for aim in np.arange(rows.min(), rows.max() + step, step):
                z = float(np.clip(aim, planning.z_min, planning.z_max))
                pitch = _aim(float(aim), z, dist, spacing.up_deg)
                for (x, y) in line[clear_points(planning, line, z)]:
                    for turn in (0.0, -UNSEEN_YAW_DEG, UNSEEN_YAW_DEG):
                        cands.append((np.array([x, y, z]), (square + turn) % 360.0, pitch, dist))
    return cands


def _unseen_bound(camera, gsd: float, cands: list, pts: np.ndarray, nrm: np.ndarray, poles: list) -> np.ndarray:
    """Per candidate (position, yaw, pitch, _) and point (C, N): inside its frame, facing it, and seen no coarser than
    the judgement's limit with the flight's margin by the depth, the angle off the axis and the slant alone (BOUND_SLACK
    over it), no trunk of ``poles`` on the sight line seen from above (below their tops): about what
    surface.photo_view gives, cheaply, so that the fill evaluates only the candidates that might be the best."""
    tx, ty = (math.tan(a) for a in camera.half_fov)
    pixel = camera.sensor_width_mm / (camera.focal_length_mm * camera.image_width_px)  # radians per pixel
    out = np.zeros((len(cands), len(pts)), bool)
    for k0 in range(0, len(cands), 256):  # in blocks: C x N arrays
        part = cands[k0:k0 + 256]
        c = np.array([q[0] for q in part])
        y, p = np.radians([q[1] for q in part]), np.radians([q[2] for q in part])
        # surface.camera_frame's axes, written out for many cameras at once
        fwd = np.column_stack([np.sin(y) * np.cos(p), np.cos(y) * np.cos(p), np.sin(p)])
        right = np.column_stack([np.cos(y), -np.sin(y), np.zeros_like(y)])
        up = np.column_stack([-np.sin(y) * np.sin(p), -np.cos(y) * np.sin(p), np.cos(p)])
        v = pts[None, :, :] - c[:, None, :]
        z = np.einsum("cnk,ck->cn", v, fwd)
        rng = np.maximum(np.linalg.norm(v, axis=2), 1e-9)
        facing = -np.einsum("cnk,nk->cn", v, nrm) / rng
        ok = ((z > 1e-6) & (np.abs(np.einsum("cnk,ck->cn", v, right)) <= tx * z)
              & (np.abs(np.einsum("cnk,ck->cn", v, up)) <= ty * z) & (facing > 1e-6))
        # a square-on wall's GSD is the depth's anywhere in the frame; a slanting surface's grows as 1 / cos(slant)
        est = 100.0 * z ** 2 / rng * pixel / np.maximum(facing, 1e-9) * (rng + FLIGHT_POSITION_M) / rng
        ok &= est <= BOUND_SLACK * GSD_TOLERANCE * gsd
        for o in poles:  # a trunk between, seen from above, below its top
            e = np.array([o.east, o.north]) - c[:, :2]
            dd = np.maximum(np.einsum("cnk,cnk->cn", v[..., :2], v[..., :2]), 1e-12)
            t = np.clip(np.einsum("cnk,ck->cn", v[..., :2], e) / dd, 0.0, 1.0)
            gap = np.hypot(t * v[..., 0] - e[:, None, 0], t * v[..., 1] - e[:, None, 1])
            ok &= ~((gap < o.radius) & (c[:, None, 2] + t * v[..., 2] < o.height))
        out[k0:k0 + len(part)] = ok
    return out


def _insert_photo(scan: Scan, planning: Scenario, photo: Photo) -> bool:
    """Put ``photo`` into the scan's flight where it lengthens it least: between two consecutive points (not before
    the first or after the last: a transit's ends), or out from one and back to it, along legs outside every safe
    range (clearance_check). Where none is clear, nothing is put (False): a detour round a leg that cuts a safe range
    can fail where the flight is assembled (mstlbo.inspection.tour), and the photo would be dropped there."""
    p = np.asarray(photo.position, float)
    pos = [np.asarray(q, float) for q, _ in scan.points]

    def clear(a, b) -> bool:
        return not clearance_check(planning, np.array([a, b]))[1]

    best = None
    for i in range(len(pos) - 1):
        a, b = pos[i], pos[i + 1]
        between = float(np.linalg.norm(a - p) + np.linalg.norm(p - b) - np.linalg.norm(a - b))
        if (best is None or between < best[0]) and clear(a, p) and clear(p, b):
            best = (between, i, False)
        back = 2.0 * float(np.linalg.norm(a - p))
        if (best is None or back < best[0]) and clear(a, p):
            best = (back, i, True)
    if best is None:
        return False
    _, i, out_and_back = best
    here = scan.points[i][0]
    scan.points[i + 1:i + 1] = [(tuple(photo.position), photo)] + ([(here, None)] if out_and_back else [])
    return True


def _arc_step(d: float, keep: float) -> float:
    """The largest angle (radians) of a chord of a circle of radius ``d`` whose middle stays ``keep`` from the centre."""
    return 2.0 * math.acos(min(1.0, keep / d))


def _ring_prism(target: Target, spacing: Spacing, keep: float, planning: Scenario | None = None, z: float = 0.0,
                z_next: float = math.inf, z_prev: float = -math.inf) -> list:
    """One layer round a prism, counter-clockwise: [(x, y, Photo fields or None)], the photos' faces named. With
    ``planning``, a face whose line at altitude ``z`` runs into safe ranges (a tree hugging the face, the area's
    edge) has its photos spread over each clear part of the line instead, covering it end to end: the part of the
    face a camera square on can see (without, photos in a safe range would be dropped and the face's clear parts
    beside it left uncovered). Where a lower tree's safe range blocks the line, the photos for that part are raised
    to the lowest altitude above it (in steps of RAISE_STEP, within half a photo's height of ``z``, below the next
    layer ``z_next`` and in the band) where the line is clear: they see the face above the safe range's top, which
    a camera square on could see and the layer could not; their Photo fields carry that altitude."""
    d = spacing.standoff
    w = spacing.footprint[0]
    xy = np.asarray(target.xy, float)
    n = len(xy)
    ring = []
    for i in range(n):
        a, b = xy[i], xy[(i + 1) % n]
        t = b - a
        length = float(np.hypot(*t))
        t = t / length
        normal = np.array([t[1], -t[0]])  # outward: the footprint is counter-clockwise
        yaw = bearing(-normal[0], -normal[1])
        # the footprints reach the margin beyond either end (a photo 0.5 m off along the face still sees its end)
        m = edge_margin(d)
        centres = [c - m for c in even_centres(length + 2.0 * m, w, spacing.along)]
        if planning is not None:
            ss = np.linspace(-m, length + m, max(2, math.ceil((length + 2.0 * m) / CLEAR_STEP) + 1))
            ok = clear_points(planning, a + ss[:, None] * t + d * normal, z)
            if not ok.all():
                # a clear run wholly beyond the face's ends (the margin's part of the line) sees none of it
                centres = [s0 + c for s0, s1 in clear_runs(ss, ok, CLEAR_STEP) if s1 > 0.0 and s0 < length
                           for c in even_centres(s1 - s0, w, spacing.along)]
            centres = _fill_hidden(planning, a, t, normal, length, d, w, z, z - 0.5 * spacing.footprint[1], centres)
        blocks = [(c, [(c, None, d)]) for c in centres]  # (where along the face it starts, its photos in order)
        if planning is not None and not ok.all():
            h = spacing.footprint[1]
            top = min(z + 0.5 * h, planning.z_max, z_next - RAISE_STEP, target.height + 0.5 * h - RAISE_STEP)
            line = a + ss[:, None] * t + d * normal
            # each blocked part of the face raised once, to the lowest altitude at which it is clear (the margin's
            # part of the line beyond the face's ends is only taken where it is clear at the layer's altitude)
            left = ~ok & (ss >= 0.0) & (ss <= length)
            for zu in np.arange(z + RAISE_STEP, top + 1e-9, RAISE_STEP):
                newly = left & clear_points(planning, line, float(zu))
                if newly.any():
                    blocks += [(s0 + c, [(s0 + c, float(zu), d)]) for s0, s1 in clear_runs(ss, newly, CLEAR_STEP)
                               for c in even_centres(s1 - s0, w, spacing.along)]
                    left &= ~newly
                if not left.any():
                    break
            # Only the parts whose line lies outside the area go nearer: a tree in front of a face hides little that
            # the photos beside and above it do not see (the unseen scenes: >= 97.7 % of the reachable parts), and
            # lines between trees and faces, 2-3 m out, cost two to three times the photos.
            lo_, hi_ = planning.lower, planning.upper
            outside = ~((line[:, 0] >= lo_[0]) & (line[:, 0] <= hi_[0]) & (line[:, 1] >= lo_[1]) & (line[:, 1] <= hi_[1]))
            if (left & outside).any():
                blocks += _nearer(planning, target, spacing, a, t, normal, ss, left & outside, z, z_prev, z_next)
        for _, block in sorted(blocks, key=lambda q: q[0]):
            for s, zu, dist in block:
                p = a + s * t + dist * normal
                what = (yaw, f"face {i}") if zu is None else (yaw, f"face {i}", zu) if dist == d else (yaw, f"face {i}", zu, dist)
                ring.append((float(p[0]), float(p[1]), what))
        # The corner at b: an arc round it where it is convex (the next face turns left), else straight on.
        c = xy[(i + 2) % n] - b
        nxt = np.array([c[1], -c[0]]) / float(np.hypot(*c))
        turn = math.atan2(normal[0] * nxt[1] - normal[1] * nxt[0], float(normal @ nxt))
        if turn > 1e-9:
            steps = max(1, math.ceil(turn / _arc_step(d, keep) - 1e-9))
            a0 = math.atan2(normal[1], normal[0])
            for k in range(steps + 1):
                ang = a0 + turn * k / steps
                ring.append((float(b[0] + d * math.cos(ang)), float(b[1] + d * math.sin(ang)), None))
    return ring


def _nearer(planning: Scenario, target: Target, spacing: Spacing, a, t, normal, ss, left, z: float, z_prev: float,
            z_next: float) -> list:
    """Photos nearer than the standoff for the parts of a face whose line at the standoff lies outside the area (a
    structure near the area's edge; ``left``: those parts' samples): the farthest line
    nearer (in steps of NEAR_STEP, down to the safe range's edge) on which those parts are clear, photos square on
    there covering each clear part end to end with that nearer distance's smaller footprint, in rows covering the
    layer's share of the face (half way to the layers below and above it, ``z_prev`` and ``z_next``; the ground and
    the top for the first and last: the layers' strips overlap, their shares do not), row by row back and forth. The GSD there is finer
    than asked. Blocks for _ring_prism: [(where along the face it starts, [(s, altitude, distance)])]."""
    d = spacing.standoff
    w, h = spacing.footprint
    lo = 0.0 if not math.isfinite(z_prev) else max(0.0, 0.5 * (z_prev + z))
    hi = min(target.height, z + 0.5 * h) if not math.isfinite(z_next) else min(target.height, 0.5 * (z + z_next))
    if hi <= lo:
        return []
    out = []
    dist = d - NEAR_STEP
    while left.any() and dist > planning.safety_margin + NEAR_STEP:
        scale = dist / d
        w2, h2 = w * scale, h * scale
        rows = [min(max(lo + c, planning.z_min), planning.z_max) for c in even_centres(hi - lo, h2, h2 * (1.0 - spacing.side))]
        line = a + ss[:, None] * t + dist * normal
        # a part is taken where every row's line is clear: the rows are flown one after another along it
        newly = left.copy()
        for zr in rows:
            newly &= clear_points(planning, line, zr)
        if newly.any():
            for s0, s1 in clear_runs(ss, newly, CLEAR_STEP):
                along = [s0 + c for c in even_centres(s1 - s0, w2, spacing.along * scale)]
                block = []
                for k, zr in enumerate(rows):
                    block += [(sv, zr, dist) for sv in (along if k % 2 == 0 else along[::-1])]
                out.append((s0, block))
            left &= ~newly
        dist -= NEAR_STEP
    return out


def _ring_pole(target: Target, spacing: Spacing, keep: float, planning: Scenario | None = None, z: float = 0.0,
               z_next: float = math.inf, z_prev: float = -math.inf, pitch: float = 0.0, reach: float = 0.0) -> list:
    """One layer round a pole, counter-clockwise from east: its photos, and chord points between them where a
    chord from one photo to the next would come nearer than ``keep`` to the axis. With ``planning``, a circle that
    runs into safe ranges at altitude ``z`` (trees round a mast) has its photos spread over each clear arc instead,
    covering it end to end (the chord points stay; those inside a safe range are dropped, and the legs between
    the arcs planned round). ``pitch``, ``reach``: a top or bottom layer's pitch and how far above it (below:
    negative) the asked faces end (cylinder_half_angle)."""
    r, d = target.radius, spacing.standoff
    big = r + d
    cx, cy = target.center
    half = cylinder_half_angle(r, spacing, pitch, reach)
    # the front overlap of what neighbours see, and what each covers at the asked GSD touching the next's
    per = min(2.0 * cylinder_seen_half_angle(r, spacing) * (1.0 - spacing.front), 2.0 * half)
    n = max(3, math.ceil(2.0 * math.pi / per - 1e-9))
    sub = max(1, math.ceil((2.0 * math.pi / n) / _arc_step(big, keep + r) - 1e-9))
    photos = [2.0 * math.pi * k / n for k in range(n)]
    if planning is not None:
        m = max(n * sub, math.ceil(2.0 * math.pi * big / CLEAR_STEP))
        grid = 2.0 * math.pi * np.arange(m) / m
        ok = clear_points(planning, np.column_stack([cx + big * np.cos(grid), cy + big * np.sin(grid)]), z)
        if not ok.all():
            # the runs round the circle: start the sweep at a blocked sample, so that no clear arc wraps past it
            k0 = int(np.flatnonzero(~ok)[0])
            vals = np.concatenate([grid[k0:], grid[:k0] + 2.0 * math.pi])
            flags = np.concatenate([ok[k0:], ok[:k0]])
            inset = 2.0 * math.pi / m
            photos = [a0 + c for a0, a1 in clear_runs(vals, flags, inset) for c in even_centres(a1 - a0, 2.0 * half, per)]
        photos = _fill_hidden_pole(planning, target, spacing, z, z - 0.5 * spacing.footprint[1], photos)
    ring = [(ang % (2.0 * math.pi), True) for ang in photos]
    ring += [(2.0 * math.pi * k / (n * sub), False) for k in range(n * sub) if k % sub]
    if planning is not None and len(photos) != n:  # chord points at the photos' old places too: the arcs between
        ring += [(a, False) for a in (2.0 * math.pi * k / n for k in range(n))
                 if min(abs((a - b + math.pi) % (2.0 * math.pi) - math.pi) for b in photos) > 1e-6]
    out = []
    for ang, is_photo in sorted(ring):
        x, y = cx + big * math.cos(ang), cy + big * math.sin(ang)
        out.append((x, y, (bearing(cx - x, cy - y), "side") if is_photo else None))
    return out


def _roof(target: Target, spacing: Spacing, shape) -> list:
    """Lanes over the footprint (along its least rotated rectangle's long side): [(x, y, (yaw, "roof"))]."""
    import shapely

    w, h = spacing.footprint  # the image's width across the lane, its height along it
    rect = np.asarray(shape.minimum_rotated_rectangle.exterior.coords)[:4]
    edges = np.diff(np.vstack([rect, rect[:1]]), axis=0)
    u = edges[int(np.argmax(np.hypot(edges[:, 0], edges[:, 1])))]
    u = u / float(np.hypot(*u))
    v = np.array([-u[1], u[0]])
    pts = np.asarray(shape.exterior.coords)
    pu, pv = pts @ u, pts @ v
    v0, v1 = float(pv.min()), float(pv.max())
    out = []
    m = edge_margin(spacing.standoff)  # the footprints overrun the roof's edges: photos 0.5 m off still see them
    for lane, vc in enumerate(even_centres(v1 - v0 + 2.0 * m, w, w * (1.0 - spacing.side))):
        vv = v0 - m + vc
        strip = shapely.Polygon([u * a + v * b for a, b in ((pu.min() - 1, vv - w / 2), (pu.max() + 1, vv - w / 2),
                                                             (pu.max() + 1, vv + w / 2), (pu.min() - 1, vv + w / 2))])
        part = strip.intersection(shape)
        if part.is_empty:
            continue
        cu = np.asarray(part.exterior.coords if part.geom_type == "Polygon" else part.convex_hull.exterior.coords) @ u
        u0, u1 = float(cu.min()), float(cu.max())
        along = [u0 - m + c for c in even_centres(u1 - u0 + 2.0 * m, h, h * (1.0 - spacing.front))]
        if lane % 2:
            along.reverse()
        heading = -u if lane % 2 else u
        for a in along:
            p = u * a + v * vv
            out.append((float(p[0]), float(p[1]), (bearing(*heading), "roof")))
    return out


def _fits(scenario: Scenario, p) -> str | None:
    """Why the point cannot be flown to (None: it can): outside the area or the band, or inside a safe range."""
    lo, hi = scenario.lower, scenario.upper
    if not (lo[0] - BOX_TOLERANCE <= p[0] <= hi[0] + BOX_TOLERANCE and lo[1] - BOX_TOLERANCE <= p[1] <= hi[1] + BOX_TOLERANCE):
        return "outside the area"
    if not lo[2] - BOX_TOLERANCE <= p[2] <= hi[2] + BOX_TOLERANCE:
        return "outside the altitude band"
    _, reasons = clearance_check(scenario, np.array([p, [p[0], p[1], p[2] + 1e-9]]))
    if reasons:
        return "inside the safe range of " + reasons[0].split("safe range of ", 1)[1]
    return None


def horizontally_clear(scenario: Scenario, xy) -> bool:
    """Whether ``xy`` lies outside every safe range seen from above, whatever the heights: where a flight part
    may start or end (mstlbo.world.scenario refuses a start or goal inside one: the take-off climbs there)."""
    import shapely

    x, y = float(xy[0]), float(xy[1])
    c, _, rs, _ = _arrays(scenario) if len(scenario.obstacles) else (None, None, None, None)
    if len(scenario.obstacles) and np.any(np.hypot(c[:, 0] - x, c[:, 1] - y) < rs + END_CLEARANCE):
        return False
    if scenario.polygons:
        shapes = np.array([q.shape for q in scenario.polygons], dtype=object)
        if np.min(shapely.distance(shapes, shapely.Point(x, y))) < scenario.safety_margin + END_CLEARANCE:
            return False
    return True


def _ends_in_the_clear(scan: Scan, planning: Scenario, ring: list) -> None:
    """A scan starts and ends where a transit may start or end (horizontally_clear): where its first or last point
    does not (a roof photo above the footprint, a layer above a lower tree), the nearest clear layer point at the
    same altitude is flown to first or last."""
    lo, hi = planning.lower, planning.upper  # inside the area less the allowance (with_band_inset) too
    clear = [(x, y) for x, y, _ in ring if lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and horizontally_clear(planning, (x, y))]
    if not clear or not scan.points:
        return
    for end in (0, -1):
        p = scan.points[end][0]
        if horizontally_clear(planning, p):
            continue
        x, y = min(clear, key=lambda q: math.hypot(q[0] - p[0], q[1] - p[1]))
        q = ((x, y, p[2]), None)
        if end == 0:
            scan.points.insert(0, q)
        else:
            scan.points.append(q)


def _with_raised_runs(planning: Scenario, ring: list, z: float, layer: int, target: Target, spacing: Spacing,
                      dropped: dict, pitch: float = 0.0) -> list:
    """A layer's candidates [(position, Photo or None)] from its ring, in order. A run of photos raised above a
    lower safe range (_ring_prism) is flown to by climbing where a point at the layer's altitude is (clear, and so
    is everything above it) and across at the raised altitude: through, from the last point to the next one's
    place, and down there; or out and back along the run to the last point, or to the next one, where going
    through is not clear (a taller tree beyond). Only ways whose every leg is clear (clearance_check) are taken:
    a detour cannot be planned from above a lower safe range (a transit's end must be clear seen from above), so
    a run with none is dropped, its photos counted in ``dropped``."""
    gsd = spacing.gsd_cm

    def cand(x, y, what):
        zz = what[2] if what is not None and len(what) > 2 else z
        dist = what[3] if what is not None and len(what) > 3 else spacing.standoff  # a photo nearer than the standoff
        photo = None if what is None else Photo((x, y, zz), what[0], pitch, target.name, what[1], layer, dist,
                                                spacing.camera.gsd_cm(dist) if dist != spacing.standoff else gsd)
        return (x, y, zz), photo

    def clear(points) -> bool:
        return not clearance_check(planning, np.asarray(points, float))[1]

    out, k, n = [], 0, len(ring)
    while k < n:
        x, y, what = ring[k]
        if what is None or len(what) < 3:
            out.append(cand(x, y, what))
            k += 1
            continue
        j = k
        while j + 1 < n and ring[j + 1][2] is not None and len(ring[j + 1][2]) > 2 and abs(ring[j + 1][2][2] - what[2]) < SAME_POINT:
            j += 1
        zu = what[2]
        run = [cand(*ring[q]) for q in range(k, j + 1)]
        path = [p for p, _ in run]
        back = [(p, None) for p in path[-2::-1]]  # the run flown back, without photos
        before = out[-1][0] if out else None
        after = cand(*ring[j + 1])[0] if j + 1 < n else None
        up_b = None if before is None else (before[0], before[1], zu)
        up_a = None if after is None else (after[0], after[1], zu)
        k = j + 1
        if before is not None and after is not None and clear([before, up_b, *path, up_a, after]):
            out += [(up_b, None), *run, (up_a, None)]
        elif before is not None and clear([before, up_b, *path]):
            out += [(up_b, None), *run, *back, (up_b, None), (before, None)]
        elif after is not None and clear([after, up_a, *path[::-1]]):
            # to the next point first, then up and along the run from its far end, and back down there
            out += [cand(*ring[j + 1]), (up_a, None), *(run[::-1]), *[(p, None) for p in path[1:]], (up_a, None),
                    (after, None)]
            k = j + 2
        else:
            key = "raised above a lower safe range, with no clear way up to them and back"
            dropped[key] = dropped.get(key, 0) + len(run)
    return out


def _keep_fitting(scan: Scan, planning: Scenario, candidates: list, dropped: dict) -> None:
    """Append to the scan's points the ``candidates`` [(position, Photo or None)] that can be flown to (_fits),
    merging a photo into a point already there; a roof photo that cannot is counted in ``dropped`` (a layer's were
    counted from its plain ring), and so is a layer's photo placed on a clear part yet refused by the clearance
    check (rare)."""
    for p, photo in candidates:
        why = _fits(planning, p)
        if why is not None:
            if photo is not None and photo.layer < 0:
                dropped[why] = dropped.get(why, 0) + 1
            elif photo is not None:
                key = f"{why} (placed beside it, refused by the clearance check)"
                dropped[key] = dropped.get(key, 0) + 1
            continue
        if scan.points and np.linalg.norm(np.subtract(scan.points[-1][0], p)) < SAME_POINT:
            if photo is not None and scan.points[-1][1] is None:
                scan.points[-1] = (p, photo)
            continue
        scan.points.append((p, photo))


def scan_target(target: Target, spacing: Spacing, planning: Scenario, entry_hint=None, inset: float = 0.0) -> Scan:
    """The scan of ``target`` (its layers, then its roof where asked), starting at the layer point nearest
    ``entry_hint`` (ENU xy; default the scenario's start). ``planning``: the scenario as planned, every safe range
    grown by the flight allowance (mstlbo.planning.plan.with_allowance), against which each point is kept or
    dropped. The standoff must already be checked beyond the margin (check_standoff). ``inset``: how far inside the
    band's floor and top and the area's edges the points are held (the flight allowance: with_band_inset)."""
    import shapely

    band = planning  # the band as asked: what the refusals name
    planning = with_band_inset(planning, inset)
    held = f" less the {inset:g} m flight allowance" if inset > 0 else ""
    scan = Scan(target)
    margin = planning.safety_margin
    keep = margin + ARC_KEEP * (spacing.standoff - margin)
    make = _ring_prism if target.kind == "prism" else _ring_pole
    ring = make(target, spacing, keep)  # as if nothing stood in the way: what is dropped is counted from it
    hint = np.asarray(planning.start[:2] if entry_hint is None else entry_hint[:2], float)

    def rotated(r):  # each layer starts at its photo nearest the first layer's start (odd layers run backwards)
        keys = [k for k, q in enumerate(r) if q[2] is not None] or list(range(len(r)))
        first = min(keys, key=lambda k: float(np.hypot(r[k][0] - hint[0], r[k][1] - hint[1])))
        return r[first:] + r[:first]

    ring = rotated(ring)
    layers, pitches, bottom, top = layer_plan(target.height, spacing, planning.z_min, planning.z_max)
    scan.layers = layers
    face_top = target.height if math.isfinite(target.height) else None
    where = target.where or "inspect.targets"
    if not layers:
        # The lowest layer (at the band's floor) sees down to z_min - h/2 only: a structure lower than that has no
        # face any photo of a layer could see. A standoff d sees h = d * SH / F high, so d >= 2 (z_min - height) F / SH.
        cam = spacing.camera
        need = 2.0 * (planning.z_min - target.height) * cam.focal_length_mm / cam.sensor_height_mm
        floor = f" (the band's floor {band.z_min:g} m{held.replace(' less', ' plus')})" if inset > 0 else ""
        why = (f"{target.name}'s faces (up to {target.height:g} m) lie below what any layer in the altitude band sees: the "
               f"lowest, at {planning.z_min:g} m{floor}, sees down to {planning.z_min - 0.5 * spacing.footprint[1]:.2f} m "
               f"(photos {spacing.footprint[1]:.2f} m high at the standoff {spacing.standoff:.2f} m); lower the band's floor "
               f"below {target.height + 0.5 * spacing.footprint[1] - inset:.2f} m or ask for a standoff of at least {need:.2f} m")
        if not target.roof:
            raise ScenarioError(planning.source, where, why)
        scan.notes.append(f"{target.name}: no face is photographed, only its roof: {why.split(': ', 1)[1]}")
    scan.asked = (float(bottom), float(top))  # asked_faces: layer_plan's (bottom, top), as worked out above
    # One line per target the band cannot photograph whole: the asked part (what coverage is judged on)
    if face_top is None:
        scan.notes.append(f"{target.name}: faces asked up to {top:.1f} m (it is taller than the box; the band's top "
                          f"{band.z_max:g} m, photos held up to {planning.z_max:g} m)")
    elif layers and (bottom > 1e-9 or top < face_top - 1e-9):
        low, high = bottom > 1e-9, top < face_top - 1e-9  # the foot, the top left out
        part = (f"from {bottom:.1f} to {top:.1f} m" if low and high else
                f"from {bottom:.1f} m" if low else f"up to {top:.1f} m")
        band_end = ([f"the band's floor {band.z_min:g} m"] if low else []) + \
                   ([f"the band's top {band.z_max:g} m"] if high else [])
        fix = []
        if low:
            fix.append("lower the band's floor")
        if high:
            ceiling = ceiling_for_whole(target.height, spacing, planning.z_min, planning.z_max, inset)
            fix.append(f"raise the band's ceiling{'' if ceiling is None else f' to {ceiling:.1f} m'}")
        scan.notes.append(f"{target.name}: faces asked {part} of {face_top:.1f} m ({' and '.join(band_end)}); "
                          f"{' and '.join(fix)} to scan it whole")
    gsd = spacing.gsd_cm
    candidates = []
    dropped = {}
    moved = 0
    rings = []
    for k, z in enumerate(layers):
        # A pole's top and bottom layers cover its rows out to the asked top and bottom (_ring_pole)
        edge = ({} if target.kind != "pole" else {"pitch": pitches[k], "reach": top - z} if k == len(layers) - 1
                else {"pitch": pitches[k], "reach": bottom - z} if k == 0 else {})
        plain = rotated(make(target, spacing, keep, **edge)) if edge else ring
        # The photos as if nothing stood in the way: those that cannot be taken are counted as dropped, and said.
        for x, y, what in plain:
            why = None if what is None else _fits(planning, (x, y, z))
            if why is not None:
                dropped[why] = dropped.get(why, 0) + 1
        layer_ring = make(target, spacing, keep, planning, z, layers[k + 1] if k + 1 < len(layers) else math.inf,
                          layers[k - 1] if k > 0 else -math.inf, **edge)
        if layer_ring != plain:
            layer_ring = rotated(layer_ring)
            nominal = {(round(x, 6), round(y, 6)) for x, y, what in plain if what is not None}
            moved += sum(1 for x, y, what in layer_ring if what is not None and (round(x, 6), round(y, 6)) not in nominal)
        rings.append(layer_ring)
        candidates += _with_raised_runs(planning, [(x, y, what) for x, y, what in (layer_ring if k % 2 == 0 else layer_ring[::-1])],
                                        z, k, target, spacing, dropped, pitches[k])
    if moved:
        scan.notes.append(f"{target.name}: {moved} photo(s) placed beside the safe ranges and trees in the plain layout's way, "
                          "square on to what of the faces can be seen round them")

    if target.roof:
        z_roof = target.height + spacing.standoff
        if z_roof > planning.z_max + BOX_TOLERANCE:
            raise ScenarioError(planning.source, "inspect.roof", f"{target.name}'s roof at {target.height:g} m seen from the "
                                f"standoff {spacing.standoff:.2f} m needs {z_roof:.2f} m, above the altitude band's "
                                f"{band.z_max:g} m{held}")
        if z_roof < planning.z_min - BOX_TOLERANCE:  # higher would see it coarser than asked: refused, not moved up
            raise ScenarioError(planning.source, "inspect.roof", f"{target.name}'s roof at {target.height:g} m seen from the "
                                f"standoff {spacing.standoff:.2f} m needs {z_roof:.2f} m, below the altitude band's floor "
                                f"{band.z_min:g} m{held.replace(' less', ' plus')}")
        shape = shapely.Polygon(target.xy) if target.kind == "prism" else shapely.Point(*target.center).buffer(target.radius, 32)
        lanes = _roof(target, spacing, shape)
        roof = [((x, y, z_roof), Photo((x, y, z_roof), yaw, -90.0, target.name, face, -1, spacing.standoff, gsd))
                for x, y, (yaw, face) in lanes]
    _keep_fitting(scan, planning, candidates, dropped)
    if target.roof:
        # climb where the last layer ended (its last point kept: a corner point dropped inside a tree's safe range
        # put the climb there, and it was dropped too: seed 31102's depot flew diagonally up through a tree to its
        # roof, no detour could end over the roof, and all 16 roof photos were dropped), then over the roof: never
        # across its edge below the ceiling
        if scan.points:
            last = scan.points[-1][0]
            roof.insert(0, ((last[0], last[1], z_roof), None))
        _keep_fitting(scan, planning, roof, dropped)
    _ends_in_the_clear(scan, planning, [q for r in rings or [ring] for q in r])
    near = [ph.distance_m for ph in scan.photos if ph.distance_m < spacing.standoff - 1e-9]
    if near:
        scan.notes.append(f"{target.name}: {len(near)} of its photo(s) nearer than the standoff (down to {min(near):.2f} m: a "
                          "finer GSD), where the line at the standoff lies outside the area")
    scan.unfilled, scan.fill_planning = list(scan.points), planning
    unseen, said = _fill_unseen(scan, spacing, planning)
    if unseen:
        scan.fill_note = len(scan.notes)
        scan.notes.append(_fill_note(scan, unseen))
    for face, share in said:
        scan.notes.append(f"{target.name}: {face}: {100.0 * share:.1f} % of its asked part is seen at the asked GSD from no "
                          "clear position inside the area the planner tries: left unphotographed")
    for why, count in dropped.items():
        why = why.replace("outside the area", f"outside the area{held}", 1)
        scan.notes.append(f"{target.name}: {count} photo(s) dropped: {why}")
    if not scan.photos:
        raise ScenarioError(planning.source, where, f"{target.name}: no photo position can be flown to "
                            f"({'; '.join(dropped) or 'none found'})")
    return scan
