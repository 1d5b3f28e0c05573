"""recording.rrd: the run as a rerun recording with its own layout (rerun-sdk 0.41).

Entities (ENU metres about the scenario start, up = altitude above the start's ground):

- ``/world/area``, ``/world/obstacles`` (cylinders), ``/world/obstacles/safe_range`` (wireframe cylinders),
  ``/world/planned`` (a flat lane under the planned path, the p95 cross-track limit wide either side, with
  ``/waypoints``, ``/ends`` and ``/direction``), ``/world/min_clearance``: static, logged once;
- per flight: ``flown`` (the bright line), ``truth`` (the simulator's true track, where flown.csv has
  ``true_east``/``true_north``/``true_up``), ``marker`` (one point per sample on the ``flight_time``
  timeline, vehicle seconds) and ``trail`` (the same points, shown for the last TRAIL_S seconds); under
  ``/world/vehicle`` and ``/map/vehicle`` for one run, under ``/world/vehicles/<name>`` and
  ``/map/vehicles/<name>`` for a campaign (:func:`write_campaign_recording`), where each track is coloured by
  whether it entered a safe range. (On screenshots of rerun 0.41, a view drew its lines in the order of their
  entity paths: "vehicle" sorts after "planned", so the flown line lies over the planned one on the map and
  in the plots; "flown" did not.)
- ``/map/planned``, ``/map/obstacles``, ...: the same in lat/lon for the map view (drawn without tiles offline);
- ``/plots/deviation/{xtrack,horizontal,vertical}``, ``/plots/altitude/...``, ``/plots/speed``,
  ``/plots/clearance/...`` against ``flight_time`` (one series per flight in a campaign);
- ``/planner/<name>``: best cost against evaluations on the ``fes`` timeline, for the plan's own history and
  every entry of plan.json's optional ``histories``; ``/planner/figure``: the same curves as a static image,
  which shows whatever timeline is selected;
- ``/report``: report.md as a markdown document; ``/report/figure``: report.png where the run has one.

The layout (:func:`blueprint`) is made from the data, so that on opening, without a click, every view frames
all of it: the 3D eye and the map zoom cover the route and the flights, every plot's time axis spans the
whole flight with room for its legend above the curves, the blueprint and selection panels are collapsed,
and the playback loops over the flight. docs/analysis.md says why each setting is what it is.

Time-varying data goes in with ``send_columns`` (one call per entity, linear in the samples). The file is written
to a temporary name and renamed into place, so a failure never leaves a half-written recording.
"""
from __future__ import annotations

import io
import math
import os
import re
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .logfill import from_log_mask
from .measure import Analysis, Thresholds, analyze

# Colours for the viewer's dark background (the report's colours are for white paper).
PLANNED_RGB = (242, 194, 0)  # the report's yellow
LANE_RGB = (200, 160, 30)  # the planned path under the flown: the yellow, dimmed
FLOWN_RGB = (205, 150, 255)  # the report's purple, lightened to read on dark grey
TRUTH_RGB = (120, 230, 255)  # the simulator's true position
FROM_LOG_RGB = (0, 210, 180)  # samples the link lost, filled from the vehicle's own log (teal, as in report.png)
VEHICLE_RGB = (255, 255, 255)
TRAIL_RGB = (225, 225, 225)  # the last seconds behind the vehicle, in white dots
OBSTACLE_RGB = (112, 178, 88)
SAFE_RGB = (240, 96, 72)
AREA_RGB = (150, 150, 150)
TEXT_RGB = (235, 235, 235)
CLEAR_RGB = (90, 200, 255)  # a campaign's flights that stayed out of every safe range
ENTERED_RGB = (255, 72, 56)  # ... and those that entered one
HORIZONTAL_RGB = (100, 170, 255)
VERTICAL_RGB = (255, 160, 64)
BAND_MIN_RGB = (200, 200, 200)
BAND_MAX_RGB = (255, 190, 90)
SPEED_RGB = (110, 220, 110)
TIMELINE = "flight_time"
FES_TIMELINE = "fes"
TRAIL_S = 8.0  # seconds of trail behind the vehicle
VEHICLE_PX = 8.0  # marker radius in screen points: visible at any scene size
TRAIL_PX = 3.0
FLOWN_PX = 2.0
PLANNED_PX = 4.5  # the planned line on the map, under the flown one
LANE_DROP_M = 0.2  # the lane lies this far below the planned path
LANE_MIN_HALF_M = 0.5  # the lane's half width when the p95 limit is 0
PLAYBACK_S = 45.0  # a long flight plays back in about this long
MAX_LEGEND_FLIGHTS = 4  # more flights than this: no legend on the plots (names on hover)
LIVE_HOURS_S = 4 * 3600.0  # a live stream's plots keep everything from the start up to this long
LIVE_WINDOW_S = 30.0  # a live plot shows at least the last half minute


