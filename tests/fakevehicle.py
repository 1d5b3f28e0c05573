"""A small ArduCopter-like MAVLink peer for tests: a test double for protocol handling, not a simulator.

It listens on a TCP port on 127.0.0.1 (MAVSDK connects with ``tcpout://``), speaks the mission
protocol the way ArduPilot does (item 0 comes back as its home, INT frames come back as their plain
equivalents, uploads refused before "ArduPilot Ready"), answers COMMAND_LONG with COMMAND_ACK and
streams HEARTBEAT, SYS_STATUS, GPS_RAW_INT, EKF_STATUS_REPORT, GLOBAL_POSITION_INT, MISSION_CURRENT
and STATUSTEXT. Its clock (time_boot_ms) runs ``time_scale`` times faster than the wall, as SITL's
does with a speed-up. So that a flight can complete, it moves its reported position straight along
the mission items at constant speed; that is all the "flying" it does.

Faults for tests: ``drop`` (probability a mission-protocol message is lost, either direction),
``duplicate`` (probability a sent message goes twice), ``delay_s`` (extra latency on mission
replies), ``nack`` (answer every upload with this MAV_MISSION_RESULT), ``corrupt_seq`` (shift that
item's latitude on download), ``silent`` (stop sending and ignore everything), ``refuse_fence``.

Other senders and other behaviour, for the safety tests: ``gimbal`` (a 1 Hz HEARTBEAT from component
154, MAV_TYPE_GIMBAL, autopilot INVALID, base_mode 1, as the Solo's gimbal sends it), ``other_gcs_mode``
(a mode chosen by someone else: a pilot, a second ground station, the vehicle's own failsafe),
``param_log`` (every PARAM_SET with the armed state at that moment), ``params`` (start values; the
Solo's FENCE_ACTION 0 among them; a name not in it is not answered, as ArduPilot answers no read of a
parameter it lacks), ``fence`` (a polygon already on the vehicle).

Transports: TCP server on 127.0.0.1 (``url``), or UDP (``udp_to=(host, port)``: it sends from its own
port to the GCS, as SoloLink's controller does, and answers whoever writes to that port).
``mavlink1=True`` frames everything it sends as MAVLink 1 and ignores MAVLink 2 frames (a SoloLink
stand-in). ``firmware=(major, minor)`` drops what that ArduCopter generation lacks (see FIRMWARE_LACKS).
``quiet`` sends nothing but HEARTBEAT and STATUSTEXT until a rate is asked for, as old firmware with its
own default parameters does.

A camera, as ArduPilot's AP_Camera without a feedback pin (3.5.4, 4.0.7 and 4.7.0-dev alike): each mission
DO_DIGICAM_CONTROL that shoots (param5 1) sends one CAMERA_FEEDBACK at once with the vehicle's position and
attitude (``photos`` counts them); CONDITION_YAW sets the heading it reports there (it turns at once).
"""
from __future__ import annotations

import heapq
import math
import random
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

COPTER_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "POSHOLD": 16,
                "SMART_RTL": 21}
GIMBAL_COMPONENT = 154
# What each older ArduCopter generation lacks (from ArduPilot's history: ../shared/notes/3dr-solo.md).
FIRMWARE_LACKS = {
    "ready_text": (4, 1),         # "ArduPilot Ready"
    "request_message": (4, 0),    # MAV_CMD_REQUEST_MESSAGE
    "message_interval": (4, 0),   # MAV_CMD_SET_MESSAGE_INTERVAL
    "fence_mission": (4, 0),      # fence upload with mission_type FENCE
    "do_set_mode": (3, 6),        # MAV_CMD_DO_SET_MODE
    "smart_rtl": (3, 6),          # SMART_RTL mode
    "mission_item_int": (3, 4),   # MISSION_ITEM_INT
    "int_frames": (4, 1),         # MAV_FRAME_*_INT in a mission item (before: MISSION_ACK UNSUPPORTED_FRAME)
    "land_direction": (3, 6),     # NAV_LAND's param4 kept as a direction flag (before: read back as 0)
}
# FENCE_POINT: compiled out of current ArduPilot (AC_POLYFENCE_FENCE_POINT_PROTOCOL_SUPPORT 0 in the 4.7
# source); when that began is not known here: this double assumes 4.5.
FENCE_POINT_UNTIL = (4, 5)
DEFAULT_PARAMS = {"FENCE_ENABLE": 0.0, "FENCE_TYPE": 7.0, "FENCE_ALT_MAX": 100.0, "FENCE_ACTION": 1.0, "FENCE_MARGIN": 2.0,
                  "FENCE_TOTAL": 0.0, "RTL_ALT": 1500.0, "BATT_FS_LOW_ACT": 0.0, "FS_THR_ENABLE": 0.0, "FS_GCS_ENABLE": 0.0,
                  "WPNAV_ACCEL": 250.0}  # 4.x's, whatever the firmware (3.5-4.0's 100: a test sets it); without it
# every flight's read of it waited out its 3 s (a test pops it to fly a vehicle that does not answer for it)
MAX_STEP_S = 0.25  # vehicle seconds one tick may advance (a normal tick at 10x: 0.05)
PREARM_BIT = mavlink.MAV_SYS_STATUS_PREARM_CHECK
EKF_GOOD = (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_VELOCITY_VERT
            | mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_POS_VERT_ABS)
