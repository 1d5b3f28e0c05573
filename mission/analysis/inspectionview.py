"""An inspection's photos and coverage in the rerun viewer, photo by photo (issue 31 item 5; docs/inspection.md, "In
the viewer"): each photo's camera frustum (the camera to its footprint's corners) and footprint outline at
``world/inspection/photos/N`` from its time on, the structures' surface samples at ``world/inspection/coverage``
painted as the photos come (class 0 unseen, 1 seen only coarser than the asked GSD x the tolerance, 2 covered), the
planned photos at ``world/inspection/planned``. One drawing for both viewers: recording.rrd after the flight
(:func:`inspection_rerun`, from the judgement of the log's photos) and the live stream during it
(:mod:`mission.analysis.live`, from the vehicle's CAMERA_FEEDBACK: :class:`LivePhotos`).

The geometry is mstlbo.inspection.surface's (the surface sampled as the judgement samples it, what a photo sees and
at what GSD, the definition of covered), as the planner and the judgement use it: :class:`Painter` only keeps, per
sample point, the finest GSD the photos so far saw it at.

The coverage's points are logged once (static) and their classes at each photo's time, through an annotation
context (two bytes a point, not a colour each): recording.rrd holds the coverage after every photo at the cost of
its class ids.
"""
from __future__ import annotations

import math

import numpy as np

COVERAGE = "world/inspection/coverage"
PHOTOS = "world/inspection/photos"
PLANNED = "world/inspection/planned"
TIMELINE = "flight_time"  # recording.TIMELINE, not imported: recording imports this module (an import circle)
UNSEEN, COARSE, COVERED = 0, 1, 2
CLASSES = ((UNSEEN, "unseen", (198, 40, 40)), (COARSE, "seen only coarser than asked", (249, 168, 37)),
           (COVERED, "covered at the asked GSD", (46, 125, 50)))
PHOTO_RGB, PLANNED_RGB = (21, 101, 192), (242, 194, 0)
FAR_STANDOFFS = 2.0  # a border ray that meets nothing ends this many standoffs away (as the judgement draws it)
REGION_PAD_M = 10.0  # the occluders kept: those within this of the structures and the planned photos (live)
MATCH_RADIUS_M = 5.0  # a photo taken farther than this from every planned one not yet taken is an extra
MATCH_YAW_DEG = 30.0  # and, among those near, the next in the plan's order whose heading is within this


class Painter:
    """The structures' surface samples and the finest GSD (cm/px, inf where unseen) any photo so far saw each at."""

    def __init__(self, camera, occ, faces, asked_gsd: float, far_m: float):
        self.camera, self.occ, self.faces, self.asked_gsd, self.far_m = camera, occ, faces, float(asked_gsd), far_m
        self.points = np.vstack([f.points for f in faces]) if faces else np.zeros((0, 3))
        self.normals = np.vstack([f.normals for f in faces]) if faces else np.zeros((0, 3))
        self.best = np.full(len(self.points), np.inf)

    @classmethod
    def for_plan(cls, doc: dict, scenario, faces=None, cameras=()) -> "Painter | None":
        """For plan.json's inspection (None where it has no target): its faces sampled as the judgement samples them
        (or ``faces``, the judgement's own), the obstacles near the structures, the planned photos and ``cameras``
        (ENU positions) as the occluders (a ray from a camera to a surface point stays inside their box)."""
        from mstlbo.inspection.camera import camera_from
        from mstlbo.inspection.surface import occluders, sample_step, target_faces

        insp = doc.get("inspection")
        if not isinstance(insp, dict) or not insp.get("targets"):
            return None
        camera = camera_from(insp["camera"], "plan.json", "inspection.camera")
        fp = insp["footprint_m"]
        z_top = float(scenario.z_max) + 0.5 * float(fp["height"])  # as mission.analysis.inspection.judge
        if faces is None:
            faces = target_faces(insp, z_top, sample_step(insp, z_top, min(fp["width"], fp["height"])))
        pts = [f.points[:, :2] for f in faces]
        pts += [np.array([q["enu"][:2] for q in insp.get("photos") or []], float).reshape(-1, 2),
                np.asarray(list(cameras), float).reshape(-1, 3)[:, :2]]
        xy = np.vstack(pts)
        region = (xy.min(axis=0) - REGION_PAD_M, xy.max(axis=0) + REGION_PAD_M) if len(xy) else None
        return cls(camera, occluders(scenario, insp, z_top, region), faces, float(insp["gsd_cm_px"]),
                   FAR_STANDOFFS * float(insp["standoff_m"]))

    def add(self, position, yaw: float, pitch: float, roll: float = 0.0, paint: bool = True) -> dict:
        """One photo: its footprint (surface.footprint_outline: corners, outline), and where ``paint`` what it sees
        taken into the coverage (surface.photo_view)."""
        from mstlbo.inspection.surface import footprint_outline

        c = np.asarray(position, float)
        drawn = footprint_outline(self.camera, self.occ, c, yaw, pitch, roll, far=self.far_m)
        if paint:
            self.paint(c, yaw, pitch, roll)
        return {"position": c, "yaw": yaw, "pitch": pitch, "roll": roll, **drawn}

    def paint(self, position, yaw: float, pitch: float, roll: float = 0.0) -> None:
        from mstlbo.inspection.surface import photo_view

        view = photo_view(self.camera, self.occ, self.points, self.normals, np.asarray(position, float), yaw, pitch, roll)
        np.minimum(self.best, view.gsd, out=self.best)

    def classes(self, best=None) -> np.ndarray:
        return classes_of(self.best if best is None else best, self.asked_gsd)


