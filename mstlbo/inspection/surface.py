"""What a photo sees of the structures' surfaces, and at what GSD: the one definition of "covered at the asked GSD"
that the planner's coverage (mstlbo.inspection.coverage, the scan's rules in mstlbo.inspection.scan) and the
judgement of the flown photos (mission.analysis.inspection) share (docs/inspection.md, "Judging the photos").

- **The camera** is mstlbo.inspection.camera's pinhole, level (its width horizontal), its axis a compass bearing and
  a pitch (0 level, -90 straight down): ``axis``, ``camera_frame``.
- **The surfaces** are the plan's targets as plan.json's ``inspection.targets`` holds them (a prism's walls, a pole's
  cylinder, roofs where asked), sampled on a grid (``target_faces``); every obstacle of the scenario is a surface a
  ray can meet (``occluders``, ``first_hit``).
- **A photo sees** a sample point inside its frame, in front of it, on a surface facing it, where the ray from the
  camera meets nothing before it (``photo_view``); its **GSD** there is the longer side of one pixel's footprint on
  the surface's tangent plane (``pixel_gsd_cm``): on a face square on at the standoff d, the camera's GSD at d
  everywhere in the frame; coarser on a slanting or curved surface.
- **Covered** (``covered``): seen by some photo at a GSD no coarser than the asked one x GSD_TOLERANCE.

The planner plans inside a flight margin (``plan_gsd_limit``, ``edge_margin``): its photos must still cover what they
are planned to when flown up to FLIGHT_POSITION_M away and FLIGHT_POINTING_DEG off.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .camera import Camera

GSD_TOLERANCE = 1.25  # a surface point counts as seen at the asked GSD where its GSD is at most this x the asked
HIT_TOLERANCE_M = 0.02  # a ray's first hit this close to a surface point: the point is seen, not hidden
MAX_SAMPLES = 40_000  # the surface sampled at most this densely (the grid step grows on large structures)
CYLINDER_COLUMNS = 72  # a pole's side sampled at least every 5 degrees round (a thin mast's gaps between photos are narrow)
# The flight errors the scan is planned to bear (SITL flew the yard's photos within 0.62 m and 0.66 degrees on 4.0.7,
# a mast's within 0.09 m and 0.85 degrees on V4.7.0-dev; a real vehicle in light wind within about these): each
# planned photo still covers what it is planned to when taken this far off.
FLIGHT_POSITION_M = 0.5
FLIGHT_POINTING_DEG = 1.5


def covered(gsd_cm, asked_cm: float):
    """Per sample point's best GSD (cm/px, inf where unseen): covered at the asked GSD (to 1e-6: plan.json rounds
    positions to the micrometre)."""
    return np.asarray(gsd_cm) <= asked_cm * GSD_TOLERANCE * (1.0 + 1e-6)


def plan_gsd_limit(asked_cm: float, standoff: float) -> float:
    """The coarsest GSD (cm/px) a planned photo may see a point it is planned to cover at: the judgement's limit
    (asked x GSD_TOLERANCE) less a photo taken FLIGHT_POSITION_M farther away (the GSD grows with the distance)."""
    return asked_cm * GSD_TOLERANCE * standoff / (standoff + FLIGHT_POSITION_M)


def edge_margin(standoff: float) -> float:
    """How far (m) a scan's footprints reach beyond a face's edges (its ends, top and bottom; a roof's edges): a
    photo FLIGHT_POSITION_M off along the face, or FLIGHT_POINTING_DEG off at the standoff, still reaches the edge."""
    return FLIGHT_POSITION_M + standoff * math.tan(math.radians(FLIGHT_POINTING_DEG))

# ---------------------------------------------------------------- the camera's pose

def axis(yaw_deg, pitch_deg) -> np.ndarray:
    """The camera axis (ENU unit vector) for a compass bearing and a pitch (0 level, -90 straight down)."""
    y, p = np.radians(yaw_deg), np.radians(pitch_deg)
    return np.array([np.sin(y) * np.cos(p), np.cos(y) * np.cos(p), np.sin(p)])


def camera_frame(yaw_deg: float, pitch_deg: float, roll_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """right, up, forward (ENU unit vectors) of the image: level (roll 0), its width horizontal, as the planner's
    camera (docs/inspection.md, "The camera"). Looking straight down, the image's up is the yaw's direction."""
    y = math.radians(yaw_deg)
    fwd = axis(yaw_deg, pitch_deg)
    right = np.array([math.cos(y), -math.sin(y), 0.0])
    up = np.cross(right, fwd)
    if roll_deg:
        r = math.radians(roll_deg)  # clockwise as seen from behind the camera, as a vehicle rolls right
        right, up = right * math.cos(r) - up * math.sin(r), up * math.cos(r) + right * math.sin(r)
    return right, up, fwd


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


# ---------------------------------------------------------------- the surfaces

@dataclass
class Face:
    """One asked face of a target, sampled on a grid: points (n, 3), outward normals (n, 3), the cell area (m2),
    and the grid (rows, cols, each point's row and col; u along the face, v up it, or across a roof)."""

    target: str
    face: str
    kind: str  # "wall" | "cylinder" | "roof"
    points: np.ndarray
    normals: np.ndarray
    cell_m2: float
    row: np.ndarray
    col: np.ndarray
    u: np.ndarray
    v: np.ndarray
    shape: tuple[int, int]
    height_m: float


def _grid(length: float, step: float) -> np.ndarray:
    n = max(1, math.ceil(length / step - 1e-9))
    return (np.arange(n) + 0.5) * (length / n)


def target_faces(insp: dict, z_top: float, step: float) -> list[Face]:
    """Every asked face of every target of plan.json's inspection: a prism's walls (face K: the footprint's edge
    from vertex K, counter-clockwise), a pole's side, and roofs where asked; from the ground to the height (a
    structure taller than the box: to ``z_top``)."""
    import shapely

    faces = []
    for t in insp["targets"]:
        h = float(t["height_m"]) if t.get("height_m") is not None else z_top
        vs = _grid(h, step)
        if t["kind"] == "prism":
            xy = np.asarray(t["footprint_enu"], float)
            for k in range(len(xy)):
                a, b = xy[k], xy[(k + 1) % len(xy)]
                length = float(np.hypot(*(b - a)))
                us = _grid(length, step)
                cc, rr = np.meshgrid(np.arange(len(us)), np.arange(len(vs)))
                pts, nrm = face_points(t, f"face {k}", us[cc.ravel()], vs[rr.ravel()], z_top)  # outward: counter-clockwise
                faces.append(Face(t["name"], f"face {k}", "wall", pts, nrm,
                                  (length / len(us)) * (h / len(vs)), rr.ravel(), cc.ravel(), us[cc.ravel()], vs[rr.ravel()],
                                  (len(vs), len(us)), h))
            shape = shapely.Polygon(xy)
        else:
            c, r = np.asarray(t["center_enu"], float), float(t["radius_m"])
            us = _grid(2 * math.pi * r, min(step, 2 * math.pi * r / CYLINDER_COLUMNS))
            cc, rr = np.meshgrid(np.arange(len(us)), np.arange(len(vs)))
            pts, normals = face_points(t, "side", us[cc.ravel()], vs[rr.ravel()], z_top)
            faces.append(Face(t["name"], "side", "cylinder", pts, normals, (2 * math.pi * r / len(us)) * (h / len(vs)),
                              rr.ravel(), cc.ravel(), us[cc.ravel()], vs[rr.ravel()], (len(vs), len(us)), h))
            shape = shapely.Point(*c).buffer(r, 64)
        if t.get("roof"):
            x0, y0, x1, y1 = shape.bounds
            xs, ys = x0 + _grid(x1 - x0, step), y0 + _grid(y1 - y0, step)
            cc, rr = np.meshgrid(np.arange(len(xs)), np.arange(len(ys)))
            inside = shapely.contains_xy(shape, xs[cc.ravel()], ys[rr.ravel()])
            px, py = xs[cc.ravel()][inside], ys[rr.ravel()][inside]
            pts = np.column_stack([px, py, np.full(len(px), h)])
            faces.append(Face(t["name"], "roof", "roof", pts, np.tile([0.0, 0.0, 1.0], (len(px), 1)),
                              ((x1 - x0) / len(xs)) * ((y1 - y0) / len(ys)), rr.ravel()[inside], cc.ravel()[inside],
                              px - x0, py - y0, (len(ys), len(xs)), h))
    return faces


def asked_mask(faces: list[Face], asked: dict) -> np.ndarray:
    """Per sample point of ``faces`` (concatenated): whether it lies in the asked part (docs/inspection.md, "The
    asked faces"): a wall's or a pole's side between its target's asked heights ``asked[target] = (bottom, top)``
    (mstlbo.inspection.coverage.asked_parts; a target not named: from the ground to its top), a roof whole."""
    out = []
    for f in faces:
        if f.kind == "roof" or f.target not in asked:
            out.append(np.ones(len(f.points), bool))
        else:
            lo, hi = asked[f.target]
            out.append((f.v >= lo - 1e-9) & (f.v <= hi + 1e-9))
    return np.concatenate(out) if out else np.zeros(0, bool)


def sample_step(insp: dict, z_top: float, spacing_hint: float) -> float:
    """The grid step: a sixteenth of the photo's shorter side (at most 0.5 m, at least 5 cm), made coarser where
    the structures' area would need more than MAX_SAMPLES points."""
    area = 0.0
    for t in insp["targets"]:
        h = float(t["height_m"]) if t.get("height_m") is not None else z_top
        if t["kind"] == "prism":
            xy = np.asarray(t["footprint_enu"], float)
            per = float(np.sum(np.hypot(*(np.roll(xy, -1, axis=0) - xy).T)))
            x, y = xy[:, 0], xy[:, 1]
            roof = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
        else:
            per, roof = 2 * math.pi * float(t["radius_m"]), math.pi * float(t["radius_m"]) ** 2
        area += per * h + (roof if t.get("roof") else 0.0)
    step = min(0.5, max(0.05, spacing_hint / 16.0))
    return max(step, math.sqrt(area / MAX_SAMPLES))


# ---------------------------------------------------------------- what hides what

@dataclass
class Occluders:
    """Every obstacle as surfaces a ray can meet: vertical wall segments (a, b, height), roof polygons, and pole
    cylinders with their tops. ``labels``: what each surface is ((target, face) for a target's, else the obstacle)."""

    seg_a: np.ndarray  # (E, 2)
    seg_b: np.ndarray
    seg_h: np.ndarray
    seg_label: list
    roofs: list  # (shapely polygon, height, label)
    poles: np.ndarray  # (P, 4): east, north, radius, height
    pole_label: list
    pole_top_label: list

    def within(self, lo, hi) -> "Occluders":
        """Only the surfaces reaching into the box ``lo``..``hi`` (ENU xy): a ray between two points inside it meets
        no other (a neighbour pair's cameras and patch, pair_overlaps)."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        smin, smax = np.minimum(self.seg_a, self.seg_b), np.maximum(self.seg_a, self.seg_b)
        keep = np.all((smax >= lo) & (smin <= hi), axis=1)
        roofs = [q for q in self.roofs if not (q[0].bounds[2] < lo[0] or q[0].bounds[0] > hi[0]
                                               or q[0].bounds[3] < lo[1] or q[0].bounds[1] > hi[1])]
        p = self.poles
        near = ((p[:, 0] + p[:, 2] >= lo[0]) & (p[:, 0] - p[:, 2] <= hi[0]) & (p[:, 1] + p[:, 2] >= lo[1])
                & (p[:, 1] - p[:, 2] <= hi[1])) if len(p) else np.zeros(0, bool)
        return Occluders(self.seg_a[keep], self.seg_b[keep], self.seg_h[keep], [x for x, k in zip(self.seg_label, keep) if k],
                         roofs, p[near], [x for x, k in zip(self.pole_label, near) if k],
                         [x for x, k in zip(self.pole_top_label, near) if k])


def occluders(scenario, insp: dict, z_top: float, region=None) -> Occluders:
    """The scenario's obstacles (the targets among them, by their ``obstacle`` index), the targets labelled by face.
    ``region`` ((xmin, ymin), (xmax, ymax)): only the obstacles reaching into it (the box round the cameras and the
    structures: no ray from a camera to a structure leaves it), so that a town of thousands costs what its few do."""
    import shapely

    def near(x0, y0, x1, y1) -> bool:
        return region is None or not (x1 < region[0][0] or x0 > region[1][0] or y1 < region[0][1] or y0 > region[1][1])

    by_obstacle = {(t["obstacle"]["kind"], t["obstacle"]["index"]): t for t in insp["targets"] if t.get("obstacle")}
    seg_a, seg_b, seg_h, seg_label, roofs = [], [], [], [], []
    for i, q in enumerate(scenario.polygons):
        t = by_obstacle.get(("polygon", i))
        xy = np.asarray(t["footprint_enu"] if t else q.xy, float)
        if t is None and not near(*xy.min(axis=0), *xy.max(axis=0)):
            continue
        h = q.height if math.isfinite(q.height) else z_top + 1000.0
        for k in range(len(xy)):
            seg_a.append(xy[k])
            seg_b.append(xy[(k + 1) % len(xy)])
            seg_h.append(h)
            seg_label.append((t["name"], f"face {k}") if t else (f"polygon {q.name}", "wall"))
        roofs.append((shapely.Polygon(xy), h, (t["name"], "roof") if t else (f"polygon {q.name}", "roof")))
    poles, pole_label, top_label = [], [], []
    for i, o in enumerate(scenario.obstacles):
        t = by_obstacle.get(("pole", i))
        if t is None and not near(o.east - o.radius, o.north - o.radius, o.east + o.radius, o.north + o.radius):
            continue
        h = o.height if math.isfinite(o.height) else z_top + 1000.0
        poles.append([o.east, o.north, o.radius, h])
        pole_label.append((t["name"], "side") if t else (f"obstacle {i}", "side"))
        top_label.append((t["name"], "roof") if t else (f"obstacle {i}", "top"))
    return Occluders(np.asarray(seg_a, float).reshape(-1, 2), np.asarray(seg_b, float).reshape(-1, 2), np.asarray(seg_h, float),
                     seg_label, roofs, np.asarray(poles, float).reshape(-1, 4), pole_label, top_label)


def first_hit(occ: Occluders, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, list]:
    """The distance along each unit ray from ``origin`` to the first surface it meets (inf: none), and that surface's
    label (None where none)."""
    import shapely

    n = len(dirs)
    best = np.full(n, np.inf)
    which = np.full(n, -1)
    labels = []
    o = np.asarray(origin, float)
    dxy = dirs[:, :2]
    eps = 1e-9
    # walls: o + t d = a + s (b - a), 0 <= s <= 1, 0 <= z <= h
    if len(occ.seg_a):
        e = occ.seg_b - occ.seg_a  # (E, 2)
        denom = dxy[:, None, 0] * e[None, :, 1] - dxy[:, None, 1] * e[None, :, 0]  # (n, E)
        w = occ.seg_a[None, :, :] - o[None, None, :2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / denom
            s = (w[..., 0] * dxy[:, None, 1] - w[..., 1] * dxy[:, None, 0]) / denom
            z = o[2] + t * dirs[:, None, 2]  # a level ray along a wall: t inf, z nan (not ok below)
        ok = (np.abs(denom) > eps) & (t > 1e-6) & (s >= 0) & (s <= 1) & (z >= 0) & (z <= occ.seg_h[None, :])
        t = np.where(ok, t, np.inf)
        k = np.argmin(t, axis=1)
        tk = t[np.arange(n), k]
        better = tk < best
        best[better], which[better] = tk[better], k[better]
        labels += occ.seg_label
    base = len(labels)
    for j, (poly, h, label) in enumerate(occ.roofs):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (h - o[2]) / dirs[:, 2]
        ok = np.isfinite(t) & (t > 1e-6) & (t < best)
        if ok.any():
            idx = np.nonzero(ok)[0]
            inside = shapely.contains_xy(poly, o[0] + t[idx] * dirs[idx, 0], o[1] + t[idx] * dirs[idx, 1])
            hit = idx[inside]
            best[hit], which[hit] = t[hit], base + j
        labels.append(label)
    base = len(labels)
    for j, (cx, cy, r, h) in enumerate(occ.poles):
        ox, oy = o[0] - cx, o[1] - cy
        a = dxy[:, 0] ** 2 + dxy[:, 1] ** 2
        b = 2 * (dxy[:, 0] * ox + dxy[:, 1] * oy)
        c = ox * ox + oy * oy - r * r
        disc = b * b - 4 * a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (-b - np.sqrt(np.where(disc >= 0, disc, np.nan))) / (2 * a)
        z = o[2] + t * dirs[:, 2]
        ok = np.isfinite(t) & (t > 1e-6) & (z >= 0) & (z <= h) & (t < best)
        best[ok], which[ok] = t[ok], base + 2 * j
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (h - o[2]) / dirs[:, 2]
            px, py = ox + t * dxy[:, 0], oy + t * dxy[:, 1]
        ok = np.isfinite(t) & (t > 1e-6) & (px * px + py * py <= r * r) & (t < best)
        best[ok], which[ok] = t[ok], base + 2 * j + 1
        labels += [occ.pole_label[j], occ.pole_top_label[j]]
    # the ground: hides nothing between a camera and a surface above it, but ends a frustum's rays that look down past
    # the structures
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -o[2] / dirs[:, 2]
    ok = (dirs[:, 2] < 0) & (t > 1e-6) & (t < best)
    best[ok], which[ok] = t[ok], len(labels)
    labels.append(("the ground", ""))
    return best, [labels[k] if k >= 0 else None for k in which]


# ---------------------------------------------------------------- one photo

@dataclass
class View:
    """What one photo sees: per sample point of every face (concatenated), whether it is seen and its GSD (cm/px,
    inf where unseen)."""

    seen: np.ndarray
    gsd: np.ndarray


def pixel_gsd_cm(camera: Camera, c, right, up, fwd, p, n) -> np.ndarray:
    """The GSD (cm/px) at surface points ``p`` (normals ``n``) seen from ``c``: the longer side of one pixel's
    footprint on the surface's tangent plane there, from the exact pinhole projection (the Jacobian of the
    image-to-surface map). On a face square on at distance d it is camera.gsd_cm(d) anywhere in the frame."""
    f = camera.focal_length_mm
    v = p - c
    z = v @ fwd
    qx, qy = f * (v @ right) / z, f * (v @ up) / z  # image-plane position (mm)
    r = qx[:, None] * right + qy[:, None] * up + f * fwd  # the ray (mm)
    rn = np.sum(r * n, axis=1)
    k = np.sum(v * n, axis=1)  # (p - c) . n
    sides = []
    for e, pitch in ((right, camera.sensor_width_mm / camera.image_width_px), (up, camera.sensor_height_mm / camera.image_height_px)):
        en = n @ e
        j = k[:, None] * (e[None, :] * rn[:, None] - r * en[:, None]) / (rn ** 2)[:, None]  # dP/dq (m per mm)
        sides.append(pitch * np.linalg.norm(j, axis=1))
    return 100.0 * np.maximum(*sides)


def photo_view(camera: Camera, occ: Occluders, points, normals, c, yaw, pitch, roll=0.0) -> View:
    """Which sample points one photo sees, and at what GSD: inside the frame, in front, facing the camera, and the
    first surface its ray meets (nothing between, within HIT_TOLERANCE_M)."""
    right, up, fwd = camera_frame(yaw, pitch, roll)
    hx, hy = camera.half_fov
    v = points - c
    z = v @ fwd
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = (z > 1e-6) & (np.abs(v @ right) <= math.tan(hx) * z + 1e-9) & (np.abs(v @ up) <= math.tan(hy) * z + 1e-9)
    inside &= np.sum(normals * -v, axis=1) > 0
    seen = np.zeros(len(points), bool)
    gsd = np.full(len(points), np.inf)
    idx = np.nonzero(inside)[0]
    if len(idx):
        dist = np.linalg.norm(v[idx], axis=1)
        hit, _ = first_hit(occ, c, v[idx] / dist[:, None])
        vis = hit >= dist - HIT_TOLERANCE_M
        idx = idx[vis]
        seen[idx] = True
        gsd[idx] = pixel_gsd_cm(camera, c, right, up, fwd, points[idx], normals[idx])
    return View(seen, gsd)


BORDER_RAYS = 8  # rays per image side for a photo's footprint outline


def footprint_outline(camera: Camera, occ: Occluders, c, yaw, pitch, roll=0.0, far: float = 50.0) -> dict:
    """The photo's footprint: the rays through the image border (BORDER_RAYS per side, corners first) and the
    centre, met with the first surface each meets; a ray that meets none ends ``far`` away (``hit`` False)."""
    right, up, fwd = camera_frame(yaw, pitch, roll)
    tx, ty = (math.tan(a) for a in camera.half_fov)
    s = np.linspace(-1, 1, BORDER_RAYS + 1)[:-1]
    border = ([(x, -1.0) for x in s] + [(1.0, y) for y in s] + [(-x, 1.0) for x in s] + [(-1.0, -y) for y in s])
    grid = np.array([(0.0, 0.0)] + border)
    d = grid[:, :1] * tx * right + grid[:, 1:] * ty * up + fwd
    d /= np.linalg.norm(d, axis=1)[:, None]
    t, labels = first_hit(occ, c, d)
    hit = np.isfinite(t)
    pts = c + np.where(hit, t, far)[:, None] * d
    return {"centre": pts[0], "centre_hit": labels[0], "centre_distance": float(t[0]) if hit[0] else None,
            "outline": pts[1:], "outline_hit": hit[1:],
            "corners": pts[1 + np.array([0, BORDER_RAYS, 2 * BORDER_RAYS, 3 * BORDER_RAYS])]}


# ---------------------------------------------------------------- what the scan plans with

def wall_ratio(camera: Camera, standoff: float, tilt_deg: float, dz) -> np.ndarray:
    """The GSD at points of a wall square on ``standoff`` away, ``dz`` (m, below the camera: positive) down it, as a
    share of the square-on GSD, for a camera pitched ``tilt_deg`` down towards them; the worst across the frame's
    width there (pixel_gsd_cm: the longer side on the wall)."""
    right, up, fwd = camera_frame(0.0, -tilt_deg)
    dz = np.atleast_1d(np.asarray(dz, float))
    tx = math.tan(camera.half_fov[0])
    # the frame's half width on the wall at that height: the depth along the axis there times tan(half view)
    depth = standoff * math.cos(math.radians(tilt_deg)) + dz * math.sin(math.radians(tilt_deg))
    out = np.zeros(len(dz))
    for s in (0.0, 0.5, 1.0):
        p = np.column_stack([s * tx * depth, np.full(len(dz), standoff), -dz])
        n = np.tile([0.0, -1.0, 0.0], (len(dz), 1))
        out = np.maximum(out, pixel_gsd_cm(camera, np.zeros(3), right, up, fwd, p, n) / camera.gsd_cm(standoff))
    return out


def edge_tilt_deg(camera: Camera, standoff: float, reach_m: float, face_m: float, limit_ratio: float) -> float:
    """The gimbal's pitch (degrees, towards the edge: down for a face's bottom, up for its top) that makes a photo's
    frame reach ``reach_m`` beyond the camera's altitude on a wall ``standoff`` away (the face's edge plus the
    margin), held where the farthest part of the face it sees (its edge, ``face_m`` away, or the frame's edge short of
    it) would be seen coarser than ``limit_ratio`` x the square-on GSD (0: level already reaches it). Tilting trades
    the square-on GSD at the far edge for reach: the least tilt that reaches, or the most the limit allows."""
    hv = camera.half_fov[1]
    need = math.degrees(math.atan2(reach_m, standoff) - hv)
    if need <= 0.0:
        return 0.0

    def fine(t: float) -> bool:
        far = min(max(face_m, 0.0), frame_reach(camera, standoff, t)[0])
        return wall_ratio(camera, standoff, t, far)[0] <= limit_ratio

    if fine(need):
        return need
    lo, hi = 0.0, need
    for _ in range(40):  # the far edge's GSD grows with the tilt: bisection
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fine(mid) else (lo, mid)
    return lo


def frame_reach(camera: Camera, standoff: float, tilt_deg: float) -> tuple[float, float]:
    """How far (m) a photo pitched ``tilt_deg`` towards an edge reaches on a wall ``standoff`` away, towards the
    edge and away from it, from the camera's altitude."""
    hv, t = camera.half_fov[1], math.radians(tilt_deg)
    return standoff * math.tan(hv + t), standoff * math.tan(hv - t)


