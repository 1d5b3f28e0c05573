"""The loopback test vehicle (tests/fakevehicle.py) with DataFlash logs to download, as ArduPilot serves them
(GCS_MAVLINK::handle_log_request_list / handle_log_request_data): LOG_ENTRY per log, LOG_DATA in 90-byte
chunks at their offsets at the link's rate, a new LOG_REQUEST_DATA replacing the one being served (as
AP_Logger does), nothing while armed.

Faults: ``still_writing`` (listings during which the newest log still grows, as ArduPilot's does for a moment
after disarming), ``log_drop`` (probability a LOG_DATA is lost), ``log_pause`` ((after_bytes, seconds): the link
carries no LOG_DATA for that long once that many bytes went out, and requests meanwhile go unanswered;
seconds may be ``math.inf``: the link never comes back for the log), ``log_rate`` (chunks a second: the
link's bandwidth), ``log_stall`` ((after_bytes, seconds): the stream stops for that long and goes on where it
was, as a busy vehicle or ground station stalls it), ``busy_ignores`` (a LOG_REQUEST_DATA that comes while one
is still being served is dropped, counted in ``ignored_requests``: AP_Logger from 4.0 on; before, a new request
replaces the one served, GCS_MAVLINK::handle_log_request_data in 3.5 and 3.6), ``deaf_lists`` (the numbers,
from 1, of the LOG_REQUEST_LISTs that go unanswered: a lossy link's burst). ``timesync``: TIMESYNC answered as
ArduPilot's GCS_MAVLINK::handle_timesync does, so that the ground station measures the round trip.
"""
from __future__ import annotations

import time

from fakevehicle import FakeVehicle

CHUNK = 90


class LogVehicle(FakeVehicle):
    def __init__(self, *args, logs: dict[int, bytes] | None = None, log_drop: float = 0.0, log_pause=None,
                 log_rate: float = 3000.0, log_stall=None, busy_ignores: bool = False, deaf_lists=(),
                 timesync: bool = False, **kw):
        super().__init__(*args, **kw)
        self.logs = dict(logs or {})
        self.log_drop, self.log_pause, self.log_rate = log_drop, log_pause, log_rate
        self.log_stall, self.busy_ignores, self.ignored_requests = log_stall, busy_ignores, 0
        self._stalled_until = 0.0
        self.log_sent = 0  # bytes of LOG_DATA sent
        self.log_requests: list[tuple[int, int, int]] = []  # (id, ofs, count) as asked
        self.log_ends = 0
        self._quiet_until = 0.0
        self.still_writing = 0  # for this many listings more the newest log is still being written (its tail not there)
        self.log_lists = 0
        self.deaf_lists, self.timesync = set(deaf_lists), timesync
        self._full_newest: bytes | None = None
        self._job: list | None = None  # [id, next offset, end] of the request being served
        self._budget, self._log_clock = 0.0, time.monotonic()

    def _on_timesync(self, msg) -> None:
        if self.timesync and msg.tc1 == 0:
            self.send(self.mav.timesync_encode(time.monotonic_ns(), msg.ts1))

    def _on_log_request_list(self, msg) -> None:
        self.log_lists += 1
        if self.log_lists in self.deaf_lists:
            return
        if self.logs:  # while still being written, the newest log (at the first listing) is 500 bytes shorter per listing to come
            if self._full_newest is None:
                self._growing = max(self.logs)
                self._full_newest = self.logs[self._growing]
            short = 500 * self.still_writing
            self.logs[self._growing] = self._full_newest[:len(self._full_newest) - short]
            self.still_writing = max(0, self.still_writing - 1)
        ids = sorted(self.logs)
        if not ids:
            self.send(self.mav.log_entry_encode(0, 0, 0, 0, 0))
            return
        for i in ids:
            self.send(self.mav.log_entry_encode(i, len(ids), ids[-1], 1_700_000_000 + i, len(self.logs[i])))

    def grow(self, log_id: int, more: bytes) -> None:
        """The log written on (ArduPilot goes on writing a log for a while after disarming)."""
        self.logs[log_id] += more
        if self._full_newest is not None and self._growing == log_id:
            self._full_newest += more

    def _on_log_request_data(self, msg) -> None:
        # As 3.x's GCS_MAVLINK::handle_log_request_data: a new request replaces the one being served; 4.x's
        # AP_Logger drops it while one is served (busy_ignores).
        self.log_requests.append((msg.id, msg.ofs, msg.count))
        if self.busy_ignores and self._job is not None:
            self.ignored_requests += 1
            return
        data = self.logs.get(msg.id)
        if data is None or self.armed or time.monotonic() < self._quiet_until:
            return
        if msg.ofs >= len(data):  # past the end: ArduPilot answers with an empty chunk
            self._job = None
            self.send(self.mav.log_data_encode(msg.id, msg.ofs, 0, bytes(CHUNK)))
            return
        self._job = [msg.id, msg.ofs, min(len(data), msg.ofs + msg.count)]
        self._budget = 0.0

    def _advance(self, dt: float) -> None:
        super()._advance(dt)
        self._serve_log()

    def _serve_log(self) -> None:
        """LOG_DATA at ``log_rate`` chunks a (wall) second from the request being served."""
        now = time.monotonic()
        wall, self._log_clock = now - self._log_clock, now
        if self._job is None or self.armed or now < self._stalled_until:
            return
        if self.log_stall is not None and self.log_sent >= self.log_stall[0]:
            self._stalled_until, self.log_stall = now + self.log_stall[1], None  # once; the job stays
            return
        self._budget = min(self._budget + wall * self.log_rate, 64.0)
        log_id, ofs, end = self._job
        data = self.logs[log_id]
        while self._budget >= 1.0 and ofs < end:
            n = min(CHUNK, end - ofs)
            if self._pausing(n):
                self._job = None
                return
            self._budget -= 1.0
            self.log_sent += n
            if self.rng.random() >= self.log_drop:
                self.send(self.mav.log_data_encode(log_id, ofs, n, data[ofs:ofs + n] + bytes(CHUNK - n)))
            ofs += n
        self._job = None if ofs >= end else [log_id, ofs, end]

    def _pausing(self, n: int) -> bool:
        if self.log_pause is None:
            return False
        after, seconds = self.log_pause
        if self.log_sent + n > after:
            self.log_pause = None  # once
            self._quiet_until = time.monotonic() + seconds
            return True
        return False

    def _on_log_request_end(self, msg) -> None:
        # As ArduPilot (AP_Logger::handle_log_request_end, 3.x's GCS_MAVLINK::handle_log_request_end): the
        # stream being served stops.
        self.log_ends += 1
        self._job = None