@dataclass(frozen=True)
class Track:
    """One flight in the recording: where its entities go and its colour."""

    analysis: Analysis
    world: str  # "world/vehicle", or "world/vehicles/<name>" in a campaign
    map: str
    name: str  # series name in the plots ("" for a single run)
    colour: tuple


# ---------------------------------------------------------------- writing

def write_recording(run_dir: Path, analysis: Analysis | None = None) -> Path:
    """Write RUN_DIR/recording.rrd from the run's analysis: the one given (a flight hands over the
    analysis its report was made from), else plan.json and flown.csv analysed with report.json's
    thresholds, so that the recording's window matches the report's."""
    run_dir = Path(run_dir)
    if analysis is None:
        analysis = analyze(run_dir, _thresholds_used(run_dir))
    figure = run_dir / "report.png"
    track = Track(analysis, "world/vehicle", "map/vehicle", "", FLOWN_RGB)
    name = f"{analysis.report['scenario']} {Path(analysis.report['run_dir']).name}"
    return _atomic(run_dir / "recording.rrd", [track], name, figure if figure.is_file() else None)


def write_campaign_recording(path: Path, analyses: list[Analysis], names: list[str] | None = None) -> Path:
    """One recording of many flights of one plan (a campaign): every flown track over the plan, each
    coloured by whether it entered a safe range (ENTERED_RGB) or not (CLEAR_RGB), with one moving
    vehicle and one series per flight. `names` (default the run directories' names) label the flights."""
    if not analyses:
        raise ValueError("a campaign recording needs at least one analysed flight")
    first = analyses[0]
    for a in analyses[1:]:
        if a.planned.shape != first.planned.shape or not np.allclose(a.planned, first.planned, atol=1e-6):
            raise ValueError(f"{a.report['run_dir']}: not a flight of the same plan as {first.report['run_dir']}")
    names = names or [Path(a.report["run_dir"]).name for a in analyses]
    if len(names) != len(analyses):
        raise ValueError("one name per analysed flight")
    tracks, used = [], set()
    for a, raw in zip(analyses, names):
        key = _entity_name(raw, used)
        colour = ENTERED_RGB if a.report["entered_safe_range"] else CLEAR_RGB
        tracks.append(Track(a, f"world/vehicles/{key}", f"map/vehicles/{key}", key, colour))
    return _atomic(Path(path), tracks, f"{first.report['scenario']} campaign of {len(tracks)}", None)


def _entity_name(raw: str, used: set) -> str:
    base = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(raw)).strip("_") or "flight"
    key, i = base, 2
    while key in used:
        key, i = f"{base}_{i}", i + 1
    used.add(key)
    return key


def _atomic(path: Path, tracks: list[Track], name: str, figure: Path | None) -> Path:
    tmp = path.parent / f".{path.name}.{os.getpid()}.tmp"
    try:
        _write(tmp, tracks, name, figure)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _thresholds_used(run_dir: Path) -> Thresholds | None:
    """The thresholds report.json was made with, so the recording's window matches the report's."""
    import json

    try:
        saved = json.loads((run_dir / "report.json").read_text(encoding="utf-8"))["thresholds"]
        return Thresholds(**saved)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _write(path: Path, tracks: list[Track], name: str, figure: Path | None) -> None:
    import rerun as rr

    a = tracks[0].analysis
    rec = rr.RecordingStream("plan-and-fly", recording_id=uuid.uuid4(), send_properties=False)
    rec.save(path, default_blueprint=blueprint(tracks, report_figure=figure is not None, extra=_log_views(a)))
    rec.send_recording_name(name)
    strict = rr.strict_mode()
    rr.set_strict_mode(True)  # a logging mistake must fail here, not become a warning and a silent gap
    try:
        for track in tracks:
            log_track(rec, track)
            log_plots(rec, track)
        log_world(rec, a, campaign=len(tracks) > 1 or tracks[0].name != "")
        log_map(rec, a)
        log_band(rec, a, time_span(tracks))
        log_planner(rec, a.plan_doc)
        if not tracks[0].name:
            log_report(rec, a, figure)
        _log_entities(rec, a)
    finally:
        rr.set_strict_mode(strict)
        rec.flush()
        rec.disconnect()


def _log_views(a: Analysis) -> list:
    from .logreport import log_views

    return log_views(a)


def _log_entities(rec, a: Analysis) -> None:
    from .inspectionview import inspection_rerun
    from .logreport import log_rerun

    log_rerun(rec, a)
    inspection_rerun(rec, a)  # the photos' frustums and the coverage, for an inspection judged from a log


# ---------------------------------------------------------------- the layout

def time_span(tracks: list[Track]) -> tuple[float, float]:
    """The flight_time range of all flights (seconds)."""
    t0 = min(float(t.analysis.log.t[0]) for t in tracks)
    t1 = max(float(t.analysis.log.t[-1]) for t in tracks)
    return t0, max(t1, t0 + 1e-3)


