"""The structures to inspect, and how: a scenario's ``inspect`` section, or an obstacle file's features.

A target is a footprint with a height: one of the scenario's polygons (a building, a wall: ``{"polygon": NAME}``),
one of its poles (a mast, a tree: ``{"obstacle": INDEX}``), or every feature of a GeoJSON, KML or OSM file as the
obstacle importers read it (``{"file": PATH}``, or ``plan-and-fly --inspect FILE``). A structure from a file is
an obstacle too: it joins the scenario's obstacles (unless the scenario has it already), so that every path keeps
its safety margin from it. The section (docs/inspection.md)::

    "inspect": {"targets": [{"polygon": "hall", "roof": true}, {"obstacle": 3}, {"file": "mast.geojson"}],
                "camera": "gopro-hero4", "gsd_cm": 1.0, "overlap": {"front": 70, "side": 60}, "roof": false}

``camera``: a preset, "SW,SH,F,IW,IH" or an object (mstlbo.inspection.camera.camera_from); ``gsd_cm`` or
``standoff_m``, one of the two; overlaps in percent. Every refusal is one ScenarioError naming the file and field.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..world.errors import ScenarioError
from ..world.importers import import_file
from ..world.scenario import Scenario, scenario_from_dict
from .camera import Spacing, camera_from, spacing

DEFAULT_CAMERA = "gopro-hero4"
DEFAULT_GSD_CM = 1.0
DEFAULT_OVERLAP = (70.0, 60.0)  # front, side (percent): QGroundControl's CameraCalc defaults
# Two footprints whose vertices are this close (m) are the same structure (a file read twice).
SAME_VERTEX = 1.0e-6


@dataclass(frozen=True)
class Target:
    """A structure to inspect: a prism (``xy``, counter-clockwise ENU vertices) or a pole (``center``, ``radius``),
    standing from the ground up to ``height`` (inf: taller than the box). ``obstacle``: ("polygon", i) or
    ("pole", i), the scenario's obstacle it is (the structure's own safety margin). ``roof``: photograph its roof."""

    name: str
    kind: str  # "prism" | "pole"
    height: float
    obstacle: tuple[str, int]
    roof: bool = False
    xy: tuple[tuple[float, float], ...] = ()
    center: tuple[float, float] = (math.nan, math.nan)
    radius: float = 0.0
    # Where the target was named ("inspect.targets[0]", "FILE: features[1] ('mast')"): what a refusal of it names.
    where: str = field(default="", compare=False)

    def to_dict(self) -> dict:
        out = {"name": self.name, "kind": self.kind, "height_m": self.height if math.isfinite(self.height) else None,
               "roof": self.roof, "obstacle": {"kind": self.obstacle[0], "index": self.obstacle[1]}}
        if self.kind == "prism":
            out["footprint_enu"] = [list(v) for v in self.xy]
        else:
            out["center_enu"] = list(self.center)
            out["radius_m"] = self.radius
        return out


@dataclass(frozen=True)
class Inspection:
    """What to inspect and with what: the targets, the camera's spacing, and the file they came from."""

    targets: tuple[Target, ...]
    spacing: Spacing
    source: str

    def to_dict(self) -> dict:
        return {**self.spacing.to_dict(), "targets": [t.to_dict() for t in self.targets]}


def scenario_section(path) -> dict | None:
    """The ``inspect`` section of a scenario file as written (None: the file has none; the file itself was
    validated by load_scenario already)."""
    if path is None:
        return None
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return data.get("inspect") if isinstance(data, dict) else None


def _number(section: dict, key: str, source: str):
    v = section.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScenarioError(source, f"inspect.{key}", f"must be a finite number, got {json.dumps(v)}")
    return float(v)


def _overlap(section: dict, source: str) -> tuple[float, float]:
    o = section.get("overlap")
    if o is None:
        return DEFAULT_OVERLAP
    if not isinstance(o, dict):
        raise ScenarioError(source, "inspect.overlap", "must be an object {front, side} in percent")
    out = []
    for key, default in zip(("front", "side"), DEFAULT_OVERLAP):
        v = o.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 <= v < 100:
            raise ScenarioError(source, f"inspect.overlap.{key}", f"must be a percentage in [0, 100), got {json.dumps(v)}")
        out.append(float(v))
    return out[0], out[1]