@lru_cache(maxsize=256)  # pure, and asked once per face sampled or layer planned: nested bisections
def vertical_reach(camera: Camera, standoff: float, limit_ratio: float) -> float:
    """How far (m) up or down a wall ``standoff`` away a camera at one altitude can see a point within
    ``limit_ratio`` x the square-on GSD, pitched towards it (at least half the frame's height, level)."""
    lo, hi = frame_reach(camera, standoff, 0.0)[0], 3.0 * standoff  # beyond 72 degrees down: never within the limit
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        # the tilt the limit allows at that point (edge_tilt_deg holds it there): does its frame reach the point?
        ok = frame_reach(camera, standoff, edge_tilt_deg(camera, standoff, mid, mid, limit_ratio))[0] >= mid * (1 - 1e-9)
        lo, hi = (mid, hi) if ok else (lo, mid)
    return lo


@lru_cache(maxsize=256)  # pure, and asked for every layer and every fill round a pole: a bisection over 19 views
def cylinder_half_angle(camera: Camera, radius: float, standoff: float, limit_cm: float, dz: float = 0.0,
                        error_m: float = 0.0, error_deg: float = 0.0, pitch_deg: float = 0.0, reach: float = 0.0) -> float:
    """Half the angle (radians, about the axis) of a cylinder of ``radius`` that one photo covers from ``standoff``,
    the camera level (or pitched ``pitch_deg``) at the axis: the angle up to which the surface is inside the frame (its half view less
    ``error_deg``), before the horizon (cos a = r / (r + d)), and seen at a GSD (pixel_gsd_cm, the pixel's longer side
    on the surface) no coarser than ``limit_cm``, at the camera's altitude and ``dz`` above and below it (the rows up
    to the next layer's), from the planned position and from any ``error_m`` away from it (16 directions round and up
    and down: the photo taken off, looking the planned way). ``pitch_deg``: a top or bottom layer's pitch;
    ``reach``: a row that far above the camera (below: negative) seen too (the asked top or bottom)."""
    r, d = radius, standoff
    big = r + d
    right, up, fwd = camera_frame(0.0, pitch_deg)  # at (0, -big), looking north at the axis (0, 0)
    c0 = np.array([0.0, -big, 0.0])
    ks = np.arange(16) * (2.0 * math.pi / 16)
    offsets = np.vstack([[0.0, 0.0, 0.0], *([np.column_stack([np.cos(ks), np.sin(ks), np.zeros(16)]) * error_m,
                                             [[0.0, 0.0, error_m], [0.0, 0.0, -error_m]]] if error_m > 0 else [])])
    tx = math.tan(camera.half_fov[0] - math.radians(error_deg))
    horizon = math.acos(r / big)

    def ok(a: float) -> bool:
        # the surface point at angle a from the nearest line, right of it; its normal points out
        n = np.array([math.sin(a), -math.cos(a), 0.0])
        ps = np.array([[r * n[0], r * n[1], z] for z in (0.0, dz, -dz, *((reach,) if reach else ()))])
        if not abs((ps[0] - c0) @ right) <= tx * ((ps[0] - c0) @ fwd) + 1e-12:
            return False
        for o in offsets:
            c = c0 + o
            if np.any(np.sum((ps - c) * n, axis=1) >= 0):  # beyond the horizon from there
                return False
            if np.any(pixel_gsd_cm(camera, c, right, up, fwd, ps, np.tile(n, (len(ps), 1))) > limit_cm):
                return False
        return True

    lo, hi = 0.0, horizon * (1.0 - 1e-9)
    if ok(hi):
        return hi
    for _ in range(60):  # the GSD grows and the frame's reach ends round the curve: bisection
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