def route_box(tracks: list[Track]) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) ENU corners around the plan and every flight, 10% and at least 5 m added on each side."""
    pts = np.vstack([tracks[0].analysis.planned] + [t.analysis.log.enu for t in tracks])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = np.maximum(0.1 * (hi - lo), 5.0)
    lo, hi = lo - pad, hi + pad
    lo[2] = 0.0
    return lo, hi


def eye(tracks: list[Track]) -> tuple[np.ndarray, np.ndarray]:
    """(eye position, look target) framing the route and the flights from the south and above."""
    lo, hi = route_box(tracks)
    target = (lo + hi) / 2
    span = hi - lo
    # Back far enough that the wider of east/north fits the view's width (about 85 degrees across), and further
    # by the height of the poles, which on a short route would otherwise fill the view from the near side.
    s = tracks[0].analysis.scenario
    poles = float(np.max([_column_height(o.height, s.z_max) for o in s.obstacles])) if s.obstacles else 0.0
    dist = 0.62 * max(span[0], 1.5 * span[1], 10.0) + 0.8 * poles
    direction = np.array([0.0, -1.0, 1.2])  # from the south, 50 degrees up
    return target + dist * direction / np.linalg.norm(direction), target


def map_zoom(tracks: list[Track], pixels: float = 520.0) -> float:
    """The web-map zoom at which the route and the flights (route_box) fit in about `pixels` screen points:
    the map view on a laptop screen is about that wide."""
    lo, hi = route_box(tracks)
    lat = math.radians(float(tracks[0].analysis.scenario.frame.lat0))
    extent = max(float(np.max(hi[:2] - lo[:2])), 20.0)  # metres
    metres_per_point_at_zoom_0 = 156543.03 * math.cos(lat)  # 256-point tiles
    return float(np.clip(math.log2(metres_per_point_at_zoom_0 * pixels / extent), 1.0, 21.0))


def _time_axis(t0: float, t1: float, live: bool = False):
    """The whole flight; live, the last (t1 - t0) seconds up to the time cursor, which follows the stream."""
    import rerun as rr
    import rerun.blueprint as rrb

    b = rr.TimeRangeBoundary
    if live:
        window = max(t1 - t0, LIVE_WINDOW_S)
        return rrb.TimeAxis(view_range=rr.TimeRange(start=b.cursor_relative(seconds=-window), end=b.cursor_relative(seconds=1.0)))
    return rrb.TimeAxis(view_range=rr.TimeRange(start=b.absolute(seconds=t0), end=b.absolute(seconds=t1)))


def _whole(timeline: str, lo, hi):
    """All the data from lo to hi (seconds on flight_time, evaluations on fes). Absolute bounds, not infinite
    ones: rerun-sdk 0.41 writes TimeRangeBoundary.infinite() inside VisibleTimeRanges as a null."""
    import rerun as rr
    import rerun.blueprint as rrb

    b = rr.TimeRangeBoundary
    if timeline == FES_TIMELINE:
        return rrb.VisibleTimeRanges(timeline=timeline, start=b.absolute(seq=int(lo)), end=b.absolute(seq=int(hi)))
    return rrb.VisibleTimeRanges(timeline=timeline, start=b.absolute(seconds=lo), end=b.absolute(seconds=hi))


def _trail_range():
    import rerun as rr
    import rerun.blueprint as rrb

    b = rr.TimeRangeBoundary
    return rrb.VisibleTimeRanges(timeline=TIMELINE, start=b.cursor_relative(seconds=-TRAIL_S), end=b.cursor_relative())


def _series_view(origin: str, name: str, t0: float, t1: float, y_range=None, live: bool = False, **kw):
    import rerun.blueprint as rrb

    return rrb.TimeSeriesView(origin=origin, name=name, axis_x=_time_axis(t0, t1, live),
                              time_ranges=_whole(TIMELINE, min(t0, 0.0) if live else t0, t1 + LIVE_HOURS_S if live else t1),
                              axis_y=None if y_range is None else rrb.ScalarAxis(range=y_range), **kw)


def headroom(values, entries: int, floor: float | None = 0.0) -> tuple[float, float]:
    """A y range for a plot of `values` whose legend of `entries` lines sits at its top left, above the curves
    (each legend line takes about a tenth of a plot's height on a laptop screen)."""
    v = np.concatenate([np.ravel(np.asarray(x, float)) for x in values])
    v = v[np.isfinite(v)]
    lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 1.0)
    if floor is not None:
        lo = min(lo, floor)
    span = max(hi - lo, 0.1)
    return (lo - 0.04 * span, lo + span / max(1.0 - 0.1 * entries - 0.05, 0.3))