def inspection_for(scenario: Scenario, section: dict | None, source: str | None = None, base_dir=None,
                   files=()) -> tuple[Scenario, Inspection]:
    """The scenario with every target from a file among its obstacles, and the Inspection: ``section`` is the
    scenario's ``inspect`` object (None: none; the defaults), ``files`` more obstacle files whose every feature
    is a target (--inspect). Raises ScenarioError naming the file and field."""
    source = source or scenario.source
    section = {} if section is None else section
    if not isinstance(section, dict):
        raise ScenarioError(source, "inspect", "must be a JSON object")
    camera = camera_from(section.get("camera", DEFAULT_CAMERA), source, "inspect.camera")
    gsd, standoff = _number(section, "gsd_cm", source), _number(section, "standoff_m", source)
    if gsd is None and standoff is None:
        gsd = DEFAULT_GSD_CM
    if gsd is not None and standoff is not None:
        raise ScenarioError(source, "inspect.standoff_m", "give gsd_cm or standoff_m, not both")
    front, side = _overlap(section, source)
    up = _number(section, "gimbal_up_deg", source)
    space = spacing(camera, gsd, standoff, front / 100.0, side / 100.0, source,
                    **({} if up is None else {"up_deg": up}))
    roof_default = section.get("roof", False)
    if not isinstance(roof_default, bool):
        raise ScenarioError(source, "inspect.roof", f"must be true or false, got {json.dumps(roof_default)}")
    entries = section.get("targets", [])
    if not isinstance(entries, list):
        raise ScenarioError(source, "inspect.targets", "must be a JSON list")
    entries = [*entries, *({"file": str(f), "_cli": True} for f in files)]
    if not entries:
        raise ScenarioError(source, "inspect.targets", "names no structure to inspect (give targets, or --inspect FILE)")

    data = scenario.to_dict()
    chosen = []  # (kind, index, roof, where)
    files_named = {}  # resolved path -> where it was named
    added_poles, added_polygons = [], []
    for i, entry in enumerate(entries):
        where = "--inspect" if isinstance(entry, dict) and entry.get("_cli") else f"inspect.targets[{i}]"
        if not isinstance(entry, dict):
            raise ScenarioError(source, where, "must be an object: {polygon: NAME}, {obstacle: INDEX} or {file: PATH}")
        roof = entry.get("roof", roof_default)
        if not isinstance(roof, bool):
            raise ScenarioError(source, f"{where}.roof", f"must be true or false, got {json.dumps(roof)}")
        keys = [k for k in ("polygon", "obstacle", "file") if k in entry]
        if len(keys) != 1:
            raise ScenarioError(source, where, "must name exactly one of polygon, obstacle or file")
        if keys[0] == "polygon":
            names = [q.name for q in scenario.polygons]
            if entry["polygon"] not in names:
                raise ScenarioError(source, f"{where}.polygon", f"no polygon of the scenario is called {json.dumps(entry['polygon'])}"
                                    + (f" (it has {', '.join(map(repr, names[:5]))}{', ...' if len(names) > 5 else ''})" if names else ""))
            chosen.append(("polygon", names.index(entry["polygon"]), roof, where, None))
        elif keys[0] == "obstacle":
            k = entry["obstacle"]
            if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k < len(scenario.obstacles):
                raise ScenarioError(source, f"{where}.obstacle", f"must be the index of one of the scenario's "
                                    f"{len(scenario.obstacles)} poles, got {json.dumps(k)}")
            chosen.append(("pole", k, roof, where, None))
        else:
            path = Path(entry["file"]) if isinstance(entry["file"], str) and entry["file"].strip() else None
            if path is None:
                raise ScenarioError(source, f"{where}.file", "must be a file path")
            if not path.is_absolute() and base_dir is not None and not entry.get("_cli"):
                path = Path(base_dir) / path
            # Read twice, a file's features would be added twice (each inside itself): say which naming was first
            key = path.resolve()
            if key in files_named:
                raise ScenarioError(source, where, f"{path}: the file is already named by {files_named[key]} "
                                    "(each structure is inspected once)")
            files_named[key] = where
            for kind, item, label in import_file(path):
                found = _existing(scenario, kind, item)
                if found is None and kind == "pole":
                    added_poles.append(item)
                    found = ("pole", len(scenario.obstacles) + len(added_poles) - 1)
                elif found is None:
                    added_polygons.append(item)
                    found = ("polygon", len(scenario.polygons) + len(added_polygons) - 1)
                chosen.append((*found, roof, f"{path}: {label}", _feature_name(label)))
    if added_poles or added_polygons:
        data["obstacles"] = [*data["obstacles"], *added_poles]
        data["polygons"] = [*data.get("polygons", []), *added_polygons]
        scenario = scenario_from_dict(data, source)
    seen, targets = set(), []
    for kind, k, roof, where, name in chosen:
        if (kind, k) in seen:
            raise ScenarioError(source, where, "names a structure already named (each is inspected once)")
        seen.add((kind, k))
        target = _target(scenario, kind, k, roof, source, where)
        if kind == "pole" and name:  # a pole has no name in the scenario; its feature's, where it has one
            target = replace(target, name=name)
        targets.append(target)
    if len({t.name for t in targets}) < len(targets):
        targets = [replace(t, name=f"{t.name} ({t.obstacle[0]} {t.obstacle[1]})") for t in targets]
    return scenario, Inspection(tuple(targets), space, source)