# ---------------------------------------------------------------- neighbours' overlap

PAIR_CELLS = 64  # a neighbour pair's overlap is sampled at this many cells across its smaller footprint's shorter side
PAIR_MAX_SAMPLES = 20_000  # and at most this many points for one pair (the step grows past it)


FRAME_STEPS = 32  # a photo's frame on its face (photo_extent) is found on a grid of its footprint's shorter side / this
FRAME_MAX_SAMPLES = 200_000  # and at most this many points of one face for one photo (the step grows past it)
ROW_SHARE = 0.5  # two footprints share a row (a column) where they overlap across (along) by this share of the smaller


def _lane_axis(photos: list[dict], target: str) -> np.ndarray:
    """A roof's lane direction (a unit ENU xy vector): the axial mean of its photos' yaws (lanes alternate their
    direction; a nadir photo's image up is its yaw), so that "along a lane" is one direction for the whole roof."""
    ys = [math.radians(2.0 * q["gimbal_yaw_deg"]) for q in photos if q["target"] == target and q["face"] == "roof"]
    half = 0.5 * math.atan2(sum(math.sin(y) for y in ys), sum(math.cos(y) for y in ys))
    return np.array([math.sin(half), math.cos(half)])


def photo_extent(camera: Camera, t: dict, face: str, photo: dict, z_top: float, lane=None) -> tuple | None:
    """Where a planned photo's frame falls on its own face, unoccluded: (along, across, circumference), along and
    across each an interval (lo, hi) in m. Along and across are the face's own axes, the ones the asked overlaps are
    about: along a wall (u from its vertex K) or round a pole's side (u, unwrapped about the camera's side of the
    axis; ``circumference`` its length, else None) and up it (v); on a roof along the lanes (``lane``: _lane_axis)
    and across them. The frame is the face's points (face_points, on a grid of the footprint's shorter side at the
    photo's distance / FRAME_STEPS; a pole's side at least every half degree) inside the photo's frame, in front of
    it, on the side facing it. None: none is."""
    c = np.asarray(photo["enu"], float)
    right, up, fwd = camera_frame(photo["gimbal_yaw_deg"], photo["gimbal_pitch_deg"])
    tx, ty = (math.tan(a) for a in camera.half_fov)
    h = float(t["height_m"]) if t.get("height_m") is not None else z_top
    dist = float(photo.get("distance_m") or 0.0) or 1.0
    step = max(1e-3, min(camera.footprint(dist)) / FRAME_STEPS)
    circ = None
    if face == "roof":
        import shapely

        shape = (shapely.Polygon(np.asarray(t["footprint_enu"], float)) if t["kind"] == "prism"
                 else shapely.Point(*np.asarray(t["center_enu"], float)).buffer(float(t["radius_m"]), 64))
        x0, y0, x1, y1 = shape.bounds
        du, dv = x1 - x0, y1 - y0
    elif t["kind"] == "prism":
        xy = np.asarray(t["footprint_enu"], float)
        k = int(face.split()[1])
        du, dv = float(np.hypot(*(xy[(k + 1) % len(xy)] - xy[k]))), h
    else:
        circ = 2.0 * math.pi * float(t["radius_m"])
        du, dv = circ, h
    su = min(step, circ / 720.0) if circ is not None else step
    sv = step
    while (du / su) * (dv / sv) > FRAME_MAX_SAMPLES:
        su, sv = su * 1.25, sv * 1.25
    us = (np.arange(max(1, math.ceil(du / su))) + 0.5) * (du / max(1, math.ceil(du / su)))
    vs = (np.arange(max(1, math.ceil(dv / sv))) + 0.5) * (dv / max(1, math.ceil(dv / sv)))
    uu, vv = (m.ravel() for m in np.meshgrid(us, vs))
    pts, nrm = face_points(t, face, uu, vv, z_top)
    if face == "roof":  # face_points keeps the roof's points inside its footprint
        inside = shapely.contains_xy(shape, x0 + uu, y0 + vv)
        uu, vv = uu[inside], vv[inside]
    rel = pts - c
    z = rel @ fwd
    seen = ((z > 1e-9) & (np.abs(rel @ right) <= tx * z + 1e-12) & (np.abs(rel @ up) <= ty * z + 1e-12)
            & (np.einsum("ij,ij->i", rel, nrm) < 0))
    if not seen.any():
        return None
    if face == "roof":
        e = np.asarray(lane, float)
        p = pts[seen, :2]
        along, across = p @ e, p @ np.array([-e[1], e[0]])
        half_a = half_c = 0.5 * su
    elif circ is not None:
        o = np.asarray(t["center_enu"], float)
        ref = math.atan2(c[1] - o[1], c[0] - o[0]) * float(t["radius_m"])
        along, across = ref + (uu[seen] - ref + 0.5 * circ) % circ - 0.5 * circ, vv[seen]
        half_a, half_c = 0.5 * du / len(us), 0.5 * dv / len(vs)
    else:
        along, across = uu[seen], vv[seen]
        half_a, half_c = 0.5 * du / len(us), 0.5 * dv / len(vs)
    # the grid's cells round the points seen: the extent to half a cell either way
    return ((float(along.min()) - half_a, float(along.max()) + half_a),
            (float(across.min()) - half_c, float(across.max()) + half_c), circ)