def plot_ranges(tracks: list[Track]) -> dict[str, tuple[float, float]]:
    """The y range of each plot: all of every curve, the legend above them."""
    analyses = [t.analysis for t in tracks]
    a, single = analyses[0], not tracks[0].name
    s = a.scenario
    n = lambda k: k if single else legend_entries(tracks, k)  # noqa: E731
    deviation = [x.deviation for x in analyses] + ([a.vertical, a.horizontal] if single else [])
    clearance = [c for c in (sample_clearance(x) for x in analyses) if c is not None]
    return {
        "deviation": headroom(deviation, n(3), floor=0.0),
        "altitude": headroom([x.log.enu[:, 2] for x in analyses] + [[s.z_min, s.z_max]], n(4)),
        "clearance": headroom(clearance + [[s.safety_margin]], n(2)),
        "speed": headroom([_speed(x) for x in analyses], n(1)),
    }


def legend_entries(tracks: list[Track], extra: int = 0) -> int:
    """Legend lines of a campaign plot; a legend of more than a few flights is hidden (names show on hover)."""
    return 0 if len(tracks) > MAX_LEGEND_FLIGHTS else len(tracks) + min(extra, 2)


def fes_span(doc: dict) -> tuple[int, int]:
    """The evaluation counts the convergence histories cover."""
    h = np.vstack(list(planner_histories(doc).values()) or [np.zeros((1, 2))])
    return int(h[:, 0].min()), int(h[:, 0].max())


def blueprint(tracks: list[Track], report_figure: bool = False, extra=(), live: bool = False):
    """The layout, made for this data: see the module's docstring. ``live`` (mission.analysis.live: the
    stream of a flight under way, ``tracks`` the plan alone): the same views and entity paths, the plots'
    time axes following the newest data with their y ranges left to the viewer, the vehicle's status
    (/status) where the report goes, the time panel following the stream."""
    import rerun.blueprint as rrb

    a = tracks[0].analysis
    t0, t1 = time_span(tracks)
    position, target = eye(tracks)
    world = rrb.Spatial3DView(origin="/world", name="3D (ENU m about the start)",
                              overrides={f"/{t.world}/trail": _trail_range() for t in tracks},
                              eye_controls=rrb.EyeControls3D(position=position, look_target=target, eye_up=(0, 0, 1)))
    show_legend = not tracks[0].name or len(tracks) <= MAX_LEGEND_FLIGHTS
    legend = rrb.PlotLegend(corner="LeftTop", visible=show_legend)
    y = dict.fromkeys(("deviation", "altitude", "clearance", "speed")) if live else plot_ranges(tracks)
    deviation = _series_view("/plots/deviation", "cross-track deviation (m)", t0, t1, y["deviation"], live, plot_legend=legend)
    side = [rrb.MapView(origin="/map", name="map", zoom=map_zoom(tracks), overrides={f"/{t.map}/trail": _trail_range() for t in tracks})]
    if live:
        side.append(rrb.TextLogView(origin="/status", name="vehicle status (mode, link, mission item)"))
    elif not tracks[0].name:
        side.append(rrb.TextDocumentView(origin="/report", name="report"))
    if report_figure:
        side.append(rrb.Spatial2DView(origin="/report/figure", name="report figure"))
    side.append(rrb.Vertical(
        rrb.Spatial2DView(origin="/planner/figure", name="planner convergence"),
        rrb.TimeSeriesView(origin="/planner", contents=["$origin/**", "- /planner/figure"], name="best cost against evaluations (select the timeline fes)",
                           time_ranges=_whole(FES_TIMELINE, *fes_span(a.plan_doc)), plot_legend=rrb.PlotLegend(corner="RightTop")),
        row_shares=[3, 1], name="planner"))
    plots = rrb.Tabs(
        _series_view("/plots/altitude", "altitude (m)", t0, t1, y["altitude"], live, plot_legend=legend),
        _series_view("/plots/clearance", "clearance (m)", t0, t1, y["clearance"], live, plot_legend=legend),
        _series_view("/plots/speed", "speed (m/s)", t0, t1, y["speed"], live, plot_legend=legend),
        *(_series_view(origin, name, t0, t1, plot_legend=legend) for origin, name in extra),  # a vehicle log's own plots
    )
    duration = t1 - t0
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(world, deviation, row_shares=[2, 1]),
            rrb.Vertical(rrb.Tabs(*side, active_tab=0), plots, row_shares=[3, 2]),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed", play_state="following") if live else
        rrb.TimePanel(timeline=TIMELINE, state="collapsed", play_state="playing", loop_mode="all",
                      playback_speed=float(max(1.0, round(duration / PLAYBACK_S)))),
    )


# ---------------------------------------------------------------- the 3D world

def _column_height(height: float, top: float) -> float:
    return top if not math.isfinite(height) else min(height, top)


