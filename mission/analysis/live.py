"""The live stream: a flight under way, sent to a rerun viewer as it flies (``plan-and-fly --live [URL]``).

The same entity paths and layout as recording.rrd (mission.analysis.recording): the plan with its
obstacles and safe ranges (static, sent first), then from the first heartbeat on the vehicle's
estimate (``world/vehicle``, ``map/vehicle``: marker, trail and the track so far), in SITL its truth
(``.../truth``), the cross-track deviation while the mission flies its legs, the altitude, speed and
clearance (``plots/...``), and the vehicle's mode, armed state, link state, mission item and status
texts as a log (``status``). Time is ``flight_time``, flown.csv's t (the vehicle's clock since the
mission start); before the start everything is at 0 (the latest state shown there).

An inspection's photos (mission.analysis.inspectionview, the recording's entities too): the planned photos and
the structures' surface (static, first), then each photo the vehicle reports taking (CAMERA_FEEDBACK) as its
frustum at the pose it reports, with the pitch the mission commanded for it, at the flight_time of the latest
position, and the coverage painted again with it. A photo's painting (the judgement's surface.photo_view on the
structures' samples: milliseconds to tens of them) is left for later while the queue is over half full, so
that the positions go first; what is still left at the end is counted (``coverage_left``), never waited for.

It never slows the flight: the flight's side only calls :meth:`LiveStream.offer`, a ``put_nowait``
into a bounded queue that drops the message when the queue is full. A thread of its own does the
rest (the arithmetic, rerun's logging, connecting or spawning the viewer), so a slow, closed or
absent viewer fills that queue and loses frames, never the flight's time. recording.rrd, written
after landing from flown.csv, stays the complete record.
"""
from __future__ import annotations

import collections
import math
import queue
import threading
import time
import uuid
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..flown import FlightLog
from . import recording as rec_layout
from .measure import Thresholds, measure, nearest_on_polyline

QUEUE_SIZE = 256  # messages waiting for the stream's thread; more are dropped (about 5 s of a 20 Hz flight's traffic)
BATCH = 128  # messages logged in one go (one send_columns per entity)
PAINT_BELOW = QUEUE_SIZE // 2  # a photo's coverage is painted only while fewer messages than this wait
PAINT_PER_BATCH = 1  # and one photo between two batches (a painting took 0.36 s under load 12; the frustums are drawn at once)
TRACK_EVERY_S = 1.0  # the whole track so far is sent again this often (wall seconds)
CLOSE_WAIT_S = 3.0  # how long closing waits for the queue to drain and the viewer to take it
SPAWN_PORT = 9876  # rerun's own default: a viewer already listening there is reused
MAV_MODE_FLAG_SAFETY_ARMED = 128


@dataclass
class FlightClock:
    """What the stream reads of the flight, from its own thread: plain attribute reads, no locks needed."""

    t0_ms: Callable[[], int | None]  # the mission start on the vehicle clock (flown.csv's t = 0); None before it
    truth_reference: Callable[[], float | None]  # SIM_STATE altitude (AMSL) that is 0 above home; None until known
    mode_name: Callable[[int], str]
    first_seq: int  # the mission items whose legs the deviation is measured on
    goal_seq: int


@dataclass
class LiveStats:
    offered: int = 0
    dropped: int = 0  # the queue was full: the viewer (or the stream's thread) fell behind
    logged: int = 0
    batches: int = 0
    error: str | None = None
    started_wall: float = field(default_factory=time.monotonic)
    photos: int = 0  # CAMERA_FEEDBACKs drawn as a frustum
    painted: int = 0  # of them, taken into the painted coverage
    paint_s: float = 0.0  # the stream thread's time in painting (wall s)
    inspection_error: str | None = None  # the plan's inspection could not be drawn (the rest of the stream goes on)

    def to_dict(self) -> dict:
        out = {"offered": self.offered, "dropped": self.dropped, "logged": self.logged, "error": self.error}
        if self.photos:
            out.update(photos=self.photos, coverage_left=self.photos - self.painted, paint_s=round(self.paint_s, 3))
        if self.inspection_error:
            out["inspection_error"] = self.inspection_error
        return out


# The streams' threads that close() left to finish (still inside rerun: an absent viewer makes it wait 5 s
# for a connection). See left_running.
_LEFT: list[threading.Thread] = []