def neighbour_pairs(photos: list[dict], targets: list[dict], camera: Camera, z_top: float) -> list[tuple[str, int, int]]:
    """The neighbour pairs of plan.json's photos, (kind, i, k), from where their frames fall on their face
    (photo_extent), whatever order the mission takes them in: on one target's face, k is i's **front** neighbour
    where k's frame lies ahead of i's along the face (round a pole's side, along a roof's lanes) more than across it
    (by the offset of their middles over the pair's mean extents), the two share a row (they overlap across by at
    least ROW_SHARE of the smaller's extent) and overlap along, and k is the nearest such (by that scaled offset);
    its **side** neighbour likewise above it (across a roof's lanes), in a column (along by ROW_SHARE), overlapping
    across. So each photo has at most one front and one side neighbour ahead of it, the pair the asked front (along a
    layer or lane) and side (between layers or lanes) overlap are about, and a photo put elsewhere in the flight (the
    fill of what the layers leave unseen, mstlbo.inspection.scan._fill_unseen) neither breaks a layer's pair nor
    makes one with a photo it does not neighbour. The planner's measure (mstlbo.inspection.coverage.plan_overlaps)
    and the judgement (mission.analysis.inspection) both take their pairs from here."""
    by_name = {t["name"]: t for t in targets}
    lanes = {}
    ext = []
    for q in photos:
        t = by_name.get(q["target"])
        if t is None:
            ext.append(None)
            continue
        lane = None
        if q["face"] == "roof":
            lane = lanes.setdefault(q["target"], _lane_axis(photos, q["target"]))
        ext.append(photo_extent(camera, t, q["face"], q, z_top, lane))
    groups: dict = {}
    for i, (q, e) in enumerate(zip(photos, ext)):
        if e is not None:
            groups.setdefault((q["target"], q["face"]), []).append(i)

    def mid_len(iv):
        return 0.5 * (iv[0] + iv[1]), iv[1] - iv[0]

    def shared(a, b, shift=0.0):  # the length two intervals share (b shifted by ``shift``)
        return min(a[1], b[1] + shift) - max(a[0], b[0] + shift)

    pairs = []
    for members in groups.values():
        for i in members:
            (ai, ci, circ) = ext[i]
            (ma, la), (mc, lc) = mid_len(ai), mid_len(ci)
            best = {"front": None, "side": None}
            for k in members:
                if k == i:
                    continue
                ak, ck, _ = ext[k]
                (mak, lak), (mck, lck) = mid_len(ak), mid_len(ck)
                da = mak - ma
                shift = 0.0
                if circ is not None:  # round a pole's side: the shorter way round
                    shift = (da + 0.5 * circ) % circ - 0.5 * circ - da
                    da += shift
                dc = mck - mc
                sa, sc = da / (0.5 * (la + lak)), dc / (0.5 * (lc + lck))
                on_a, on_c = shared(ai, ak, shift), shared(ci, ck)
                dist = math.hypot(sa, sc)
                if sa > 1e-9 and abs(sa) > abs(sc) and on_a > 0 and on_c >= ROW_SHARE * min(lc, lck):
                    kind = "front"
                elif sc > 1e-9 and abs(sc) >= abs(sa) and on_c > 0 and on_a >= ROW_SHARE * min(la, lak):
                    kind = "side"
                else:
                    continue
                if best[kind] is None or dist < best[kind][0] - 1e-12:
                    best[kind] = (dist, k)
            pairs += [(kind, i, best[kind][1]) for kind in ("front", "side") if best[kind] is not None]
    return sorted(pairs, key=lambda p: (p[0] != "front", p[1], p[2]))