def lane(p: np.ndarray, half_width: float, drop: float) -> tuple[np.ndarray, np.ndarray]:
    """A horizontal ribbon `half_width` either side of the polyline p (M, 3), `drop` below it:
    (vertices (2M, 3), triangles (2(M-1), 3)). Corners are mitred (at most 3x the half width out)."""
    d = np.diff(p[:, :2], axis=0)
    n = np.linalg.norm(d, axis=1)
    perp = np.zeros_like(d)
    for i in range(len(d)):  # the left normal of each leg; a vertical leg takes its neighbour's
        if n[i] > 1e-6:
            perp[i] = (-d[i, 1] / n[i], d[i, 0] / n[i])
        else:
            perp[i] = perp[i - 1] if i else (0.0, 1.0)
    side = np.vstack([perp[:1], perp[:-1] + perp[1:], perp[-1:]])
    norm = np.linalg.norm(side, axis=1)
    side = np.where(norm[:, None] > 1e-9, side / np.maximum(norm, 1e-9)[:, None], np.vstack([perp[:1], perp])[: len(p)])
    cos = np.einsum("ij,ij->i", side, np.vstack([perp, perp[-1:]]))
    off = side * (half_width / np.clip(np.abs(cos), 1 / 3, 1.0))[:, None]
    base = p - np.array([0.0, 0.0, drop])
    verts = np.empty((2 * len(p), 3))
    verts[0::2] = base + np.column_stack([off, np.zeros(len(p))])
    verts[1::2] = base - np.column_stack([off, np.zeros(len(p))])
    k = np.arange(len(p) - 1) * 2
    tris = np.vstack([np.column_stack([k, k + 1, k + 2]), np.column_stack([k + 1, k + 3, k + 2])])
    return verts, tris


def log_world(rec, a: Analysis, campaign: bool = False) -> None:
    import rerun as rr

    s, p, r = a.scenario, a.planned, a.report
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world/area", rr.Boxes3D(centers=[(s.lower + s.upper) / 2], half_sizes=[(s.upper - s.lower) / 2],
                                     colors=[AREA_RGB], fill_mode="majorwireframe", labels=["area / altitude band"],
                                     show_labels=False), static=True)
    if s.obstacles:
        h = np.array([_column_height(o.height, s.z_max) for o in s.obstacles])
        centers = np.column_stack([s.centers, h / 2])
        # Labels on hover only: a dozen poles seen in perspective pile their labels on each other.
        rec.log("world/obstacles", rr.Cylinders3D(lengths=h, radii=s.radii, centers=centers, colors=[OBSTACLE_RGB],
                                                  labels=[f"obstacle {k}" for k in range(len(h))], show_labels=False,
                                                  fill_mode="solid"), static=True)
        hs = h + s.safety_margin
        entered = [o["entered_safe_range"] for o in r["obstacles"]] if not campaign else [False] * len(h)
        rec.log("world/obstacles/safe_range", rr.Cylinders3D(
            lengths=hs, radii=s.safe_radii, centers=np.column_stack([s.centers, hs / 2]),
            colors=[ENTERED_RGB if e else SAFE_RGB for e in entered], fill_mode="majorwireframe",
            labels=[f"safe range {k} (radius {s.safe_radii[k]:g} m)" for k in range(len(h))], show_labels=False), static=True)
    if s.polygons:
        strips, labels = [], []
        for q in s.polygons:
            h = _column_height(q.height, s.z_max)
            ring = np.vstack([q.xy, q.xy[:1]])
            strips += [np.column_stack([ring, np.zeros(len(ring))]), np.column_stack([ring, np.full(len(ring), h)])]
            strips += [np.array([[v[0], v[1], 0.0], [v[0], v[1], h]]) for v in q.xy]
            labels += [q.name] + [""] * (len(q.xy) + 1)
        rec.log("world/polygons", rr.LineStrips3D(strips, colors=[OBSTACLE_RGB], radii=[0.06], labels=labels, show_labels=False), static=True)
        safe = []
        for q in s.polygons:
            h = _column_height(q.height, s.z_max) + s.safety_margin
            g = np.asarray(q.shape.buffer(s.safety_margin, quad_segs=8).exterior.coords)
            safe += [np.column_stack([g, np.zeros(len(g))]), np.column_stack([g, np.full(len(g), h)])]
        rec.log("world/polygons/safe_range", rr.LineStrips3D(safe, colors=[SAFE_RGB], radii=[0.03]), static=True)
    # The plan as a flat lane under the path, as wide as the p95 cross-track limit either side: the flown line
    # draws over it (a line drawn around the same centre hides the thinner one), and a flight that leaves the
    # lane shows as a line off it.
    verts, tris = lane(p, float(r["thresholds"]["p95_cross_track_m"]) or LANE_MIN_HALF_M, LANE_DROP_M)
    rec.log("world/planned", rr.Mesh3D(vertex_positions=verts, triangle_indices=tris, albedo_factor=LANE_RGB,
                                       face_rendering="DoubleSided"), static=True)
    rec.log("world/planned/waypoints", rr.Points3D(p, colors=[PLANNED_RGB], radii=[rr.Radius.ui_points(3.5)],
                                                   labels=[f"wp{i}" for i in range(len(p))], show_labels=False), static=True)
    rec.log("world/planned/ends", rr.Points3D([p[0], p[-1]], colors=[(80, 220, 80), (255, 90, 90)], radii=[rr.Radius.ui_points(6.0)],
                                              labels=["start", "goal"], show_labels=True), static=True)
    d = np.diff(p, axis=0)
    rec.log("world/planned/direction", rr.Arrows3D(origins=p[:-1] + 0.45 * d, vectors=0.1 * d, colors=[PLANNED_RGB],
                                                   radii=[rr.Radius.ui_points(1.5)]), static=True)
    if not campaign:
        _log_min_clearance(rec, a)


