"""Scenario files: the working area, the altitude band, start, goal, pole and polygon obstacles.

The JSON form is a contract other tools read and write (see docs/planning.md, "Scenario files"). Loading
validates every field and raises :class:`ScenarioError` with one line naming the file and the field.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import ScenarioError
from .frame import LocalFrame

BUILTIN = "nha-trang"
DEFAULT_WAYPOINTS = 10
# The most interior waypoints a scenario file (and so a plan.json, which carries the count --waypoints auto
# chose) may have: auto follows the corners of a town's best known path, which may need more than the
# 1-100 of --waypoints N (119 for a corner-to-corner flight across 9,644 obstacles, docs/benchmarks.md).
MAX_WAYPOINTS = 250
# A start or goal this close to a safe range's edge lies on it, not inside (m): converting lat/lon to
# the local frame and back moves a point by ~1e-10 m, and the safe range is open (its edge may be flown).
EDGE_TOLERANCE = 1.0e-6
# A goal closer than this to the start (m, in 3D) is the start: there is nothing to plan.
SAME_POINT = 1.0e-2


@dataclass(frozen=True)
class Obstacle:
    """A vertical cylinder (a pole, a tree trunk with its crown) standing on the ground."""

    lat: float
    lon: float
    east: float
    north: float
    radius: float
    height: float  # metres above the start's ground; math.inf = taller than the working box


@dataclass(frozen=True)
class Prism:
    """A building, wall or tree line: a footprint polygon standing on the ground, up to ``height``.

    Its safe range is the footprint grown by the scenario's safety margin (a disc swept round it).
    """

    name: str
    outline: tuple[tuple[float, float], ...]  # (lat, lon) vertices, counter-clockwise, not closed
    xy: tuple[tuple[float, float], ...]  # the same vertices in the scenario's ENU metres
    height: float  # metres above the start's ground; math.inf = taller than the working box

    @cached_property
    def shape(self):
        """The footprint as a shapely Polygon in ENU metres."""
        import shapely

        return shapely.Polygon(self.xy)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    source: str
    frame: LocalFrame
    corner_a: tuple[float, float, float]
    corner_b: tuple[float, float, float]
    start_geo: tuple[float, float, float]
    goal_geo: tuple[float, float, float]
    start: np.ndarray  # ENU metres, shape (3,)
    goal: np.ndarray
    lower: np.ndarray  # ENU box, shape (3,): east, north, up (up = z_min)
    upper: np.ndarray  # (up = z_max)
    z_min: float
    z_max: float
    obstacles: tuple[Obstacle, ...]
    safety_margin: float
    n_waypoints: int
    polygons: tuple[Prism, ...] = ()
    # "waypoints": "auto" in the file: plan with one waypoint per turn of the way round the obstacles
    # (the planning door resolves it, mstlbo.planning.plan.resolve_waypoints; until then n_waypoints is DEFAULT_WAYPOINTS).
    auto_waypoints: bool = False

    @property
    def n_obstacles(self) -> int:
        """Poles and polygons together: the K of the paper's J2."""
        return len(self.obstacles) + len(self.polygons)

    @property
    def centers(self) -> np.ndarray:
        """(K, 2) obstacle axes, east and north metres."""
        return np.array([[o.east, o.north] for o in self.obstacles], float).reshape(-1, 2)

    @property
    def radii(self) -> np.ndarray:
        return np.array([o.radius for o in self.obstacles], float)

    @property
    def safe_radii(self) -> np.ndarray:
        """The paper's safe range r^S: radius plus the safety margin."""
        return self.radii + self.safety_margin

    @property
    def heights(self) -> np.ndarray:
        return np.array([o.height for o in self.obstacles], float)

    def to_dict(self) -> dict:
        """The scenario in its JSON file form (round-trips through :func:`scenario_from_dict`)."""
        a, b = self.corner_a, self.corner_b
        obstacles = []
        for o in self.obstacles:
            item = {"lat": o.lat, "lon": o.lon, "radius": o.radius}
            if math.isfinite(o.height):
                item["height"] = o.height
            obstacles.append(item)
        polygons = []
        for q in self.polygons:
            item = {"name": q.name, "outline": [{"lat": la, "lon": lo} for la, lo in q.outline]}
            if math.isfinite(q.height):
                item["height"] = q.height
            polygons.append(item)
        return {
            "name": self.name,
            "description": self.description,
            "area": {"corner_a": dict(zip(("lat", "lon", "alt"), a)), "corner_b": dict(zip(("lat", "lon", "alt"), b))},
            "altitude": {"min": self.z_min, "max": self.z_max},
            "start": dict(zip(("lat", "lon", "alt"), self.start_geo)),
            "goal": dict(zip(("lat", "lon", "alt"), self.goal_geo)),
            "obstacles": obstacles,
            **({"polygons": polygons} if polygons else {}),
            "safety_margin": self.safety_margin,
            "waypoints": "auto" if self.auto_waypoints else self.n_waypoints,
        }