def overlap_share(va: np.ndarray, vb: np.ndarray) -> float:
    """A pair's overlap: the share of the points the one that sees fewer sees that the other sees too (for two
    photos square on to a flat face shifted by s along it, 1 - s / w)."""
    both = va & vb
    na, nb = int(va.sum()), int(vb.sum())
    return float(both.sum() / min(na, nb)) if min(na, nb) else 0.0


def face_points(t: dict, face: str, u: np.ndarray, v: np.ndarray, z_top: float) -> tuple[np.ndarray, np.ndarray]:
    """Surface points and outward normals of target ``t``'s ``face`` (as target_faces names and parametrises it: u
    along a wall from its vertex K or round a pole's side from east, v up it; a roof's u, v east and north of its
    bounds' corner, kept inside the footprint) at the parameters ``u``, ``v`` (flat arrays)."""
    import shapely

    h = float(t["height_m"]) if t.get("height_m") is not None else z_top
    if face == "roof":
        shape = (shapely.Polygon(np.asarray(t["footprint_enu"], float)) if t["kind"] == "prism"
                 else shapely.Point(*np.asarray(t["center_enu"], float)).buffer(float(t["radius_m"]), 64))
        x0, y0 = shape.bounds[:2]
        inside = shapely.contains_xy(shape, x0 + u, y0 + v)
        px, py = x0 + u[inside], y0 + v[inside]
        return np.column_stack([px, py, np.full(len(px), h)]), np.tile([0.0, 0.0, 1.0], (len(px), 1))
    if t["kind"] == "prism":
        xy = np.asarray(t["footprint_enu"], float)
        k = int(face.split()[1])
        a, b = xy[k], xy[(k + 1) % len(xy)]
        tang = (b - a) / float(np.hypot(*(b - a)))
        normal = np.array([tang[1], -tang[0], 0.0])
        return np.column_stack([a[0] + u * tang[0], a[1] + u * tang[1], v]), np.tile(normal, (len(u), 1))
    c, r = np.asarray(t["center_enu"], float), float(t["radius_m"])
    ang = u / r
    n = np.column_stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)])
    return np.column_stack([c[0] + r * n[:, 0], c[1] + r * n[:, 1], v]), n