def classes_of(best, asked_gsd: float) -> np.ndarray:
    """Per sample point: COVERED (surface.covered at the asked GSD), COARSE (seen, coarser), UNSEEN."""
    from mstlbo.inspection.surface import covered

    best = np.asarray(best, float)
    return np.where(np.isfinite(best), np.where(covered(best, asked_gsd), COVERED, COARSE), UNSEEN).astype(np.uint16)


# ---------------------------------------------------------------- into a recording stream

def log_surface(rec, faces, planned=()) -> None:
    """The coverage's points (static), each as wide as its grid cell so that the faces show as painted surfaces, not
    dots, with their classes' colours and names; the planned photos (static)."""
    import rerun as rr

    rec.log(COVERAGE, rr.AnnotationContext([rr.AnnotationInfo(id=k, label=name, color=rgb) for k, name, rgb in CLASSES]),
            static=True)
    radii = np.concatenate([np.full(len(f.points), _half_cell(f)) for f in faces]).astype(np.float32)
    # drawn their radius out from the surface: a structure that is also an obstacle (a mast) is a solid cylinder
    # there, which hid half of each point
    points = np.vstack([f.points for f in faces]) + np.vstack([f.normals for f in faces]) * radii[:, None]
    rec.log(COVERAGE, rr.Points3D(points, radii=radii), static=True)
    if len(planned):
        rec.log(PLANNED, rr.Points3D(np.array([q["enu"] for q in planned], float), colors=[PLANNED_RGB], radii=[0.12],
                                     labels=[f"{k}: {q['target']} {q['face']}" for k, q in enumerate(planned)], show_labels=False),
                static=True)


def _half_cell(f) -> float:
    """Half the longer side of a face's grid cell (rows up a wall or round a pole are farther apart than its columns)."""
    rows = max(1, int(f.shape[0]))
    up = (float(f.v.max()) - float(f.v.min())) / (rows - 1) if rows > 1 and len(f.v) else math.sqrt(f.cell_m2)
    up = up if up > 1e-9 else math.sqrt(f.cell_m2)
    return 0.5 * max(up, f.cell_m2 / up)


def log_coverage(rec, t: float, classes) -> None:
    """The coverage's classes from flight_time ``t`` on."""
    import rerun as rr

    rec.set_time(TIMELINE, duration=float(t))
    rec.log(COVERAGE, rr.Points3D.from_fields(class_ids=np.asarray(classes, np.uint16)))


def log_photo(rec, k: int, t: float, drawn: dict, label: str, reach_m: float | None = None) -> None:
    """Photo ``k``'s frustum (its camera to the footprint's corners) and footprint outline, from flight_time ``t`` until
    the next photo's (photo ``k - 1``'s cleared here: sixty photos' frustums round a mast were a cage that hid the
    painted coverage; each shows at its time, what they saw stays painted); a border ray that meets a surface farther than ``reach_m`` (past the structure, the ground 100 m off) drawn that
    long, so that a photo is a frustum round what it shows, not a star of lines across the map."""
    import rerun as rr

    c = np.asarray(drawn["position"], float)

    def near(q):
        q = np.asarray(q, float)
        d = np.linalg.norm(q - c, axis=-1, keepdims=True)
        return q if reach_m is None else np.where(d > reach_m, c + (q - c) * (reach_m / np.maximum(d, 1e-9)), q)

    outline = near(drawn["outline"])
    lines = [np.array([c, q]) for q in near(drawn["corners"])] + [np.vstack([outline, outline[:1]])]
    rec.set_time(TIMELINE, duration=float(t))
    if k:
        rec.log(f"{PHOTOS}/{k - 1}", rr.Clear(recursive=False))
    # lines a pixel and a half wide at any distance; the label on hover only (dozens of photos' labels pile up)
    rec.log(f"{PHOTOS}/{k}", rr.LineStrips3D(lines, colors=[PHOTO_RGB], radii=[rr.Radius.ui_points(1.5)], labels=[label],
                                             show_labels=False))