def _log_min_clearance(rec, a: Analysis) -> None:
    import rerun as rr

    r = a.report
    k = r["min_clearance_obstacle"]
    if k is None:
        return
    q = r["obstacles"][k]["closest_point"]
    colour = ENTERED_RGB if r["entered_safe_range"] else TEXT_RGB
    rec.log("world/min_clearance", rr.Points3D([q], colors=[colour], radii=[rr.Radius.ui_points(5.0)],
                                               labels=[f"min clearance {r['min_clearance']:.2f} m"], show_labels=True), static=True)


def truth_enu(a: Analysis) -> np.ndarray | None:
    """(N, 3) the simulator's true track where flown.csv has true_east/true_north/true_up, else None."""
    cols = a.log.columns
    if not all(c in cols for c in ("true_east", "true_north", "true_up")):
        return None
    x = np.column_stack([cols["true_east"], cols["true_north"], cols["true_up"]]).astype(float)
    return x if np.isfinite(x).all(axis=1).any() else None


def truth_geo(a: Analysis) -> np.ndarray | None:
    cols = a.log.columns
    if not all(c in cols for c in ("true_lat", "true_lon")):
        return None
    x = np.column_stack([cols["true_lat"], cols["true_lon"]]).astype(float)
    return x if np.isfinite(x).all(axis=1).any() else None


def _finite_strips(x: np.ndarray) -> list[np.ndarray]:
    """The runs of rows without NaN (a track with gaps as several strips)."""
    ok = np.isfinite(x).all(axis=1)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
    return [x[a:b] for a, b in zip(edges[::2], edges[1::2]) if b - a >= 2]


def log_track(rec, tr: Track) -> None:
    """One flight: its flown line, its true track (if any), and the moving vehicle with its trail, in 3D and on the map."""
    import rerun as rr

    a = tr.analysis
    t = rr.TimeColumn(TIMELINE, duration=a.log.t)
    label = tr.name or "flown"
    # "flown" is the vehicle's own estimate (flown.csv's east/north/up, lat/lon): where the analysis
    # measured the truth (issue 7), a.log's positions are the truth's, drawn as "truth" below.
    est = np.column_stack([a.log["east"], a.log["north"], a.log["up"]]) if "east" in a.log.columns else a.log.enu
    est_ll = np.column_stack([a.log["lat"], a.log["lon"]]) if "lat" in a.log.columns else a.log.geo[:, :2]
    rec.log(f"{tr.world}/flown", rr.LineStrips3D([est], colors=[tr.colour], radii=[rr.Radius.ui_points(FLOWN_PX)],
                                                  labels=[label], show_labels=False), static=True)
    rec.log(f"{tr.map}/flown", rr.GeoLineStrings(lat_lon=[est_ll], colors=[tr.colour],
                                                 radii=rr.Radius.ui_points(FLOWN_PX)), static=True)
    truth, truth_ll = truth_enu(a), truth_geo(a)
    if truth is not None:
        rec.log(f"{tr.world}/truth", rr.LineStrips3D(_finite_strips(truth), colors=[TRUTH_RGB], radii=[rr.Radius.ui_points(1.2)],
                                                      labels=["true position (simulator)"], show_labels=False), static=True)
    if truth_ll is not None:
        rec.log(f"{tr.map}/truth", rr.GeoLineStrings(lat_lon=_finite_strips(truth_ll), colors=[TRUTH_RGB],
                                                     radii=rr.Radius.ui_points(1.2)), static=True)
    filled = from_log_mask(a.log)
    if filled is not None:  # the samples the link lost, from the vehicle's own log
        rec.log(f"{tr.world}/from_log", rr.Points3D(a.log.enu[filled], colors=[FROM_LOG_RGB], radii=[rr.Radius.ui_points(2.5)],
                                                     labels=["from the vehicle's log (link gap)"], show_labels=False), static=True)
    for root, archetype, positions in ((tr.world, rr.Points3D, a.log.enu), (tr.map, rr.GeoPoints, a.log.geo[:, :2])):
        vehicle_style(rec, root, archetype)
        for leaf in ("marker", "trail"):
            rec.send_columns(f"{root}/{leaf}", indexes=[t], columns=archetype.columns(positions=positions))