def builtin_path() -> Path:
    return Path(str(resources.files("mstlbo") / "data" / f"{BUILTIN}.json"))


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Read and validate a scenario file; ``None`` gives the built-in scenario (the paper's area)."""
    path = builtin_path() if path is None else Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(source, "file", exc.strerror or str(exc)) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ScenarioError(source, "json", f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    return scenario_from_dict(data, source, base_dir=path.parent)


# ---------------------------------------------------------------- validation helpers

def _get(obj: dict, key: str, where: str, source: str, kind=float, required=True, default=None):
    if not isinstance(obj, dict):
        raise ScenarioError(source, where.rsplit(".", 1)[0] or where, "must be a JSON object")
    if key not in obj:
        if required:
            raise ScenarioError(source, where, "missing")
        return default
    value = obj[key]
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ScenarioError(source, where, f"must be a finite number, got {json.dumps(value)}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(source, where, f"must be an integer, got {json.dumps(value)}")
        return value
    if kind is str:
        if not isinstance(value, str) or not value.strip():
            raise ScenarioError(source, where, f"must be a non-empty string, got {json.dumps(value)}")
        return value
    if kind is dict:
        if not isinstance(value, dict):
            raise ScenarioError(source, where, "must be a JSON object")
        return value
    if kind is list:
        if not isinstance(value, list):
            raise ScenarioError(source, where, "must be a JSON list")
        return value
    raise TypeError(kind)


def _point(obj: dict, key: str, source: str, alt_required=True) -> tuple[float, float, float]:
    p = _get(obj, key, key, source, dict)
    lat = _get(p, "lat", f"{key}.lat", source)
    lon = _get(p, "lon", f"{key}.lon", source)
    if not -90 <= lat <= 90:
        raise ScenarioError(source, f"{key}.lat", f"must be within [-90, 90], got {lat}")
    if not -180 <= lon <= 180:
        raise ScenarioError(source, f"{key}.lon", f"must be within [-180, 180], got {lon}")
    alt = _get(p, "alt", f"{key}.alt", source, required=alt_required, default=0.0)
    return lat, lon, alt


def scenario_from_dict(data, source: str = "<scenario>", base_dir: str | Path | None = None) -> Scenario:
    """Validate a scenario's JSON object. ``base_dir`` resolves relative ``obstacle_files`` (the
    scenario file's folder; the working directory when None)."""
    if not isinstance(data, dict):
        raise ScenarioError(source, "json", "the top level must be a JSON object")
    name = _get(data, "name", "name", source, str)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError(source, "description", "must be a string")
    area = _get(data, "area", "area", source, dict)
    a = _point(area, "corner_a", source)
    b = _point(area, "corner_b", source)
    a = tuple(a)
    b = tuple(b)
    # Re-tag corner errors with their full path.
    start = _point(data, "start", source)
    goal = _point(data, "goal", source)

    altitude = data.get("altitude")
    if altitude is None:
        z_min, z_max = min(a[2], b[2]), max(a[2], b[2])
    else:
        if not isinstance(altitude, dict):
            raise ScenarioError(source, "altitude", "must be a JSON object")
        z_min = _get(altitude, "min", "altitude.min", source)
        z_max = _get(altitude, "max", "altitude.max", source)
    if z_min <= 0:
        raise ScenarioError(source, "altitude.min", f"must be > 0 (above the ground), got {z_min}")
    if z_min >= z_max:
        raise ScenarioError(source, "altitude", f"min ({z_min}) must be below max ({z_max})")

    margin = _get(data, "safety_margin", "safety_margin", source, required=False, default=1.0)
    if margin < 0:
        raise ScenarioError(source, "safety_margin", f"must be >= 0, got {margin}")
    auto = data.get("waypoints") == "auto"
    n_wp = DEFAULT_WAYPOINTS if auto else _get(data, "waypoints", "waypoints", source, int, required=False, default=DEFAULT_WAYPOINTS)
    if not 1 <= n_wp <= MAX_WAYPOINTS:
        raise ScenarioError(source, "waypoints", f"must be between 1 and {MAX_WAYPOINTS}, got {n_wp}")

    if a[0] == b[0] or a[1] == b[1]:
        raise ScenarioError(source, "area", "the corners must differ in both lat and lon")

    frame = LocalFrame(start[0], start[1], 0.0)
    # The box in ENU: the four corners' inner rectangle, so that a point inside it is inside the
    # geodetic rectangle too (the two differ by millimetres over a few hundred metres).
    lats = [a[0], a[0], b[0], b[0]]
    lons = [a[1], b[1], a[1], b[1]]
    ce, cn, _ = frame.to_enu(lats, lons, np.zeros(4))
    ce_sorted, cn_sorted = np.sort(ce), np.sort(cn)
    lower = np.array([ce_sorted[1], cn_sorted[1], z_min])
    upper = np.array([ce_sorted[2], cn_sorted[2], z_max])

    raw_obstacles = list(_get(data, "obstacles", "obstacles", source, list, required=False, default=[]))
    raw_polygons = list(_get(data, "polygons", "polygons", source, list, required=False, default=[]))
    obstacles = [_pole(item, f"obstacles[{i}]", source) for i, item in enumerate(raw_obstacles)]
    polygons = _prisms([(item, f"polygons[{i}]", source) for i, item in enumerate(raw_polygons)], frame)
    # Where each came from, for refusals: (file, feature) for imported ones, None for inline ones.
    pole_origin: list = [None] * len(obstacles)
    prism_origin: list = [None] * len(polygons)
    # Obstacles from files (GeoJSON, KML, OSM XML): validated like inline ones, named by file and feature.
    for i, entry in enumerate(_get(data, "obstacle_files", "obstacle_files", source, list, required=False, default=[])):
        from .importers import import_entry

        for kind, item, where, file in import_entry(entry, f"obstacle_files[{i}]", source, base_dir):
            if kind == "pole":
                obstacles.append(_pole(item, where, file))
                pole_origin.append((file, where))
            else:
                polygons.extend(_prisms([(item, where, file)], frame))
                prism_origin.append((file, where))
    obstacles = _placed(obstacles, frame)
    s = np.array(frame.to_enu(*start), float)
    g = np.array(frame.to_enu(*goal), float)
    if np.linalg.norm(g - s) < SAME_POINT:
        raise ScenarioError(source, "goal", f"is the start ({np.linalg.norm(g - s):.3f} m from it): there is no path to plan; "
                            "move the goal")
    for key, p, ll in (("start", s, start), ("goal", g, goal)):
        if not (min(a[0], b[0]) <= ll[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= ll[1] <= max(a[1], b[1])):
            raise ScenarioError(source, key, "lies outside the area")
        # On the area's edge: the ENU box is the corners' inner rectangle, up to a few mm (W x H x tan(lat) / R)
        # inside the geodetic one, so a point on the edge is moved those millimetres into it.
        p[:2] = np.clip(p[:2], lower[:2], upper[:2])
        if not z_min <= p[2] <= z_max:
            raise ScenarioError(source, f"{key}.alt", f"{p[2]:.2f} m is outside the altitude band [{z_min}, {z_max}]")
    _check_margin(source, margin, s, g, obstacles, polygons, pole_origin, prism_origin)

    return Scenario(
        name=name, description=description, source=source, frame=frame, corner_a=a, corner_b=b,
        start_geo=start, goal_geo=goal, start=s, goal=g, lower=lower, upper=upper, z_min=z_min, z_max=z_max,
        obstacles=tuple(obstacles), safety_margin=margin, n_waypoints=n_wp, polygons=tuple(polygons), auto_waypoints=auto,
    )


def with_safety_margin(scenario: Scenario, margin: float) -> Scenario:
    """The scenario with another safety margin, refused as scenario_from_dict would refuse its file
    with that margin (the same ScenarioError); everything else is the very same (its obstacles
    included: rebuilding them from the file's form gave the same values, at 0.1 s a map)."""
    if margin < 0:
        raise ScenarioError(scenario.source, "safety_margin", f"must be >= 0, got {margin}")
    _check_margin(scenario.source, margin, scenario.start, scenario.goal, scenario.obstacles, scenario.polygons)
    return replace(scenario, safety_margin=margin)


def _check_margin(source: str, margin: float, s, g, obstacles, polygons, pole_origin=None, prism_origin=None) -> None:
    """What the safety margin must allow: polygons need one, and neither start (s) nor goal (g, ENU)
    may lie inside a safe range. ``pole_origin``/``prism_origin``: per obstacle, (file, feature) for
    imported ones, None for inline ones (the refusal names the file)."""
    if polygons and margin <= 0:
        raise ScenarioError(source, "safety_margin", "must be > 0 with polygon obstacles (the safe range rounds their corners)")
    pole_origin = pole_origin or [None] * len(obstacles)
    prism_origin = prism_origin or [None] * len(polygons)
    for key, p in (("start", s), ("goal", g)):
        for i, o in enumerate(obstacles):
            # Whatever the obstacle's height: the take-off climbs and the landing descends vertically here.
            d = math.hypot(p[0] - o.east, p[1] - o.north)
            r = o.radius + margin
            if d < r - EDGE_TOLERANCE and pole_origin[i] is not None:
                raise ScenarioError(*pole_origin[i], f"its safe range covers the {key} ({_metres(d, r)} m from its "
                                    f"axis, safe range {_metres(r, d)} m)")
            if d < r - EDGE_TOLERANCE:
                raise ScenarioError(
                    source, key, f"lies inside the safe range of obstacles[{i}] ({_metres(d, r)} m from its axis, safe range {_metres(r, d)} m)"
                )
        for i, (q, d) in enumerate(zip(polygons, _footprint_distances(polygons, p))):
            if d < margin - EDGE_TOLERANCE and prism_origin[i] is not None:
                raise ScenarioError(*prism_origin[i], f"its safe range covers the {key} ({_metres(d, margin)} m from its "
                                    f"footprint, safety margin {margin:g} m)")
            if d < margin - EDGE_TOLERANCE:
                raise ScenarioError(
                    source, key, f"lies inside the safe range of polygon {q.name!r} ({_metres(d, margin)} m from its footprint, safety margin {margin:g} m)"
                )


def _metres(x: float, other: float) -> str:
    """``x`` with the digits that tell it from ``other`` (2.99999 m inside a 3 m safe range, not "3.00")."""
    for digits in (2, 4, 6):
        if f"{x:.{digits}f}" != f"{other:.{digits}f}":
            break
    return f"{x:.{digits}f}"


def _placed(obstacles: list[Obstacle], frame: LocalFrame) -> list[Obstacle]:
    """The obstacles with their axes in the frame's metres, converted in one call (one per obstacle was
    most of a map's loading; PROJ converts each point alone, so the values are the same)."""
    if not obstacles:
        return obstacles
    e, n, _ = frame.to_enu(np.array([o.lat for o in obstacles]), np.array([o.lon for o in obstacles]), np.zeros(len(obstacles)))
    return [replace(o, east=float(x), north=float(y)) for o, x, y in zip(obstacles, np.atleast_1d(e).tolist(), np.atleast_1d(n).tolist())]


def _pole(item, where: str, source: str) -> Obstacle:
    if not isinstance(item, dict):
        raise ScenarioError(source, where, "must be a JSON object")
    lat = _get(item, "lat", f"{where}.lat", source)
    lon = _get(item, "lon", f"{where}.lon", source)
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise ScenarioError(source, f"{where}.lat", f"({lat}, {lon}) is not a latitude and longitude")
    radius = _get(item, "radius", f"{where}.radius", source)
    if radius <= 0:
        raise ScenarioError(source, f"{where}.radius", f"must be > 0, got {radius}")
    height = _get(item, "height", f"{where}.height", source, required=False, default=math.inf)
    if height <= 0:
        raise ScenarioError(source, f"{where}.height", f"must be > 0, got {height}")
    return Obstacle(lat, lon, math.nan, math.nan, radius, height)  # east, north: _placed, all at once


def _prism_fields(item, where: str, source: str):
    """A polygon obstacle's fields as read: (name, lat, lon, height or the ScenarioError its height gives); raises
    ScenarioError for the fields before its geometry (name, outline, vertices)."""
    if not isinstance(item, dict):
        raise ScenarioError(source, where, "must be a JSON object")
    name = item.get("name", where)
    if not isinstance(name, str) or not name.strip():
        raise ScenarioError(source, f"{where}.name", "must be a non-empty string")
    outline = _get(item, "outline", f"{where}.outline", source, list)
    pts = []
    for j, v in enumerate(outline):
        at = f"{where}.outline[{j}]"
        if not isinstance(v, dict):
            raise ScenarioError(source, at, "must be an object with lat and lon")
        la, lo = _get(v, "lat", f"{at}.lat", source), _get(v, "lon", f"{at}.lon", source)
        if not (-90 <= la <= 90 and -180 <= lo <= 180):
            raise ScenarioError(source, at, f"({la}, {lo}) is not a latitude and longitude")
        pts.append((la, lo))
    while len(pts) > 1 and pts[0] == pts[-1]:
        pts.pop()  # the closing vertex (GeoJSON and KML rings repeat the first one)
    dedup = [p for k, p in enumerate(pts) if k == 0 or p != pts[k - 1]]
    if len(dedup) < 3:
        raise ScenarioError(source, f"{where}.outline", f"needs at least 3 distinct vertices, got {len(dedup)}")
    try:
        height = _get(item, "height", f"{where}.height", source, required=False, default=math.inf)
        if height <= 0:
            raise ScenarioError(source, f"{where}.height", f"must be > 0, got {height}")
    except ScenarioError as exc:  # said after the outline's own faults, as one by one
        height = exc
    return name, np.array([p[0] for p in dedup]), np.array([p[1] for p in dedup]), height


def _prisms(items: list, frame: LocalFrame) -> list[Prism]:
    """Polygon obstacles, ``items`` of (item, where, source) each {name?, outline: [{lat, lon}, ...], height?}: every
    outline must be a simple polygon (no self-intersection) of non-zero area; a closing repeat of the first vertex is
    allowed. Stored counter-clockwise. Their vertices converted in one call and their footprints tested all at once
    (one by one, a town's 2,700 were most of its loading; PROJ converts each point alone, so the values are the same);
    the first fault in the items' order is the one said, as one by one."""
    import shapely

    fields, fault = [], None
    for item, where, source in items:
        try:
            fields.append(_prism_fields(item, where, source))
        except ScenarioError as exc:
            fault = exc  # the items after it are never read: this is said, unless one before it has a fault of its own
            break
    out = []
    if fields:
        sizes = np.array([len(f[1]) for f in fields])
        e, n, _ = frame.to_enu(np.concatenate([f[1] for f in fields]), np.concatenate([f[2] for f in fields]),
                               np.zeros(int(sizes.sum())))
        xy = np.column_stack([e, n])
        polys = shapely.polygons(shapely.linearrings(xy, indices=np.repeat(np.arange(len(fields)), sizes)))
        valid, area = shapely.is_valid(polys), shapely.area(polys)
        ccw = shapely.is_ccw(shapely.get_exterior_ring(polys))
        bounds = np.concatenate([[0], np.cumsum(sizes)])
        for k, ((name, lat, lon, height), (item, where, source)) in enumerate(zip(fields, items)):
            if not valid[k]:
                raise ScenarioError(source, f"{where}.outline", f"is not a simple polygon ({shapely.is_valid_reason(polys[k])})")
            if area[k] < 1e-4:
                raise ScenarioError(source, f"{where}.outline", f"encloses no area ({area[k]:.2g} m^2)")
            if isinstance(height, ScenarioError):
                raise height
            ek, nk = e[bounds[k]:bounds[k + 1]], n[bounds[k]:bounds[k + 1]]
            if not ccw[k]:
                lat, lon, ek, nk = lat[::-1], lon[::-1], ek[::-1], nk[::-1]
            out.append(Prism(name, tuple(zip(lat.tolist(), lon.tolist())), tuple(zip(ek.tolist(), nk.tolist())), height))
    if fault is not None:
        raise fault
    return out


def _footprint_distances(polygons, p) -> list[float]:
    """Each prism's horizontal distance from point p (ENU) to its footprint (0 inside), in one call of shapely's."""
    import shapely

    if not polygons:
        return []
    shapes = np.array([q.shape for q in polygons], dtype=object)
    return shapely.distance(shapes, shapely.Point(float(p[0]), float(p[1]))).tolist()