M_PER_DEG_LAT = 111_320.0
# ArduPilot answers MISSION_ITEM_INT downloads with the plain frame numbers.
FRAME_FROM_INT = {mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
                  mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                  mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT}
NAN_PARAM4_OK = {mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_NAV_LAND,
                 mavlink.MAV_CMD_NAV_TAKEOFF}
MISSION_MSGS = {"MISSION_COUNT", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ITEM_INT", "MISSION_ACK",
                "MISSION_REQUEST_LIST"}


@dataclass
class Item:
    seq: int
    frame: int
    command: int
    params: tuple
    x: int
    y: int
    z: float
    mission_type: int = 0


def _f32(v: float) -> float:
    """v rounded to float32, as C's float."""
    return struct.unpack("f", struct.pack("f", v))[0]


@dataclass
class Transfer:
    """An upload in progress from the GCS."""

    mission_type: int
    count: int
    items: list = field(default_factory=list)
    last_request: float = 0.0
    retries: int = 0


class FakeVehicle:
    def __init__(self, home=(12.184333, 109.163583, 10.0), time_scale: float = 1.0, boot_s: float = 0.5,
                 ekf_s: float = 0.8, seed: int = 0, sysid: int = 1, udp_to: tuple | None = None, mavlink1: bool = False,
                 firmware: tuple = (4, 7), params: dict | None = None, gimbal: bool = False):
        self.home = home  # lat, lon, alt AMSL
        self.time_scale = time_scale
        # Wall seconds after the GCS connects to "ArduPilot Ready" / the EKF using GPS (like SITL,
        # it boots when a client connects; late enough for the client to be listening).
        self.boot_s, self.ekf_s = boot_s, ekf_s
        self._connected_at = math.inf
        self.rng = random.Random(seed)
        self.drop = 0.0
        self.duplicate = 0.0
        self.delay_s = 0.0
        self.nack: int | None = None
        # The most mission items (seq 0 home included) the vehicle keeps: ArduPilot answers a larger MISSION_COUNT
        # with "Only N items are supported" (4.x's MissionItemProtocol) and MAV_MISSION_NO_SPACE. None: no limit.
        self.mission_items_max: int | None = None
        self.corrupt_seq: int | None = None
        self.silent = False
        self.autopilot_silent = False  # the autopilot dead, the gimbal (if any) still talking
        self.refuse_fence = False
        self.prearm_failures = 0  # refuse this many arm commands first
        self.refuse_start = False  # answer MISSION_START with MAV_RESULT_FAILED
        # A lossy link's victims, deterministically: this many upload-completing MISSION_ACKs never sent;
        # COMMAND_ACKs for a command never sent (command -> how many); MISSION_STARTs ACCEPTED but not acted on.
        self.lose_upload_acks = 0
        self.lose_command_acks: dict[int, int] = {}
        self.ignore_starts = 0
        self.auto_disarm_s: float | None = None  # armed on the ground this long (vehicle s): disarms itself, as ArduCopter
        self._armed_on_ground_since: float | None = None
        self.stream_home = True  # False: HOME_POSITION only when asked for
        self.honour_intervals = True  # False: SET_MESSAGE_INTERVAL is acknowledged but rates stay as they are
        # True: nothing but HEARTBEAT and STATUSTEXT until a rate is asked for (SET_MESSAGE_INTERVAL, or
        # REQUEST_DATA_STREAM for the message's group), as ArduCopter 3.6.12 and 4.0.7 SITL with their own defaults.
        self.quiet = False
        # True: 3DR's stock Solo firmware: AUTOPILOT_VERSION with flight_sw_version 0, and its banner
        # "APM:Copter solo-1.5.3 (...)" only when asked (MAV_CMD_DO_SEND_BANNER).
        self.stock = False
        self._asked: set[int] = set()  # message ids whose rate the GCS set
        self.firmware, self.mavlink1, self.gimbal = tuple(firmware), mavlink1, gimbal
        # Like SITL's SIM_STATE "truth": when asked for message 108, each position is followed by a
        # SIM_STATE placing the vehicle truth_offset (east, north, up metres) away from what it reports.
        self.truth_offset = (0.0, 0.0, 0.0)
        # A new connection to a disarmed vehicle finds it back at home, booting again (campaigns fly
        # one test vehicle several times); False keeps it where the last flight left it.
        self.fresh_on_connect = True
        # ArduCopter 3.5 and 3.6 complete NAV_TAKEOFF this many metres below its altitude (within WPNAV_RADIUS,
        # 2 m) and go on to the next item from there; 4.x completes it at the altitude (0).
        self.takeoff_done_below = 0.0
        self._hold_until: float | None = None
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.gimbal_mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=GIMBAL_COMPONENT)
        self.param_log: list[tuple[str, float, bool]] = []  # (name, value, armed when it was set)
        self.modes_by_others: list[int] = []
        self.dropped_mavlink2 = 0
        self.errors: list[str] = []
        self.received: list[tuple[str, dict]] = []  # every message from the GCS, for assertions
        self.missions: dict[int, list[Item]] = {0: [], 1: [], 2: []}
        self.params: dict[str, float] = {**DEFAULT_PARAMS, "FENCE_RADIUS": 300.0, **(params or {})}
        if self.firmware >= FENCE_POINT_UNTIL:
            self.params.pop("FENCE_TOTAL", None)
        self.fence_points: dict[int, tuple[float, float]] = {}  # FENCE_POINT idx -> (lat, lon), older firmware
        self.armed = False
        self.mode = COPTER_MODES["STABILIZE"]
        self.lat, self.lon, self.rel_alt = home[0], home[1], 0.0
        self.vel = (0.0, 0.0, 0.0)  # north, east, down m/s
        self.speed = 5.0
        self.yaw = 0.0  # degrees: the last CONDITION_YAW's heading (CAMERA_FEEDBACK's yaw)
        self.photos = 0  # CAMERA_FEEDBACKs sent (DO_DIGICAM_CONTROL items that shot)
        self.current = 0
        self.running_mission = False
        self.upload: Transfer | None = None
        self.gcs = (245, 190)  # the last sender: MAVSDK ignores mission messages addressed elsewhere
        self.rates = {mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0, mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0}
        self._next_send: dict[int, float] = {}
        self._outbox: list[tuple[float, int, bytes]] = []
        self._n = 0
        self._vt = 0.0  # vehicle seconds since boot
        self._sent_boot = self._sent_ekf = False
        self._stop = threading.Event()
        self.udp_to = udp_to
        self.peers: set = set()  # UDP: every address that wrote to us
        if udp_to is None:
            self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._server.bind(("127.0.0.1", 0))
            self._server.listen(1)
        else:
            self._server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._server.bind(("127.0.0.1", 0))
        self.port = self._server.getsockname()[1]
        self._conn: socket.socket | None = None
        self._thread = threading.Thread(target=self._run, name="fakevehicle", daemon=True)

    # ------------------------------------------------------------------ lifecycle

    @property
    def url(self) -> str:
        return f"tcpout://127.0.0.1:{self.port}"

    def start(self) -> "FakeVehicle":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        for s in (self._conn, self._server):
            if s is not None:
                s.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def lacks(self, feature: str) -> bool:
        return self.firmware < FIRMWARE_LACKS[feature]

    def other_gcs_mode(self, name: str) -> None:
        """A mode chosen by someone else (a pilot, a second GCS, the vehicle's own failsafe)."""
        self.modes_by_others.append(COPTER_MODES[name])
        self.mode = COPTER_MODES[name]
        if name != "AUTO":
            self.running_mission = False

    def got(self, name: str) -> list[dict]:
        return [m for n, m in list(self.received) if n == name]

    def commands(self, command: int) -> list[dict]:
        return [m for m in self.got("COMMAND_LONG") + self.got("COMMAND_INT") if m["command"] == command]

    # ------------------------------------------------------------------ main loop

    def _run(self) -> None:
        if self.udp_to is not None:
            return self._run_udp()
        last = time.monotonic()
        while not self._stop.is_set():
            if self._conn is None:
                if select.select([self._server], [], [], 0.02)[0]:
                    self._conn, _ = self._server.accept()
                    self._conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    self._connected_at = time.monotonic()
                    last = time.monotonic()
                    if self.fresh_on_connect and not self.armed:
                        self._fresh()
                continue
            if select.select([self._conn], [], [], 0.005)[0]:
                try:
                    data = self._conn.recv(65536)
                except OSError:
                    data = b""
                if not data:
                    self._conn.close()
                    self._conn = None
                    continue
                for msg in self.mav.parse_buffer(data) or []:
                    self._receive(msg)
            last = self._tick(last)

    def _run_udp(self) -> None:
        self._connected_at = last = time.monotonic()  # the controller forwards from the start
        while not self._stop.is_set():
            if select.select([self._server], [], [], 0.005)[0]:
                try:
                    data, addr = self._server.recvfrom(65536)
                except OSError:
                    data = b""
                if data:
                    self.peers.add(addr)
                    for msg in self.mav.parse_buffer(data) or []:
                        self._receive(msg)
            last = self._tick(last)

    def _tick(self, last: float) -> float:
        """Advance the simulation by the wall time since ``last`` (times time_scale), at most MAX_STEP_S, and send
        what is due. A thread starved for a moment (a busy 2-core machine, another thread holding the GIL) lets its
        clock fall behind, as SITL's does, rather than jump: a 0.2 s stall at 10x used to be a 2 s gap in every
        stream, which failed the analysis' telemetry_complete check of a flight that had none."""
        now = time.monotonic()
        self._advance(min((now - last) * self.time_scale, MAX_STEP_S))
        self._flush(now)
        return now

    def _advance(self, dt: float) -> None:
        self._vt += dt
        self._boot_messages()
        self._fly(dt)
        self._periodic()
        self._rerequest()

    def _flush(self, now: float) -> None:
        while self._outbox and self._outbox[0][0] <= now:
            _, _, data = heapq.heappop(self._outbox)
            try:
                if self.udp_to is not None:
                    self._server.sendto(data, self.udp_to)
                else:
                    self._conn.sendall(data)
            except OSError:
                return

    def send(self, msg, delay: float = 0.0, mav=None) -> None:
        if self.silent or (self._conn is None and self.udp_to is None):
            return
        name = msg.get_type()
        if name in MISSION_MSGS and self.rng.random() < self.drop:
            return
        mav = mav or self.mav
        if self.autopilot_silent and mav is self.mav:
            return
        data = msg.pack(mav, force_mavlink1=self.mavlink1)
        mav.seq = (mav.seq + 1) % 256
        copies = 2 if self.rng.random() < self.duplicate else 1
        for _ in range(copies):
            self._n += 1
            heapq.heappush(self._outbox, (time.monotonic() + delay, self._n, data))

    # ------------------------------------------------------------------ state helpers

    @property
    def boot_ms(self) -> int:
        return int(self._vt * 1000)

    @property
    def up_s(self) -> float:
        return time.monotonic() - self._connected_at

    @property
    def ready(self) -> bool:
        return self.up_s >= self.ekf_s

    def _boot_messages(self) -> None:
        if not self._sent_boot and self.up_s >= self.boot_s:
            self._sent_boot = True
            if not self.stock:
                self.statustext(self.banner)
            if not self.lacks("ready_text"):
                self.statustext("ArduPilot Ready")
        if not self._sent_ekf and self.up_s >= self.ekf_s:
            self._sent_ekf = True
            self.statustext("EKF3 IMU0 is using GPS")

    @property
    def banner(self) -> str:
        major, minor = self.firmware
        if self.stock:
            return "APM:Copter solo-1.5.3 (fake0001)"
        return f"ArduCopter V{major}.{minor}.0-dev (fake0001)" if self.firmware >= (4, 0) else f"APM:Copter V{major}.{minor}.4 (fake0001)"

    def _cmd_banner(self, msg) -> int:
        self.statustext(self.banner)
        return mavlink.MAV_RESULT_ACCEPTED

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.send(self.mav.statustext_encode(severity, text.encode()))

    def _due(self, key: int, hz: float) -> bool:
        if hz <= 0:
            return False
        t = self._next_send.get(key, 0.0)
        if self._vt < t:
            return False
        self._next_send[key] = max(t + 1.0 / hz, self._vt)
        return True

    def _periodic(self) -> None:
        m = mavlink
        if self._due(m.MAVLINK_MSG_ID_HEARTBEAT, 1.0):
            base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (m.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            status = m.MAV_STATE_ACTIVE if self.armed else m.MAV_STATE_STANDBY
            self.send(self.mav.heartbeat_encode(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode, status, 3))
            if self.gimbal:  # base_mode 1 (no armed bit), custom_mode 0: nothing an autopilot would say
                self.send(self.gimbal_mav.heartbeat_encode(m.MAV_TYPE_GIMBAL, m.MAV_AUTOPILOT_INVALID, 1, 0, m.MAV_STATE_ACTIVE, 3),
                          mav=self.gimbal_mav)
        if self._due(m.MAVLINK_MSG_ID_SYS_STATUS, self._rate(m.MAVLINK_MSG_ID_SYS_STATUS, 1.0)):
            sensors = m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_GPS | PREARM_BIT
            health = sensors if self.ready else sensors & ~PREARM_BIT & ~m.MAV_SYS_STATUS_SENSOR_GPS
            self.send(self.mav.sys_status_encode(sensors, sensors, health, 100, 12600, -1, -1, 0, 0, 0, 0, 0, 0))
        if self._due(m.MAVLINK_MSG_ID_GPS_RAW_INT, self._rate(m.MAVLINK_MSG_ID_GPS_RAW_INT, 2.0)):
            fix = 3 if self.ready else 1
            self.send(self.mav.gps_raw_int_encode(int(self._vt * 1e6), fix, int(self.lat * 1e7), int(self.lon * 1e7),
                                                  int((self.home[2] + self.rel_alt) * 1000), 80, 100, 0, 0, 10))
        if self._due(m.MAVLINK_MSG_ID_EKF_STATUS_REPORT, self._rate(m.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 1.0)):
            flags = EKF_GOOD if self.ready else m.EKF_ATTITUDE
            self.send(self.mav.ekf_status_report_encode(flags, 0.1, 0.1, 0.1, 0.1, 0.1))
        if self._due(m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, self._rate(m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0.0)):
            vn, ve, vd = self.vel
            self.send(self.mav.global_position_int_encode(
                self.boot_ms, int(round(self.lat * 1e7)), int(round(self.lon * 1e7)), int((self.home[2] + self.rel_alt) * 1000),
                int(round(self.rel_alt * 1000)), int(vn * 100), int(ve * 100), int(vd * 100), 0))
            if self.rates.get(mavlink.MAVLINK_MSG_ID_SIM_STATE, 0.0) > 0:
                self._send_truth()
        if self._due(m.MAVLINK_MSG_ID_MISSION_CURRENT, self._rate(m.MAVLINK_MSG_ID_MISSION_CURRENT, 0.0)):
            self.send(self.mav.mission_current_encode(self.current, len(self.missions[0])))
        if self.stream_home and not self.quiet and self.ready and self._due(m.MAVLINK_MSG_ID_HOME_POSITION, 0.5):
            self.send_home()

    def _rate(self, message_id: int, default: float) -> float:
        """The rate asked for, else ``default`` (0 for a quiet vehicle: nothing until asked)."""
        if self.quiet and message_id not in self._asked:
            return 0.0
        return self.rates.get(message_id, default)

    def _fresh(self) -> None:
        self.lat, self.lon, self.rel_alt = self.home[0], self.home[1], 0.0
        self.mode, self.current, self.running_mission = COPTER_MODES["STABILIZE"], 0, False
        self._sent_boot = self._sent_ekf = False
        self.rates.pop(mavlink.MAVLINK_MSG_ID_SIM_STATE, None)

    def _send_truth(self) -> None:
        e, n, u = self.truth_offset
        lat = self.lat + n / M_PER_DEG_LAT
        lon = self.lon + e / (M_PER_DEG_LAT * math.cos(math.radians(self.lat)))
        vn, ve, vd = self.vel
        self.send(self.mav.sim_state_encode(1, 0, 0, 0, 0, 0, 0, 0, 0, -9.8, 0, 0, 0, lat * 1e7, lon * 1e7,
                                            self.home[2] + self.rel_alt + u, 0, 0, vn, ve, vd,
                                            int(round(lat * 1e7)), int(round(lon * 1e7))))

    def send_home(self) -> None:
        lat, lon, alt = self.home
        self.send(self.mav.home_position_encode(int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 0, 0, 0,
                                                [1, 0, 0, 0], 0, 0, 0, int(self._vt * 1e6)))

    # ------------------------------------------------------------------ receiving

    def _receive(self, msg) -> None:
        name = msg.get_type()
        if name == "BAD_DATA" or self.silent or self.autopilot_silent:
            return
        if self.mavlink1 and msg.get_msgbuf()[:1] == b"\xfd":
            self.dropped_mavlink2 += 1  # a MAVLink 2 frame: SoloLink drops it
            return
        if name in MISSION_MSGS and self.rng.random() < self.drop:
            return
        self.gcs = (msg.get_srcSystem(), msg.get_srcComponent())
        self.received.append((name, msg.to_dict()))
        handler = getattr(self, f"_on_{name.lower()}", None)
        if handler is not None:
            try:
                handler(msg)
            except Exception as exc:  # a bug in the double must show in the test, not kill its thread
                self.errors.append(f"{name}: {exc!r}")

    def _ack(self, command: int, result: int) -> None:
        if self.lose_command_acks.get(command, 0) > 0:
            self.lose_command_acks[command] -= 1
            return
        self.send(self.mav.command_ack_encode(command, result, 0, 0, *self.gcs))

    def _on_command_int(self, msg) -> None:
        self._on_command_long(msg)

    def _on_command_long(self, msg) -> None:
        m = mavlink
        cmd = msg.command
        handlers = {m.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm, m.MAV_CMD_DO_SET_MODE: self._cmd_mode,
                    m.MAV_CMD_MISSION_START: self._cmd_mission_start, m.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_interval,
                    m.MAV_CMD_REQUEST_MESSAGE: self._cmd_request, m.MAV_CMD_GET_HOME_POSITION: self._cmd_home,
                    m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_capabilities, m.MAV_CMD_DO_SEND_BANNER: self._cmd_banner}
        lacking = {m.MAV_CMD_DO_SET_MODE: "do_set_mode", m.MAV_CMD_SET_MESSAGE_INTERVAL: "message_interval",
                   m.MAV_CMD_REQUEST_MESSAGE: "request_message"}
        h = None if cmd in lacking and self.lacks(lacking[cmd]) else handlers.get(cmd)
        self._ack(cmd, h(msg) if h else m.MAV_RESULT_UNSUPPORTED)

    def _cmd_arm(self, msg) -> int:
        if msg.param1 == 0:
            if self.rel_alt > 0.2 and msg.param2 != 21196:
                return mavlink.MAV_RESULT_FAILED
            self.armed = False
            self.running_mission = False
            return mavlink.MAV_RESULT_ACCEPTED
        if self.mode == COPTER_MODES["AUTO"]:  # ArduCopter: AUTO is not armable (AUTO_OPTIONS aside)
            self.statustext("Arm: Mode not armable", mavlink.MAV_SEVERITY_CRITICAL)
            return mavlink.MAV_RESULT_FAILED
        if not self.ready or self.prearm_failures > 0:
            self.prearm_failures = max(0, self.prearm_failures - 1)
            self.statustext("PreArm: EKF3 not started", mavlink.MAV_SEVERITY_CRITICAL)
            return mavlink.MAV_RESULT_FAILED
        self.armed = True
        return mavlink.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, msg) -> None:  # the old SET_MODE message: ArduPilot answers with a COMMAND_ACK for 11
        result = self._set_mode(int(msg.custom_mode))
        self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE, result)

    def _cmd_mode(self, msg) -> int:
        return self._set_mode(int(msg.param2))

    def _set_mode(self, mode: int) -> int:
        if mode == COPTER_MODES["SMART_RTL"] and self.lacks("smart_rtl"):
            return mavlink.MAV_RESULT_FAILED
        if mode not in COPTER_MODES.values():
            return mavlink.MAV_RESULT_DENIED
        if mode == COPTER_MODES["AUTO"] and not self.ready:
            self.statustext("Mode change to AUTO failed: requires position")
            return mavlink.MAV_RESULT_FAILED
        self.mode = mode
        if mode != COPTER_MODES["AUTO"]:
            self.running_mission = False
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_mission_start(self, msg) -> int:
        # ArduCopter: MISSION_START switches to AUTO and starts the mission, armed only.
        if self.refuse_start or not self.armed or len(self.missions[0]) < 2 or not self.ready:
            return mavlink.MAV_RESULT_FAILED
        if self.ignore_starts > 0:
            self.ignore_starts -= 1
            self.mode = COPTER_MODES["AUTO"]
            return mavlink.MAV_RESULT_ACCEPTED
        self.mode = COPTER_MODES["AUTO"]
        if not self.running_mission:  # ArduCopter: start_or_resume only when the mission is not running
            self.running_mission = True
            self.current = 1
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_interval(self, msg) -> int:
        interval_us = msg.param2
        if not self.honour_intervals:
            return mavlink.MAV_RESULT_ACCEPTED
        self.rates[int(msg.param1)] = 0.0 if interval_us < 0 else (1e6 / interval_us if interval_us > 0 else 4.0)
        self._asked.add(int(msg.param1))
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_home(self, msg) -> int:
        if not self.ready:
            return mavlink.MAV_RESULT_FAILED
        self.send_home()
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_capabilities(self, msg) -> int:
        major, minor = self.firmware
        number = 0 if self.stock else (major << 24) | (minor << 16) | (0 << 8) | 0
        self.send(self.mav.autopilot_version_encode(0xFFEF, number, 0, 0, 0,
                                                    b"fake0001", b"\0" * 8, b"\0" * 8, 0, 0, 1))
        return mavlink.MAV_RESULT_ACCEPTED

    def _on_request_data_stream(self, msg) -> None:  # older firmware's way to set rates
        m = mavlink
        groups = {m.MAV_DATA_STREAM_POSITION: (m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
                  m.MAV_DATA_STREAM_EXTENDED_STATUS: (m.MAVLINK_MSG_ID_MISSION_CURRENT, m.MAVLINK_MSG_ID_SYS_STATUS,
                                                      m.MAVLINK_MSG_ID_GPS_RAW_INT),
                  m.MAV_DATA_STREAM_EXTRA3: (m.MAVLINK_MSG_ID_EKF_STATUS_REPORT,)}
        if msg.start_stop:
            for mid in groups.get(msg.req_stream_id, ()):
                self.rates[mid] = float(msg.req_message_rate)
                self._asked.add(mid)

    def _on_fence_point(self, msg) -> None:  # FENCE_POINT upload (firmware without the fence mission type)
        if self.firmware >= FENCE_POINT_UNTIL:
            return
        # As ArduCopter keeps it: (int32)(lat * 1.0e7f), answered as point * 1.0e-7f (float32 all the way)
        self.fence_points[int(msg.idx)] = tuple(_f32(_f32(float(_f32(_f32(v) * _f32(1e7)).__int__())) * _f32(1e-7))
                                                for v in (msg.lat, msg.lng))
        self.params["FENCE_TOTAL"] = float(msg.count)

    def _on_fence_fetch_point(self, msg) -> None:
        if self.firmware >= FENCE_POINT_UNTIL:
            return
        idx = int(msg.idx)
        if idx in self.fence_points:
            lat, lng = self.fence_points[idx]
            self.send(self.mav.fence_point_encode(*self.gcs, idx, int(self.params["FENCE_TOTAL"]), lat, lng))

    def _cmd_request(self, msg) -> int:
        mid = int(msg.param1)
        if mid == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return self._cmd_home(msg)
        elif mid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._cmd_capabilities(msg)
        else:
            return mavlink.MAV_RESULT_UNSUPPORTED
        return mavlink.MAV_RESULT_ACCEPTED

    def _on_param_set(self, msg) -> None:
        name = msg.param_id.rstrip("\0") if isinstance(msg.param_id, str) else msg.param_id.decode().rstrip("\0")
        if name in self.params:
            self.params[name] = msg.param_value
            self.param_log.append((name, float(msg.param_value), self.armed))
        self._param_value(name)

    def _on_param_request_read(self, msg) -> None:
        name = msg.param_id.rstrip("\0") if isinstance(msg.param_id, str) else msg.param_id.decode().rstrip("\0")
        if name in self.params:
            self._param_value(name)

    def _param_value(self, name: str) -> None:
        if name in self.params:
            idx = list(self.params).index(name)
            self.send(self.mav.param_value_encode(name.encode(), self.params[name], mavlink.MAV_PARAM_TYPE_REAL32,
                                                  len(self.params), idx))

    # ------------------------------------------------------------------ mission protocol

    def _mission_ack(self, result: int, mission_type: int) -> None:
        self.send(self.mav.mission_ack_encode(*self.gcs, result, mission_type), self.delay_s)

    def _on_mission_count(self, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if not self._sent_boot:
            self.statustext("Only 0 items are supported")
            self._mission_ack(mavlink.MAV_MISSION_NO_SPACE, mtype)
            return
        if mtype == mavlink.MAV_MISSION_TYPE_FENCE and (self.refuse_fence or self.lacks("fence_mission")):
            self._mission_ack(mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if self.nack is not None:
            self._mission_ack(self.nack, mtype)
            return
        if mtype == mavlink.MAV_MISSION_TYPE_MISSION and self.mission_items_max is not None \
                and msg.count > self.mission_items_max:
            self._mission_ack(mavlink.MAV_MISSION_NO_SPACE, mtype)
            self.statustext(f"Only {self.mission_items_max} items are supported", mavlink.MAV_SEVERITY_WARNING)
            return
        if msg.count == 0:
            self.missions[mtype] = []
            self._mission_ack(mavlink.MAV_MISSION_ACCEPTED, mtype)
            return
        self.upload = Transfer(mtype, msg.count)
        self._request_next()

    def _request_next(self) -> None:
        u = self.upload
        u.last_request = self._vt
        self.send(self.mav.mission_request_int_encode(*self.gcs, len(u.items), u.mission_type), self.delay_s)

    def _rerequest(self) -> None:
        # ArduPilot re-requests a missing item, then gives up the transfer.
        u = self.upload
        if u is None or (self._vt - u.last_request) < 0.3 * self.time_scale:
            return
        u.retries += 1
        if u.retries > 20:
            self.upload = None
            return
        self._request_next()

    def _on_mission_item_int(self, msg) -> None:
        u = self.upload
        if u is None or msg.seq != len(u.items) or getattr(msg, "mission_type", 0) != u.mission_type:
            return  # a duplicate or out of order: the next request asks again
        if u.mission_type == 0 and msg.frame in FRAME_FROM_INT and self.lacks("int_frames"):
            self.upload = None  # AP_Mission before 4.1 knows only the plain frame numbers
            self._mission_ack(mavlink.MAV_MISSION_UNSUPPORTED_FRAME, u.mission_type)
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4)
        if u.mission_type == 0 and self.firmware >= (3, 6):
            # AP_Mission::sanity_check_params (3.6 on): a NaN param is INVALID_PARAMn but for param4 of the NAV
            # commands that take a position (4.7's refused DO_GIMBAL_MANAGER_PITCHYAW's NaN "no rate": issue 31)
            nan_ok = {3} if msg.command in NAN_PARAM4_OK else set()
            bad = next((k for k, v in enumerate(params) if math.isnan(v) and k not in nan_ok), None)
            if bad is not None:
                self.upload = None
                self._mission_ack(mavlink.MAV_MISSION_INVALID_PARAM1 + bad, u.mission_type)
                return
        z = msg.z
        if msg.command == mavlink.MAV_CMD_DO_MOUNT_CONTROL and self.firmware < (4, 7):
            z = 0.0  # param7 (the mount mode): 3.5.4-4.0.7's AP_Mission stores none; 4.7's answers MAVLINK_TARGETING
        u.items.append(Item(msg.seq, msg.frame, msg.command, params, msg.x, msg.y, z, u.mission_type))
        u.retries = 0
        if len(u.items) < u.count:
            self._request_next()
            return
        self.missions[u.mission_type] = u.items
        self.upload = None
        if self.lose_upload_acks > 0:
            self.lose_upload_acks -= 1
            return
        self._mission_ack(mavlink.MAV_MISSION_ACCEPTED, u.mission_type)

    def _on_mission_request_list(self, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if self.upload is not None and self.upload.mission_type == mtype:
            if self.firmware >= (4, 0):  # MissionItemProtocol: no listing while a transfer is under way
                self._mission_ack(mavlink.MAV_MISSION_DENIED, mtype)
                return
            self.upload = None  # older GCS_MAVLINK: a listing ends the transfer (waypoint_receiving = false)
        self.send(self.mav.mission_count_encode(*self.gcs, len(self.missions[mtype]), mtype), self.delay_s)

    def _on_mission_request(self, msg) -> None:
        self._on_mission_request_int(msg)

    def _on_mission_request_int(self, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        items = self.missions[mtype]
        if not 0 <= msg.seq < len(items):
            self._mission_ack(mavlink.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        it = items[msg.seq]
        frame, x, y, z = FRAME_FROM_INT.get(it.frame, it.frame), it.x, it.y, round(it.z * 100) / 100  # AP keeps cm
        if mtype == 0 and msg.seq == 0:  # ArduPilot: item 0 is always its home
            frame, x, y, z = mavlink.MAV_FRAME_GLOBAL, int(self.home[0] * 1e7), int(self.home[1] * 1e7), self.home[2]
        params = it.params
        if it.command == mavlink.MAV_CMD_NAV_LAND:  # ArduPilot keeps param4 as a direction flag: +-1 (3.5: none)
            params = (*params[:3], 0.0 if self.lacks("land_direction") else (-1.0 if params[3] < 0 else 1.0))
        if mtype == 0 and msg.seq == self.corrupt_seq:
            x += 100  # 1e-5 degrees, about a metre
        self.send(self.mav.mission_item_int_encode(*self.gcs, msg.seq, frame, it.command, int(msg.seq == self.current), 1,
                                                   *params, x, y, z, mtype), self.delay_s)

    def _on_log_request_list(self, msg) -> None:  # no logs: ArduPilot says so with one LOG_ENTRY of num_logs 0
        self.send(self.mav.log_entry_encode(0, 0, 0, 0, 0))

    def _on_mission_clear_all(self, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        self.missions[mtype] = []
        self._mission_ack(mavlink.MAV_MISSION_ACCEPTED, mtype)

    # ------------------------------------------------------------------ kinematics (test double only)

    def _fly(self, dt: float) -> None:
        if self.armed and self.auto_disarm_s is not None and self.rel_alt <= 0.0 and not self.running_mission:
            self._armed_on_ground_since = self._vt if self._armed_on_ground_since is None else self._armed_on_ground_since
            if self._vt - self._armed_on_ground_since > self.auto_disarm_s:
                self.armed = False
                self.statustext("Disarming motors")
        else:
            self._armed_on_ground_since = None
        if not self.armed or dt <= 0:
            self.vel = (0.0, 0.0, 0.0)
            return
        if self.mode in (COPTER_MODES["RTL"], COPTER_MODES["SMART_RTL"]):
            m_lon = M_PER_DEG_LAT * math.cos(math.radians(self.lat))
            if math.hypot((self.lat - self.home[0]) * M_PER_DEG_LAT, (self.lon - self.home[1]) * m_lon) > 0.05:
                self._move_to(self.home[0], self.home[1], max(self.rel_alt, 5.0), dt)
            else:
                self._descend(dt)
        elif self.mode == COPTER_MODES["LAND"]:
            self._descend(dt)
        elif self.mode == COPTER_MODES["AUTO"] and self.running_mission:
            self._step_mission(dt)
        else:
            self.vel = (0.0, 0.0, 0.0)  # LOITER, GUIDED...: hold position

    def _step_mission(self, dt: float) -> None:
        items = self.missions[0]
        if self.current >= len(items):
            self.running_mission = False
            return
        it = items[self.current]
        lat, lon = it.x / 1e7, it.y / 1e7
        c = it.command
        done = False
        if c == mavlink.MAV_CMD_NAV_TAKEOFF:
            done = self._move_to(self.lat, self.lon, it.z, dt, climb=2.5) or self.rel_alt >= it.z - self.takeoff_done_below
        elif c == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            self.speed = it.params[1] if it.params[1] > 0 else self.speed
            done = True
        elif c == mavlink.MAV_CMD_NAV_WAYPOINT:
            done = self._move_to(lat, lon, it.z, dt)
            if done and it.params[0] > 0:  # param1: hold there this many (whole) seconds, as ArduCopter
                self._hold_until = self._vt + int(it.params[0]) if self._hold_until is None else self._hold_until
                done = self._vt >= self._hold_until
                self._hold_until = None if done else self._hold_until
        elif c == mavlink.MAV_CMD_NAV_LAND:
            if self._move_to(lat, lon, self.rel_alt, dt):
                done = self._descend(dt)
        elif c == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            if self._move_to(lat, lon, it.z, dt) and not getattr(self, "_loiter_reported", False):
                self._loiter_reported = True
                self.send(self.mav.mission_item_reached_encode(self.current))
            return
        elif c == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.mode = COPTER_MODES["RTL"]
            return
        elif c == mavlink.MAV_CMD_CONDITION_YAW:
            self.yaw = it.params[0] % 360.0
            done = True
        elif c == mavlink.MAV_CMD_DO_DIGICAM_CONTROL:
            if it.x == 1:  # param5 (shooting command) 1: one photo
                self._camera_feedback()
            done = True
        else:
            done = True
        if done:
            if c not in (mavlink.MAV_CMD_DO_CHANGE_SPEED,):
                self.send(self.mav.mission_item_reached_encode(self.current))
            if self.current < len(items) - 1:
                self.current += 1
            else:  # as ArduPilot: the mission is over, MISSION_CURRENT stays on its last item
                self.running_mission = False

    def _camera_feedback(self) -> None:
        """As AP_Camera's log_picture without a feedback pin: CAMERA_FEEDBACK (img_idx and completed_captures
        counting from 1) with where the vehicle is and its attitude (level, at its heading)."""
        self.photos += 1
        self.send(self.mav.camera_feedback_encode(
            int(self._vt * 1e6), 0, 0, self.photos, int(round(self.lat * 1e7)), int(round(self.lon * 1e7)),
            self.home[2] + self.rel_alt, self.rel_alt, 0.0, 0.0, self.yaw, 0.0, mavlink.CAMERA_FEEDBACK_PHOTO, self.photos))

    def _descend(self, dt: float) -> bool:
        self.rel_alt = max(0.0, self.rel_alt - 1.0 * dt)
        self.vel = (0.0, 0.0, 1.0)
        if self.rel_alt <= 0.0:
            self.armed = False
            self.running_mission = False
            self.vel = (0.0, 0.0, 0.0)
            return True
        return False

    def _move_to(self, lat: float, lon: float, alt: float, dt: float, climb: float | None = None) -> bool:
        m_lon = M_PER_DEG_LAT * math.cos(math.radians(self.lat))
        dn, de, du = (lat - self.lat) * M_PER_DEG_LAT, (lon - self.lon) * m_lon, alt - self.rel_alt
        dist = math.sqrt(dn * dn + de * de + du * du)
        step = (climb or self.speed) * dt
        if dist <= max(step, 0.05):
            self.lat, self.lon, self.rel_alt = lat, lon, alt
            self.vel = (0.0, 0.0, 0.0)
            return True
        f = step / dist
        self.lat += dn * f / M_PER_DEG_LAT
        self.lon += de * f / m_lon
        self.rel_alt += du * f
        self.vel = (dn / dist * step / dt, de / dist * step / dt, -du / dist * step / dt)
        return False
