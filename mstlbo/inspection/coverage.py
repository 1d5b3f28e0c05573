"""The planned coverage of a scan: which parts of each target's faces its planned photos see at the asked GSD, and
which parts could be seen at all (reachable). Used by the unseen-scene tests and the benchmark
(scripts/inspection_benchmark.py).

*Covered* is the judgement's own definition, by the same code (mstlbo.inspection.surface): the faces sampled as the
judgement samples them (``target_faces``, ``sample_step``), a sample covered where some planned photo sees it
(inside its frame, from the side it faces, the first surface its ray meets) at a GSD, the pixel's longer side on
the surface, no coarser than the asked GSD x GSD_TOLERANCE: the figure ``analyze`` reports as ``as_planned_share``
(the plan's photos flown exactly). The scan's rules (mstlbo.inspection.scan) are not used here.

The **asked** part of the faces is the judgement's (``asked_parts``, surface.asked_mask: a face between the heights
the band lets the camera photograph at the asked GSD, mstlbo.inspection.scan.asked_faces, as plan.json records
them; roofs whole): ``asked_share`` is the judgement's ``as_planned_share``, the same samples, the same code.

A sample point p with outward normal n is **reachable** where it is asked, and a camera square on to it at the
standoff, ``c = p + d n`` at the altitude ``p.z`` held in the band less the flight allowance at either end, as the
scan holds its photos (``z_c = clamp(p.z, z_min, z_max)``), lies inside the area and outside every safe range
grown by the flight allowance (the structure's own too), and the sight line from c to p crosses no other
obstacle. A roof point is reachable where the camera straight above it at the standoff is. Reachable is the
planner's own diagnostic (what a camera square on could see round the trees); the judgement's denominator is the
asked part.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..world.scenario import Scenario
from .camera import camera_from
from .surface import (asked_mask, covered, neighbour_pairs, occluders, pair_overlaps, photo_view, sample_step,
                      target_faces)


@dataclass(frozen=True)
class FaceCoverage:
    """One face's samples: how many, how many reachable, how many of those covered (and covered in all); how many
    in the asked part (asked_parts: the judgement's denominator) and how many of those covered."""

    target: str
    face: str
    samples: int
    reachable: int
    covered_reachable: int
    covered: int
    asked: int
    covered_asked: int

    @property
    def share(self) -> float | None:
        """The covered share of the reachable part (None: nothing of it is reachable)."""
        return self.covered_reachable / self.reachable if self.reachable else None

    @property
    def asked_share(self) -> float | None:
        """The covered share of the asked part, as the judgement's ``as_planned_share`` (None: nothing asked)."""
        return self.covered_asked / self.asked if self.asked else None

    def to_dict(self) -> dict:
        return {"target": self.target, "face": self.face, "samples": self.samples, "reachable": self.reachable,
                "covered_reachable": self.covered_reachable, "covered": self.covered, "share": self.share,
                "asked": self.asked, "covered_asked": self.covered_asked, "asked_share": self.asked_share}


def asked_share(faces: list[FaceCoverage]) -> float | None:
    """The covered share of every face's asked part together: what ``analyze`` reports as the overall
    ``as_planned_share`` (its inspection_coverage check's figure for the plan's own photos; the faces' cells of one
    plan are of one size but for roofs, so counted by samples here)."""
    n = sum(f.asked for f in faces)
    return sum(f.covered_asked for f in faces) / n if n else None


def _outside_safe_ranges(planning: Scenario, c: np.ndarray) -> np.ndarray:
    """Per camera position (N, 3): outside every safe range of ``planning`` (its margin already grown)."""
    import shapely

    ok = np.ones(len(c), bool)
    m = planning.safety_margin
    for o in planning.obstacles:
        inside = np.hypot(c[:, 0] - o.east, c[:, 1] - o.north) < o.radius + m
        ok &= ~(inside & (c[:, 2] <= o.height + m))
    for q in planning.polygons:
        near = shapely.distance(q.shape, shapely.points(c[:, :2])) < m
        ok &= ~(near & (c[:, 2] <= q.height + m))
    return ok


def _hidden(scenario: Scenario, own: tuple[str, int], a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per sight line from a[i] to b[i]: whether another obstacle (a pole or polygon, up to its height) hides it.
    The lines are short and the surfaces vertical: a line is hidden where it crosses the obstacle's footprint at
    an altitude below its height (checked at the crossing's lower end, conservative for a rising line)."""
    import shapely

    hidden = np.zeros(len(a), bool)
    if not len(a):
        return hidden
    d = b[:, :2] - a[:, :2]
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-12)
    for k, o in enumerate(scenario.obstacles):
        if own == ("pole", k):
            continue
        t = np.clip(np.einsum("ij,ij->i", np.array([o.east, o.north]) - a[:, :2], d) / dd, 0.0, 1.0)
        closest = a[:, :2] + t[:, None] * d
        z = a[:, 2] + t * (b[:, 2] - a[:, 2])
        hidden |= (np.hypot(closest[:, 0] - o.east, closest[:, 1] - o.north) < o.radius) & (z < o.height)
    if scenario.polygons:
        lines = shapely.linestrings(np.stack([a[:, :2], b[:, :2]], axis=1))
        for k, q in enumerate(scenario.polygons):
            if own == ("polygon", k):
                continue
            # a line ending on the target's face may touch a polygon it shares an edge with: interiors only
            crosses = shapely.intersects(lines, q.shape.buffer(-1e-6))
            low = np.minimum(a[:, 2], b[:, 2]) < q.height
            hidden |= crosses & low
    return hidden


def _samples(doc: dict, scenario: Scenario, step: float | None):
    """What plan_coverage and plan_overlaps measure plan.json's photos on, set up as the judgement sets it up: the
    camera, z_top, the grid's ``step`` (default: the judgement's), the targets' faces, their points and normals
    (concatenated) and the occluders (``scenario``'s obstacles) over them and the photos. None: no face."""
    insp = doc["inspection"]
    camera = camera_from(insp["camera"], "plan.json", "inspection.camera")
    h = insp["footprint_m"]["height"]
    z_top = float(scenario.z_max) + 0.5 * h  # as the judgement's
    if step is None:
        step = sample_step(insp, z_top, min(insp["footprint_m"]["width"], h))
    faces = target_faces(insp, z_top, step)
    if not faces:
        return None
    pts = np.vstack([f.points for f in faces])
    nrm = np.vstack([f.normals for f in faces])
    photos = insp["photos"]
    corners = np.vstack([pts[:, :2], *([np.array([q["enu"][:2] for q in photos], float)] if photos else [])])
    occ = occluders(scenario, insp, z_top, (corners.min(axis=0) - 1.0, corners.max(axis=0) + 1.0))
    return camera, z_top, step, faces, pts, nrm, occ


def asked_parts(doc: dict, scenario: Scenario) -> tuple[dict[str, tuple[float, float]], str | None]:
    """Each target's asked part of its faces, (bottom, top) m (docs/inspection.md, "The asked faces"): plan.json's
    ``faces_asked_m`` as the planner recorded it (mstlbo.inspection.scan.asked_faces), or, for a plan made before
    it recorded them, worked out the same way from the plan's band (held its flight allowance inside the floor and
    top, as the scan holds its photos), camera, GSD and overlaps; then the second value says so (else None)."""
    from .camera import spacing as make_spacing
    from .scan import asked_faces, with_band_inset

    insp = doc["inspection"]
    out, computed = {}, []
    space = band = None
    for t in insp["targets"]:
        got = t.get("faces_asked_m")
        if isinstance(got, (list, tuple)) and len(got) == 2:
            out[t["name"]] = (float(got[0]), float(got[1]))
            continue
        if space is None:
            camera = camera_from(insp["camera"], "plan.json", "inspection.camera")
            space = make_spacing(camera, standoff=float(insp["standoff_m"]), front=float(insp["overlap_front_percent"]) / 100.0,
                                 side=float(insp["overlap_side_percent"]) / 100.0,
                                 **({"up_deg": float(insp["gimbal_up_deg"])} if "gimbal_up_deg" in insp else {}))
            band = with_band_inset(scenario, float(doc.get("flight_allowance_m") or 0.0))
        h = float(t["height_m"]) if t.get("height_m") is not None else float("inf")
        out[t["name"]] = asked_faces(h, space, band.z_min, band.z_max)
        computed.append(t["name"])
    why = None
    if computed:
        why = (f"the plan records no asked heights (faces_asked_m: planned before they were recorded) for "
               f"{', '.join(computed)}: worked out from its band (held {float(doc.get('flight_allowance_m') or 0.0):g} m "
               f"inside), camera and GSD as the planner does: "
               + "; ".join(f"{n} {out[n][0]:.2f}-{out[n][1]:.2f} m" for n in computed))
    return out, why


def plan_coverage(doc: dict, scenario: Scenario, planning: Scenario, step: float | None = None,
                  inset: float | None = None) -> list[FaceCoverage]:
    """Each target's faces' coverage by plan.json's ``inspection.photos`` (``doc``): ``scenario`` as planned (its
    obstacles hide faces), ``planning`` the same with the flight allowance (where a camera may stand), its band held
    ``inset`` inside the floor and top as the scan holds its photos (default: the plan's flight allowance;
    mstlbo.inspection.scan.with_band_inset). ``step``: the samples' grid (default: the judgement's)."""
    from .scan import with_band_inset

    planning = with_band_inset(planning, (doc.get("flight_allowance_m") or 0.0) if inset is None else inset)
    insp = doc["inspection"]
    d = insp["standoff_m"]
    gsd = insp["gsd_cm_px"]
    got = _samples(doc, scenario, step)
    if got is None:
        return []
    camera, _, _, faces, pts, nrm, occ = got
    photos = insp["photos"]
    best = np.full(len(pts), np.inf)
    for q in photos:
        best = np.minimum(best, photo_view(camera, occ, pts, nrm, np.asarray(q["enu"], float), q["gimbal_yaw_deg"],
                                           q["gimbal_pitch_deg"]).gsd)
    seen_all = covered(best, gsd)
    asked_all = asked_mask(faces, asked_parts(doc, scenario)[0])  # the judgement's asked part, the same code
    lo, hi = planning.lower, planning.upper
    by_name = {t["name"]: t for t in insp["targets"]}
    out, k0 = [], 0
    for f in faces:
        sel = slice(k0, k0 + len(f.points))
        k0 += len(f.points)
        p, n, seen, asked = f.points, f.normals, seen_all[sel], asked_all[sel]
        target = by_name[f.target]
        own = (target["obstacle"]["kind"], target["obstacle"]["index"])
        if f.kind == "roof":
            cams = p + np.array([0.0, 0.0, d])
        else:
            cams = p + d * n
            cams[:, 2] = np.clip(p[:, 2], planning.z_min, planning.z_max)
        in_box = ((cams[:, 0] >= lo[0]) & (cams[:, 0] <= hi[0]) & (cams[:, 1] >= lo[1]) & (cams[:, 1] <= hi[1])
                  & (cams[:, 2] >= lo[2] - 1e-9) & (cams[:, 2] <= hi[2] + 1e-9))
        reach = asked & in_box & _outside_safe_ranges(planning, cams)
        reach[reach] &= ~_hidden(scenario, own, cams[reach], p[reach])
        out.append(FaceCoverage(f.target, f.face, len(p), int(reach.sum()), int((reach & seen).sum()), int(seen.sum()),
                                int(asked.sum()), int((asked & seen).sum())))
    return out


def plan_overlaps(doc: dict, scenario: Scenario, step: float | None = None) -> list[dict]:
    """Each neighbour pair of plan.json's photos (surface.neighbour_pairs: by where their frames fall on the face, the
    judgement's pairs) with its planned overlap, measured on the
    pair's own grid (surface.pair_overlaps) as the judgement measures a pair's ``as_planned``: {kind, planned: [i,
    k], target, face, overlap, grid_m}. ``scenario`` as planned (its obstacles hide faces)."""
    insp = doc["inspection"]
    got = _samples(doc, scenario, step)
    photos = insp["photos"]
    if got is None or not photos:
        return []
    camera, z_top, step, faces, pts, nrm, occ = got
    face_of = np.concatenate([np.full(len(f.points), k) for k, f in enumerate(faces)])
    by_name = {t["name"]: t for t in insp["targets"]}
    index = {(f.target, f.face): k for k, f in enumerate(faces)}
    cache: dict = {}

    def seen(i, on):
        if i not in cache:
            q = photos[i]
            cache[i] = photo_view(camera, occ, pts, nrm, np.asarray(q["enu"], float), q["gimbal_yaw_deg"],
                                  q["gimbal_pitch_deg"]).seen
        return cache[i][on]

    def pose(i):
        q = photos[i]
        return np.asarray(q["enu"], float), q["gimbal_yaw_deg"], q["gimbal_pitch_deg"], 0.0

    out = []
    for kind, i, k in neighbour_pairs(photos, insp["targets"], camera, z_top):
        fi = index.get((photos[i]["target"], photos[i]["face"]), -1)
        if fi < 0:
            share, cell = [0.0], None
        else:
            on = face_of == fi
            share, cell = pair_overlaps(camera, occ, by_name[faces[fi].target], faces[fi], step, z_top,
                                        [seen(i, on), seen(k, on)], [(pose(i), pose(k))])
        out.append({"kind": kind, "planned": [i, k], "target": photos[i]["target"], "face": photos[i]["face"],
                    "overlap": share[0], "grid_m": cell})
    return out