# ---------------------------------------------------------------- after the flight

def inspection_rerun(rec, a) -> None:
    """recording.rrd's inspection (recording's hook; an analysis without a judged inspection gets nothing): the
    coverage all unseen at flight_time 0 and painted again at each photo's time with the photos so far (each
    photo's pose as the judgement took it, through the same surface.photo_view), the judgement's own coverage at
    the last photo; each photo's frustum and footprint from its time (the log's clock shifted onto the run's); the
    planned photos."""
    j = getattr(a, "inspection", None)
    if j is None or not j.faces:
        return
    log_surface(rec, j.faces, j.planned)
    rows = j.report["photos"]["list"]
    painter = Painter.for_plan(a.plan_doc, a.scenario, faces=j.faces, cameras=[d["position"] for d in j.photos])
    log_coverage(rec, 0.0, painter.classes())
    for k, d in enumerate(j.photos):
        t = float(rows[k]["t_s"] + j.time_shift_s)
        log_photo(rec, k, t, d, f"photo {k}" + (f" (planned {d['planned']})" if d["planned"] is not None else " (extra)"),
                  painter.far_m)
        painter.paint(d["position"], d["yaw"], d["pitch"], d["roll"])
        # the last photo's: the judgement's own coverage (the same points and views: what report.json says)
        log_coverage(rec, t, painter.classes() if k < len(j.photos) - 1 else classes_of(j.best_gsd, j.asked_gsd))


# ---------------------------------------------------------------- during the flight

class LivePhotos:
    """The photos the vehicle reports while it flies (CAMERA_FEEDBACK, as ArduPilot sends one for each photo it
    takes: 3.5.4 to 4.7.0-dev alike, at the shutter without a feedback pin), each matched to the plan's photo it
    is (the next one in the plan's order within MATCH_RADIUS_M and MATCH_YAW_DEG, else the nearest within the
    radius not yet taken) for the camera's pitch: CAMERA_FEEDBACK carries the vehicle's attitude, not the mount's,
    so the pitch is the one the mission commanded for that photo (the plan's gimbal pitch; the judgement after the
    flight takes the log's MNT or the tilt servo's output). The yaw is the vehicle's (the servo gimbal has no pan)."""

    def __init__(self, doc: dict, scenario):
        self.scenario = scenario
        self.painter = Painter.for_plan(doc, scenario)
        self.planned = list((doc.get("inspection") or {}).get("photos") or [])
        self._taken: set[int] = set()
        self._next = 0  # the plan's order: the first planned photo after the last one matched
        self._seen: set = set()
        self.count = 0
        self.extra = 0

    def photo(self, m: dict) -> dict | None:
        """A CAMERA_FEEDBACK's photo: {k, enu, yaw, pitch, planned, label}; None for one already had (the same
        image again) or not a photo (video, flags 1)."""
        if int(m.get("flags", 0)) == 1:
            return None
        key = (int(m.get("time_usec", 0)), int(m.get("img_idx", 0)), int(m.get("completed_captures", 0)))
        if key in self._seen:
            return None
        self._seen.add(key)
        lat, lon, up = m["lat"] / 1e7, m["lng"] / 1e7, float(m["alt_rel"])
        e, n, _ = self.scenario.frame.to_enu(lat, lon, up)
        enu = np.array([float(e), float(n), up])
        yaw = float(m["yaw"]) % 360.0
        i = self._match(enu, yaw)
        if i is None:
            self.extra += 1
            pitch, label = 0.0, f"photo {self.count} (extra: no planned photo within {MATCH_RADIUS_M:g} m; pitch taken as level)"
        else:
            self._taken.add(i)
            self._next = i + 1
            q = self.planned[i]
            pitch, label = float(q["gimbal_pitch_deg"]), f"photo {self.count} (planned {i}: {q['target']} {q['face']})"
        out = {"k": self.count, "enu": enu, "yaw": yaw, "pitch": pitch, "planned": i, "label": label}
        self.count += 1
        return out

    def _match(self, enu: np.ndarray, yaw: float) -> int | None:
        if not self.planned:
            return None
        near = [i for i, q in enumerate(self.planned)
                if i not in self._taken and np.linalg.norm(np.asarray(q["enu"], float) - enu) <= MATCH_RADIUS_M]
        for i in near:  # a waypoint's photos share its position: their headings tell them apart
            if i >= self._next and _yaw_off(self.planned[i]["gimbal_yaw_deg"], yaw) <= MATCH_YAW_DEG:
                return i
        if not near:
            return None
        return min(near, key=lambda i: float(np.linalg.norm(np.asarray(self.planned[i]["enu"], float) - enu)))


def _yaw_off(a: float, b: float) -> float:
    return abs((float(a) - float(b) + 180.0) % 360.0 - 180.0)