def left_running() -> bool:
    """Whether a stream's thread is still running after its close(): the command line then exits without
    finalizing the interpreter, which would kill that thread inside rerun's native code and abort the
    process (SIGABRT after "run ok", seen with an absent viewer on a loaded machine)."""
    return any(t.is_alive() for t in _LEFT)


class LiveStream:
    """A rerun recording stream fed from a bounded queue by a thread of its own. ``url``: a running
    viewer or server (rerun's gRPC form ``rerun+http://HOST:PORT/proxy``); None: spawn a viewer."""

    def __init__(self, doc: dict, scenario, planned, clock: FlightClock, url: str | None = None,
                 executable: str | None = None, queue_size: int = QUEUE_SIZE):
        self.doc, self.scenario, self.planned = doc, scenario, np.asarray(planned, float)
        self.clock, self.url, self.executable = clock, url, executable
        self.queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self.stats = LiveStats()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="plan-and-fly live stream", daemon=True)
        self._state = _Track()
        self._limits: dict[str, float] = {}  # the plots' flat limit lines: entity -> value
        self._photos = None  # inspectionview.LivePhotos, for an inspection's plan (made in the stream's thread)
        self._unpainted: list[dict] = []  # photos drawn, their coverage not painted yet (the queue was busy)
        self._late: collections.deque = collections.deque()  # photos offered while the queue was full (append: atomic)

    # ---------------------------------------------------------------- the flight's side: never blocks

    def start(self) -> "LiveStream":
        self._thread.start()
        return self

    def offer(self, name: str, fields: dict) -> bool:
        """Queue one message (its fields as MAVLink names them, ``_rx`` the monotonic time it arrived);
        False, and counted as dropped, when the queue is full."""
        self.stats.offered += 1
        try:
            self.queue.put_nowait((name, fields))
            return True
        except queue.Full:
            if name == "CAMERA_FEEDBACK":  # a photo is kept (a few a minute), drawn once the queue before it is
                self._late.append((name, fields))
                return True
            self.stats.dropped += 1
            return False

    def close(self, timeout: float = CLOSE_WAIT_S) -> dict:
        """Let the thread log what is queued and hand it to the viewer, for at most ``timeout`` seconds."""
        self._stop.set()
        self._thread.join(timeout)
        out = self.stats.to_dict()
        if self._thread.is_alive():
            _LEFT.append(self._thread)
            out["error"] = out["error"] or f"the viewer had not taken the stream's end after {timeout:g} s (left to finish)"
        return out

    # ---------------------------------------------------------------- the stream's thread

    def _run(self) -> None:
        try:
            rec = self._open()
        except Exception as exc:  # no viewer to spawn, a bad URL: the flight goes on, the stream does not
            self.stats.error = f"{type(exc).__name__}: {exc}"
            self._discard()
            return
        try:
            while not (self._stop.is_set() and self.queue.empty()):
                batch = self._next_batch()
                if batch:
                    self._log(rec, batch)
                self._late_photos(rec)
                self._paint(rec)
                self._send_tracks(rec)
            deadline = time.monotonic() + CLOSE_WAIT_S / 3  # the queue is empty: the last photos' coverage, briefly
            while self._unpainted and time.monotonic() < deadline:
                self._paint(rec)
            self._send_tracks(rec, force=True)
        except Exception as exc:  # a logging failure ends the stream, not the flight
            self.stats.error = f"{type(exc).__name__}: {exc}"
            self._discard()
        finally:
            _close_stream(rec)

    def _discard(self) -> None:
        """Keep the queue drained after a failure (offer stays cheap), until closed."""
        while not self._stop.is_set():
            try:
                self.queue.get(timeout=0.2)
            except queue.Empty:
                pass

    def _next_batch(self) -> list:
        try:
            batch = [self.queue.get(timeout=0.1)]
        except queue.Empty:
            return []
        while len(batch) < BATCH:
            try:
                batch.append(self.queue.get_nowait())
            except queue.Empty:
                break
        return batch

    def _open(self):
        import rerun as rr
        from rerun.sinks import spawn

        a = plan_analysis(self.doc, self.scenario, self.planned)
        track = rec_layout.Track(a, "world/vehicle", "map/vehicle", "", rec_layout.FLOWN_RGB)
        layout = rec_layout.blueprint([track], live=True)
        rec = rr.RecordingStream("plan-and-fly", recording_id=uuid.uuid4(), send_properties=False,
                                 batcher_config=rr.ChunkBatcherConfig.LOW_LATENCY())
        if self.url is None:
            spawn(port=SPAWN_PORT, connect=True, executable_path=self.executable, recording=rec)
        else:
            rec.connect_grpc(self.url)
        # Active, not only the default: a viewer keeps the layout it last showed for this application (the
        # recording's, from an earlier `view`), and the live one differs (its plots follow the newest data).
        rec.send_blueprint(layout, make_active=True, make_default=True)
        rec.send_recording_name(f"{a.report['scenario']} (live)")
        rec_layout.log_world(rec, a, campaign=True)  # campaign: no flown clearance marked before there is one
        rec_layout.log_map(rec, a)
        rec_layout.log_band(rec, a, (0.0, 0.0))  # the limits' lines: drawn on as the flight goes (_send_positions)
        self._limits = {"plots/altitude/z_max": self.scenario.z_max, "plots/altitude/z_min": self.scenario.z_min}
        if self.scenario.obstacles:
            self._limits["plots/clearance/safety_margin"] = self.scenario.safety_margin
        rec_layout.log_planner(rec, self.doc)
        self._open_inspection(rec)
        for root, archetype in (("world/vehicle", rr.Points3D), ("map/vehicle", rr.GeoPoints)):
            rec_layout.vehicle_style(rec, root, archetype)
        for key, (path, name, colour, width) in rec_layout.RUN_SERIES.items():
            if key != "clearance" or self.scenario.n_obstacles:
                rec_layout.series_style(rec, path, name, colour, width)
        return rec

    def _log(self, rec, batch: list) -> None:
        import rerun as rr

        st, rows, truth = self._state, [], []
        for name, m in batch:
            if name == "GLOBAL_POSITION_INT":
                row = self._position(m)
                if row is not None:
                    rows.append(row)
            elif name == "SIM_STATE":
                pos = self._truth(m)
                if pos is not None:
                    truth.append(pos)
            elif name == "CAMERA_FEEDBACK":
                if rows:  # the positions before the photo first: its time is the latest of them
                    self._send_positions(rec, rows)
                    rows = []
                self._photo(rec, m)
            else:
                for level, text in self._status(name, m):
                    rec.set_time(rec_layout.TIMELINE, duration=st.t)
                    rec.log("status", rr.TextLog(text, level=level))
        if rows:
            self._send_positions(rec, rows)
        if truth:
            st.truth.extend(truth)
        self.stats.logged += len(batch)
        self.stats.batches += 1

    # ---------------------------------------------------------------- an inspection's photos

    def _open_inspection(self, rec) -> None:
        from .inspectionview import LivePhotos, log_coverage, log_surface

        insp = self.doc.get("inspection")
        if not isinstance(insp, dict) or not insp.get("targets"):
            return
        try:
            self._photos = LivePhotos(self.doc, self.scenario)
        except Exception as exc:  # plan.json's inspection unreadable here: the flight's stream goes on without it
            self.stats.inspection_error = f"{type(exc).__name__}: {exc}"
            return
        painter = self._photos.painter
        log_surface(rec, painter.faces, self._photos.planned)
        log_coverage(rec, 0.0, painter.classes())

    def _photo(self, rec, m: dict) -> None:
        """One CAMERA_FEEDBACK: its frustum now (a few dozen rays), its coverage queued for :meth:`_paint`."""
        from .inspectionview import log_photo

        if self._photos is None:
            return
        p = self._photos.photo(m)
        if p is None:
            return
        p["t"] = self._state.t
        p["drawn"] = self._photos.painter.add(p["enu"], p["yaw"], p["pitch"], paint=False)
        log_photo(rec, p["k"], p["t"], p["drawn"], p["label"], self._photos.painter.far_m)
        self.stats.photos += 1
        self._unpainted.append(p)

    def _late_photos(self, rec) -> None:
        """The photos that found the queue full, once what was queued before them is logged (their time the latest
        position's then, as for the others)."""
        while self._late and (self.queue.empty() or self._late[0][1].get("_rx", 0.0) <= self._state.last_rx):
            self._photo(rec, self._late.popleft()[1])

    def _paint(self, rec) -> None:
        """The photos' coverage not painted yet, while the queue is short (PAINT_BELOW; PAINT_PER_BATCH at a time):
        the coverage lags a busy stream rather than the positions; sent once for all the photos painted."""
        from .inspectionview import log_coverage

        if not self._unpainted or self.queue.qsize() >= PAINT_BELOW:
            return
        painter, t0 = self._photos.painter, time.monotonic()
        done = self._unpainted[:PAINT_PER_BATCH]
        del self._unpainted[:PAINT_PER_BATCH]
        for p in done:
            painter.paint(p["enu"], p["yaw"], p["pitch"])
        log_coverage(rec, done[-1]["t"], painter.classes())
        self.stats.painted += len(done)
        self.stats.paint_s += time.monotonic() - t0

    # ---------------------------------------------------------------- from MAVLink to the stream's rows

    def _position(self, m: dict) -> dict | None:
        st, t0 = self._state, self.clock.t0_ms()
        ms = int(m["time_boot_ms"])
        if st.last_ms is not None and ms <= st.last_ms:
            return None  # repeated or reordered, as the recorder drops it
        st.last_ms = ms
        st.last_rx = m.get("_rx", st.last_rx)
        lat, lon, up = m["lat"] / 1e7, m["lon"] / 1e7, m["relative_alt"] / 1000.0
        e, n, _ = self.scenario.frame.to_enu(lat, lon, up)
        st.t = 0.0 if t0 is None or ms < t0 else (ms - t0) / 1000.0
        row = {"t": st.t, "enu": (float(e), float(n), up), "ll": (lat, lon), "seq": st.seq,
               "speed": math.sqrt(m["vx"] ** 2 + m["vy"] ** 2 + m["vz"] ** 2) / 100.0}
        if t0 is not None and ms >= t0:
            st.flown.append(row["enu"])
            st.flown_ll.append(row["ll"])
        return row

    def _truth(self, m: dict) -> tuple | None:
        ref, lat, lon = self.clock.truth_reference(), m.get("lat_int"), m.get("lon_int")
        if ref is None or not lat or not lon or self.clock.t0_ms() is None:
            return None  # before the recorder's reference, or MAVLink 1's coarse fields only
        lat, lon, up = lat / 1e7, lon / 1e7, float(m["alt"]) - ref
        e, n, _ = self.scenario.frame.to_enu(lat, lon, up)
        return (float(e), float(n), up, lat, lon)

    def _status(self, name: str, m: dict) -> list[tuple[str, str]]:
        st = self._state
        if name == "HEARTBEAT":
            mode, armed = self.clock.mode_name(int(m["custom_mode"])), bool(int(m["base_mode"]) & MAV_MODE_FLAG_SAFETY_ARMED)
            if (mode, armed) != st.mode:
                st.mode = (mode, armed)
                return [("INFO", f"mode {mode}, {'armed' if armed else 'disarmed'}")]
        elif name == "MISSION_CURRENT":
            if int(m["seq"]) != st.seq:
                st.seq = int(m["seq"])
                return [("INFO", f"mission item {st.seq}")]
        elif name == "LINK":
            return [("WARN" if m["lost"] else "INFO", m["text"])]
        elif name == "STATUSTEXT":
            return [("DEBUG", f"vehicle: {m.get('text', '')}")]
        return []

    def _send_positions(self, rec, rows: list[dict]) -> None:
        import rerun as rr

        t = np.array([r["t"] for r in rows])
        enu = np.array([r["enu"] for r in rows])
        ll = np.array([r["ll"] for r in rows])
        time_column = [rr.TimeColumn(rec_layout.TIMELINE, duration=t)]
        for root, archetype, positions in (("world/vehicle", rr.Points3D, enu), ("map/vehicle", rr.GeoPoints, ll)):
            for leaf in ("marker", "trail"):
                rec.send_columns(f"{root}/{leaf}", indexes=time_column, columns=archetype.columns(positions=positions))
        series = rec_layout.RUN_SERIES
        for path, value in self._limits.items():  # up to the newest sample: the viewer follows the newest data
            rec_layout.send_series(rec, path, t[-1:], [value])
        rec_layout.send_series(rec, series["altitude"][0], t, enu[:, 2])
        rec_layout.send_series(rec, series["speed"][0], t, [r["speed"] for r in rows])
        clearance = rec_layout.clearance_of(self.scenario, enu)
        if clearance is not None:
            rec_layout.send_series(rec, series["clearance"][0], t, clearance)
        # The deviation where the analysis measures it: on the legs, from the first waypoint to the goal.
        legs = np.array([self.clock.first_seq <= r["seq"] <= self.clock.goal_seq for r in rows])
        if legs.any():
            dev, near, _ = nearest_on_polyline(enu[legs], self.planned)
            x = enu[legs]
            for key, values in (("xtrack", dev), ("horizontal", np.hypot(*(x[:, :2] - near[:, :2]).T)),
                                ("vertical", x[:, 2] - near[:, 2]), ("planned_altitude", near[:, 2])):
                rec_layout.send_series(rec, series[key][0], t[legs], values)

    def _send_tracks(self, rec, force: bool = False) -> None:
        """The estimate's and the truth's tracks so far, as the recording's static lines, about once a second."""
        import rerun as rr

        st, now = self._state, time.monotonic()
        if not force and now - st.tracks_sent < TRACK_EVERY_S:
            return
        st.tracks_sent = now
        px = rr.Radius.ui_points(rec_layout.FLOWN_PX)
        if len(st.flown) >= 2 and len(st.flown) != st.flown_sent:
            st.flown_sent = len(st.flown)
            rec.log("world/vehicle/flown", rr.LineStrips3D([np.array(st.flown)], colors=[rec_layout.FLOWN_RGB], radii=[px],
                                                           labels=["flown"], show_labels=False), static=True)
            rec.log("map/vehicle/flown", rr.GeoLineStrings(lat_lon=[np.array(st.flown_ll)], colors=[rec_layout.FLOWN_RGB], radii=px),
                    static=True)
        if len(st.truth) >= 2 and len(st.truth) != st.truth_sent:
            st.truth_sent = len(st.truth)
            x = np.array(st.truth)
            rec.log("world/vehicle/truth", rr.LineStrips3D([x[:, :3]], colors=[rec_layout.TRUTH_RGB], radii=[rr.Radius.ui_points(1.2)],
                                                           labels=["true position (simulator)"], show_labels=False), static=True)
            rec.log("map/vehicle/truth", rr.GeoLineStrings(lat_lon=[x[:, 3:]], colors=[rec_layout.TRUTH_RGB],
                                                           radii=rr.Radius.ui_points(1.2)), static=True)