def _feature_name(label: str) -> str | None:
    """The name in an importer's feature label ("features[1] ('mast')" -> "mast"), or None."""
    if "('" in label and label.endswith("')"):
        return label[label.index("('") + 2:-2]
    return None


def _existing(scenario: Scenario, kind: str, item: dict):
    """The scenario's own obstacle that a file's feature is (the same vertices, or the same axis and radius), or None."""
    if kind == "pole":
        for k, o in enumerate(scenario.obstacles):
            if abs(o.lat - item["lat"]) < 1e-9 and abs(o.lon - item["lon"]) < 1e-9 and abs(o.radius - item["radius"]) < 1e-9:
                return "pole", k
        return None
    e, n, _ = scenario.frame.to_enu(np.array([v["lat"] for v in item["outline"]]), np.array([v["lon"] for v in item["outline"]]),
                                    np.zeros(len(item["outline"])))
    pts = {(round(float(a) / SAME_VERTEX), round(float(b) / SAME_VERTEX)) for a, b in zip(np.atleast_1d(e), np.atleast_1d(n))}
    for k, q in enumerate(scenario.polygons):
        if {(round(a / SAME_VERTEX), round(b / SAME_VERTEX)) for a, b in q.xy} == pts:
            return "polygon", k
    return None


def _target(scenario: Scenario, kind: str, k: int, roof: bool, source: str, where: str) -> Target:
    import shapely

    if kind == "polygon":
        q = scenario.polygons[k]
        if roof and not math.isfinite(q.height):
            raise ScenarioError(source, f"{where}.roof", f"polygon {q.name!r} has no height (taller than the box): it has no roof to photograph")
        shape = q.shape
        for j, o in enumerate(scenario.obstacles):
            if shapely.Point(o.east, o.north).buffer(o.radius, 64).contains(shape):
                raise ScenarioError(source, where, f"polygon {q.name!r} lies inside obstacle {j}: there is no face to photograph")
        for j, other in enumerate(scenario.polygons):
            if j != k and other.shape.contains(shape):
                raise ScenarioError(source, where, f"polygon {q.name!r} lies inside polygon {other.name!r}: there is no face to photograph")
        _inside_the_area(scenario, shape, f"polygon {q.name!r}", source, where)
        return Target(q.name, "prism", q.height, ("polygon", k), roof, xy=tuple(q.xy), where=where)
    o = scenario.obstacles[k]
    if roof and not math.isfinite(o.height):
        raise ScenarioError(source, f"{where}.roof", f"obstacle {k} has no height (taller than the box): it has no top to photograph")
    disc = shapely.Point(o.east, o.north).buffer(o.radius, 64)
    for j, other in enumerate(scenario.polygons):
        if other.shape.contains(disc):
            raise ScenarioError(source, where, f"obstacle {k} lies inside polygon {other.name!r}: there is no face to photograph")
    for j, other in enumerate(scenario.obstacles):
        # A mast inside a wider tree's trunk disc (a file's mast placed on a tree): the tree hides every face of it.
        if j != k and math.hypot(o.east - other.east, o.north - other.north) + o.radius <= other.radius + SAME_VERTEX:
            raise ScenarioError(source, where, f"obstacle {k} lies inside obstacle {j}: there is no face to photograph")
    _inside_the_area(scenario, disc, f"obstacle {k}", source, where)
    return Target(f"obstacle {k}", "pole", o.height, ("pole", k), roof, center=(o.east, o.north), radius=o.radius,
                  where=where)


def _inside_the_area(scenario: Scenario, shape, what: str, source: str, where: str) -> None:
    """Refuse a structure whose footprint lies wholly outside the area (a file of another site, a mistyped
    coordinate): none of its faces could be photographed. One that straddles the edge is scanned where it can be,
    and the photos outside the area are dropped and said (mstlbo.inspection.scan)."""
    import shapely

    (e0, n0), (e1, n1) = scenario.lower[:2], scenario.upper[:2]
    if not shape.intersects(shapely.box(e0, n0, e1, n1)):
        c = shape.centroid
        raise ScenarioError(source, where, f"{what} lies outside the area (its centre at E {c.x:.1f}, N {c.y:.1f} m; the area "
                            f"spans E {e0:.1f} to {e1:.1f}, N {n0:.1f} to {n1:.1f} m): there is no face to photograph")