def vehicle_style(rec, root: str, archetype) -> None:
    """The moving vehicle's marker and trail under ``root`` (static: the positions come on flight_time)."""
    import rerun as rr

    rec.log(f"{root}/marker", archetype.from_fields(radii=[rr.Radius.ui_points(VEHICLE_PX)], colors=[VEHICLE_RGB]), static=True)
    rec.log(f"{root}/trail", archetype.from_fields(radii=[rr.Radius.ui_points(TRAIL_PX)], colors=[TRAIL_RGB]), static=True)


# ---------------------------------------------------------------- the map

def log_map(rec, a: Analysis) -> None:
    import rerun as rr

    planned = [[w["lat"], w["lon"]] for w in a.plan_doc["waypoints"]]
    rec.log("map/planned", rr.GeoLineStrings(lat_lon=[planned], colors=[LANE_RGB], radii=rr.Radius.ui_points(PLANNED_PX)), static=True)
    rec.log("map/planned/waypoints", rr.GeoPoints(lat_lon=planned, colors=[PLANNED_RGB], radii=rr.Radius.ui_points(3.5)), static=True)
    s = a.scenario
    if s.obstacles:
        ll = [[o.lat, o.lon] for o in s.obstacles]
        # Positive radii are metres on the map: the discs have the obstacles' true size.
        rec.log("map/obstacles/safe_range", rr.GeoPoints(lat_lon=ll, radii=s.safe_radii, colors=[SAFE_RGB + (90,)]), static=True)
        rec.log("map/obstacles", rr.GeoPoints(lat_lon=ll, radii=s.radii, colors=[OBSTACLE_RGB]), static=True)
    if s.polygons:
        rings = [[[la, lo] for la, lo in (*q.outline, q.outline[0])] for q in s.polygons]
        rec.log("map/polygons", rr.GeoLineStrings(lat_lon=rings, colors=[OBSTACLE_RGB], radii=rr.Radius.ui_points(2.0)), static=True)


# ---------------------------------------------------------------- time series

def _series(rec, path: str, t, values, name: str, colour, width: float = 1.5) -> None:
    series_style(rec, path, name, colour, width)
    send_series(rec, path, t, values)


def series_style(rec, path: str, name: str, colour, width: float = 1.5) -> None:
    import rerun as rr

    rec.log(path, rr.SeriesLines(names=[name], colors=[colour], widths=[width]), static=True)


def send_series(rec, path: str, t, values) -> None:
    import rerun as rr

    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(t, float))],
                     columns=rr.Scalars.columns(scalars=np.asarray(values, float)))


# One run's plots (the live stream draws the same): key -> (entity, name, colour, line width).
RUN_SERIES = {
    "xtrack": ("plots/deviation/xtrack", "3D cross-track", FLOWN_RGB, 2.0),
    "horizontal": ("plots/deviation/horizontal", "horizontal", HORIZONTAL_RGB, 1.2),
    "vertical": ("plots/deviation/vertical", "vertical (+ above plan)", VERTICAL_RGB, 1.2),
    "planned_altitude": ("plots/altitude/planned", "planned (nearest point)", PLANNED_RGB + (120,), 5.0),
    "altitude": ("plots/altitude/vehicle", "flown", FLOWN_RGB, 1.5),
    "speed": ("plots/speed", "speed", SPEED_RGB, 1.5),
    "clearance": ("plots/clearance/vehicle", "to the nearest obstacle surface", FLOWN_RGB, 1.5),
}


def log_plots(rec, tr: Track) -> None:
    a = tr.analysis
    tw, t = a.log.t[a.window], a.log.t
    if not tr.name:  # one run: every component, the planned altitude under the flown
        clearance = sample_clearance(a)
        data = {"xtrack": (tw, a.deviation), "horizontal": (tw, a.horizontal), "vertical": (tw, a.vertical),
                "planned_altitude": (tw, a.nearest[:, 2]), "altitude": (t, a.log.enu[:, 2]), "speed": (t, _speed(a)),
                "clearance": None if clearance is None else (t, clearance)}
        for key, (path, name, colour, width) in RUN_SERIES.items():
            if data[key] is not None:
                _series(rec, path, *data[key], name, colour, width)
        return
    _series(rec, f"plots/deviation/{tr.name}", tw, a.deviation, tr.name, tr.colour, 1.2)
    _series(rec, f"plots/altitude/{tr.name}", t, a.log.enu[:, 2], tr.name, tr.colour, 1.2)
    _series(rec, f"plots/speed/{tr.name}", t, _speed(a), tr.name, tr.colour, 1.2)
    clearance = sample_clearance(a)
    if clearance is not None:
        _series(rec, f"plots/clearance/{tr.name}", t, clearance, tr.name, tr.colour, 1.2)


def log_band(rec, a: Analysis, span: tuple[float, float]) -> None:
    """The limits as flat lines over the whole flight: the altitude band and the safety margin."""
    ends = np.array(span)
    _series(rec, "plots/altitude/z_max", ends, [a.scenario.z_max] * 2, f"band max {a.scenario.z_max:g} m", BAND_MAX_RGB, 1.0)
    _series(rec, "plots/altitude/z_min", ends, [a.scenario.z_min] * 2, f"band min {a.scenario.z_min:g} m", BAND_MIN_RGB, 1.0)
    if a.scenario.obstacles:
        _series(rec, "plots/clearance/safety_margin", ends, [a.scenario.safety_margin] * 2,
                f"safety margin {a.scenario.safety_margin:g} m", SAFE_RGB, 1.0)