class FlightLogVehicle(LogVehicle):
    """A LogVehicle whose newest log is the DataFlash log of the flight it flew, on its own clock (TimeUS = its
    time_boot_ms, as ArduPilot's), so that what the telemetry lost is in it: from arming to disarming, POS and SIM
    (SITL's truth) at 10 Hz where it was (lat, lon, altitude), the mission it flew (CMD), ARM and MODE, and IMU at ``imu_hz`` to
    give the log a real log's bulk (SITL's is about 20 kB per second of flight). Made once, at the first
    listing after landing (tests/dataflash.py's writer, ArduPilot's formats)."""

    def __init__(self, *args, imu_hz: float = 400.0, **kw):
        super().__init__(*args, **kw)
        self.imu_hz = imu_hz
        self.track: list[tuple[float, float, float, float]] = []  # (vehicle s, lat, lon, rel_alt) every 0.1 s armed
        self._armed_at = self._disarmed_at = None
        self.flight_log: bytes | None = None

    def _advance(self, dt: float) -> None:
        super()._advance(dt)
        if self.armed and self._disarmed_at is None:
            if self._armed_at is None:
                self._armed_at = self._vt
            if not self.track or self._vt - self.track[-1][0] >= 0.1:
                self.track.append((self._vt, self.lat, self.lon, self.rel_alt))
        elif self._armed_at is not None and self._disarmed_at is None:
            self._disarmed_at = self._vt

    def _on_log_request_list(self, msg) -> None:
        if self.flight_log is None and self._disarmed_at is not None:
            self.flight_log = self._write_flight_log()
            self.logs[max(self.logs, default=0) + 1] = self.flight_log
        super()._on_log_request_list(msg)

    def _write_flight_log(self) -> bytes:
        from dataflash import DataflashWriter, cmd, e7

        w = DataflashWriter()
        t0, t1 = self._armed_at, self._disarmed_at + 0.5
        us = lambda t: int(round(t * 1e6))  # noqa: E731
        w.add("MSG", us(t0), "ArduCopter V4.7.0-dev (2598e9d4)")
        w.add("VER", us(t0), 3, 0, 4, 7, 0, 255, 0x2598E9D4, "", 0, 2, 0, 0, 0)
        from mission.items import Item

        items = [Item(i.seq, i.frame, i.command, *i.params[:4], i.x, i.y, i.z) for i in self.missions[0]]  # as uploaded
        for it in items:
            cmd(w, "CMD", us(t0), len(items), it)
        w.add("ARM", us(t0), 1, 0, 0, 0)
        w.add("MODE", us(t0), 3, 3, 2)
        events = [(t, "POS", (lat, lon, alt)) for t, lat, lon, alt in self.track]
        if self.imu_hz:
            n = int((t1 - t0) * self.imu_hz)
            events += [(t0 + k / self.imu_hz, "IMU", None) for k in range(n)]
        events.append((self._disarmed_at, "ARM", None))
        events.sort(key=lambda e: e[0])
        for t, name, v in events:
            if name == "POS":  # the estimate, and SITL's SIM (the truth: where the vehicle was; no truth_offset here)
                w.add("POS", us(t), e7(v[0]), e7(v[1]), self.home[2] + v[2], v[2], v[2])
                w.add("SIM", us(t), 0, 0, 0, self.home[2] + v[2], e7(v[0]), e7(v[1]), 1.0, 0.0, 0.0, 0.0)
            elif name == "IMU":
                w.add("IMU", us(t), 0, 0.0, 0.0, 0.0, 0.0, 0.0, -9.81, 0, 0, 25.0, 1, 1, 400, 400)
            else:
                w.add("ARM", us(t), 0, 0, 0, 0)
        return w.bytes()