@dataclass
class _Track:
    """The stream thread's own state (touched by that thread alone)."""

    t: float = 0.0
    last_ms: int | None = None
    last_rx: float = 0.0  # the latest position's arrival (monotonic s): what a late photo waits for
    seq: int = 0
    mode: tuple | None = None
    flown: list = field(default_factory=list)
    flown_ll: list = field(default_factory=list)
    truth: list = field(default_factory=list)
    flown_sent: int = 0
    truth_sent: int = 0
    tracks_sent: float = 0.0


def _close_stream(rec) -> None:
    """Hand what is logged to the viewer (a bounded wait: an absent viewer must not hold the exit)."""
    try:
        rec.flush(timeout_sec=1.0)
    except Exception:  # a timeout: the viewer is slow or gone; what it did not take is in recording.rrd anyway
        pass
    rec.disconnect()


def plan_analysis(doc: dict, scenario, planned) -> "rec_layout.Analysis":
    """The plan as if flown exactly, analysed: what the recording's layout and world are drawn from
    before any flight exists (its obstacles, safe ranges and lane, the views framing the route)."""
    planned = np.asarray(planned, float)
    steps = np.linalg.norm(np.diff(planned, axis=0), axis=1)
    t = np.concatenate([[0.0], np.cumsum(steps) / 5.0])  # at 5 m/s: only the plots' time window depends on it
    t = np.maximum.accumulate(t + 1e-6 * np.arange(len(t)))
    lat, lon, alt = scenario.frame.to_geodetic(planned[:, 0], planned[:, 1], planned[:, 2])
    geo = np.column_stack([lat, lon, alt])
    log = FlightLog("plan", t, planned, geo, None, None, {})
    return measure("plan", doc, scenario, planned, log, {}, Thresholds())