def _speed(a: Analysis) -> np.ndarray:
    """Telemetry speed where flown.csv has velocities, else from positions (finite differences)."""
    if a.log.vel is not None:
        return np.linalg.norm(a.log.vel, axis=1)
    if len(a.log.t) < 2:
        return np.zeros(len(a.log.t))
    dt = np.diff(a.log.t)
    v = np.linalg.norm(np.diff(a.log.enu, axis=0), axis=1) / np.where(dt > 0, dt, np.inf)
    return np.concatenate([[v[0]], v])


def sample_clearance(a: Analysis):
    """Per sample: the horizontal distance to the nearest obstacle surface, among those it is below; NaN above all."""
    return clearance_of(a.scenario, a.log.enu)


def clearance_of(s, x: np.ndarray):
    """sample_clearance for positions x (N, 3) in scenario s; None without obstacles."""
    if not s.n_obstacles:
        return None
    d = np.hypot(x[:, None, 0] - s.centers[:, 0], x[:, None, 1] - s.centers[:, 1]) - s.radii
    d = np.where(x[:, None, 2] <= s.heights, d, np.inf).min(axis=1, initial=np.inf)
    if s.polygons:
        import shapely

        pts = shapely.points(x[:, :2])
        for q in s.polygons:  # distance to the footprint (0 inside) where below its height
            dq = shapely.distance(pts, q.shape)
            d = np.minimum(d, np.where(x[:, 2] <= q.height, dq, np.inf))
    return np.where(np.isfinite(d), d, np.nan)


# ---------------------------------------------------------------- the planner and the report

def planner_histories(doc: dict) -> dict[str, np.ndarray]:
    """name -> (n, 2) [fes, best] for the plan's own history and any others plan.json carries."""
    out: dict[str, np.ndarray] = {}

    def add(name, hist):
        try:
            h = np.asarray(hist, float).reshape(-1, 2)
        except (TypeError, ValueError):
            return  # not a [[fes, best], ...] list: nothing to draw
        if len(h) and np.all(np.isfinite(h)):
            base, i = str(name).replace("/", "_").replace(" ", "_"), 2
            key = base
            while key in out or key == "figure":
                key, i = f"{base}_{i}", i + 1
            out[key] = h

    add(f"{doc.get('algorithm', 'plan')}_seed{doc.get('seed')}", doc.get("history"))
    extra = doc.get("histories")
    if isinstance(extra, dict):
        for name, hist in extra.items():
            add(name, hist)
    elif isinstance(extra, list):
        for item in extra:
            if isinstance(item, dict):
                add(f"{item.get('algorithm', 'run')}_seed{item.get('seed')}", item.get("history"))
    return out


def log_planner(rec, doc: dict) -> None:
    import rerun as rr

    histories = planner_histories(doc)
    for name, h in histories.items():
        path = f"planner/{name}"
        rec.log(path, rr.SeriesLines(names=[name]), static=True)
        rec.send_columns(path, indexes=[rr.TimeColumn(FES_TIMELINE, sequence=h[:, 0].astype(np.int64))],
                         columns=rr.Scalars.columns(scalars=h[:, 1]))
    if histories:
        rec.log("planner/figure", rr.EncodedImage(contents=convergence_png(histories), media_type="image/png"), static=True)


def convergence_png(histories: dict[str, np.ndarray]) -> bytes:
    """The convergence curves as a dark PNG: static, so it shows on any timeline (the series need `fes`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 3.6), facecolor="#1b1b1b", layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(facecolor="#1b1b1b")
    for name, h in histories.items():
        ax.step(h[:, 0], h[:, 1], where="post", lw=1.6, label=name)
    ax.set_xlabel("function evaluations", color="#dddddd")
    ax.set_ylabel("best cost", color="#dddddd")
    ax.set_title("planner convergence (whole run)", color="#eeeeee", fontsize=11)
    ax.tick_params(colors="#cccccc")
    for spine in ax.spines.values():
        spine.set_color("#777777")
    ax.grid(alpha=0.25)
    ax.legend(fontsize=8, facecolor="#2a2a2a", edgecolor="#555555", labelcolor="#eeeeee")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, facecolor=fig.get_facecolor())
    return buf.getvalue()


def log_report(rec, a: Analysis, figure: Path | None = None) -> None:
    import rerun as rr

    from .report import markdown

    rec.log("report", rr.TextDocument(markdown(a.report), media_type=rr.MediaType.MARKDOWN), static=True)
    if figure is not None:
        rec.log("report/figure", rr.EncodedImage(contents=figure.read_bytes(), media_type="image/png"), static=True)