def pair_patch(camera: Camera, t: dict, f: Face, seen: list[np.ndarray], poses: list, coarse_step: float,
               z_top: float) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The samples on which a neighbour pair's overlap is measured: face ``f`` of target ``t`` over the region its
    photos see (``seen``: per photo, which of the face's shared-grid samples it sees), padded by 1.5 of that grid's
    cells and clipped to the face, at a step of the smaller footprint's shorter side / PAIR_CELLS, the footprints of
    the first two of ``poses`` ((position, yaw, pitch, roll): the planned pair) at the depth of what each sees along
    its axis; never coarser than the shared grid, coarser where the region would need more than PAIR_MAX_SAMPLES.
    The points lie on a lattice fixed on the face (multiples of the step from its origin), so the planned pair's
    view is the same points whatever other photos widen the region: the planner's and the judgement's planned
    overlap agree. None: no photo sees the face. A near photo's small footprint so gets a grid as fine, relative to
    it, as a photo at the standoff on the shared one."""
    anyone = np.logical_or.reduce(seen) if seen else np.zeros(len(f.points), bool)
    if not anyone.any():
        return None
    short = math.inf
    for s, (c, yaw, pitch, roll) in list(zip(seen, poses))[:2]:
        if s.any():
            fwd = camera_frame(yaw, pitch, roll)[2]
            depth = float(np.median((f.points[s] - np.asarray(c, float)) @ fwd))
            if depth > 0:
                short = min(short, min(camera.footprint(depth)))
    step = coarse_step if not math.isfinite(short) else min(coarse_step, max(0.005, short / PAIR_CELLS))
    pad = 1.5 * coarse_step
    u, v = f.u[anyone], f.v[anyone]
    if f.kind == "cylinder":  # round the side: u unwrapped about the seen part's middle
        r = float(t["radius_m"])
        circ = 2 * math.pi * r
        mid = math.atan2(float(np.mean(np.sin(u / r))), float(np.mean(np.cos(u / r)))) % (2 * math.pi) * r
        du = (u - mid + 0.5 * circ) % circ - 0.5 * circ
        u0, u1 = mid + max(-0.5 * circ, float(du.min()) - pad), mid + min(0.5 * circ, float(du.max()) + pad)
    else:
        # a wall's grid cells are centred: its full length is u.max() + u.min(); a roof's points are kept inside
        hi_u = math.inf if f.kind == "roof" else float(f.u.max() + f.u.min())
        u0, u1 = max(0.0, float(u.min()) - pad), min(hi_u, float(u.max()) + pad)
    hi_v = math.inf if f.kind == "roof" else f.height_m
    v0, v1 = max(0.0, float(v.min()) - pad), min(hi_v, float(v.max()) + pad)
    while (u1 - u0) * (v1 - v0) / step ** 2 > PAIR_MAX_SAMPLES:
        step *= 1.25
    us = (np.arange(math.floor(u0 / step), math.ceil(u1 / step)) + 0.5) * step
    vs = (np.arange(math.floor(v0 / step), math.ceil(v1 / step)) + 0.5) * step
    uu, vv = np.meshgrid(us, vs)
    pts, nrm = face_points(t, f.face, uu.ravel(), vv.ravel(), z_top)
    return pts, nrm, step


def pair_overlaps(camera: Camera, occ: Occluders, t: dict, f: Face, coarse_step: float, z_top: float,
                  seen: list[np.ndarray], pose_pairs: list) -> tuple[list[float], float | None]:
    """The overlap (overlap_share) of each pair of poses in ``pose_pairs`` ([(pose_a, pose_b)], each pose (position,
    yaw, pitch, roll)) of one neighbour pair, the planned pair first (its footprints set the step), then the photos
    as taken, all measured on one pair_patch of the face (``seen``: the shared-grid views of every pose there, in
    the same order). Also the patch's step (None: nothing seen)."""
    poses = [p for pair in pose_pairs for p in pair]
    patch = pair_patch(camera, t, f, seen, poses, coarse_step, z_top)
    if patch is None:
        return [0.0] * len(pose_pairs), None
    pts, nrm, step = patch
    if not len(pts):
        return [0.0] * len(pose_pairs), step
    cams = np.array([np.asarray(p[0], float)[:2] for p in poses])
    occ = occ.within(np.minimum(pts[:, :2].min(axis=0), cams.min(axis=0)) - 0.1,
                     np.maximum(pts[:, :2].max(axis=0), cams.max(axis=0)) + 0.1)
    out = []
    for a, b in pose_pairs:
        va, vb = (photo_view(camera, occ, pts, nrm, np.asarray(c, float), yaw, pitch, roll).seen for c, yaw, pitch, roll in (a, b))
        out.append(overlap_share(va, vb))
    return out, step
