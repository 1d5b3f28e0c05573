"""Is the vehicle ready to take a mission and fly it? Judged from its raw messages.

Not from ``telemetry.health().is_global_position_ok``: on ArduCopter that stays false for a whole
GPS mission. The signals used are the ones ArduPilot itself gives: a 3D GPS fix (GPS_RAW_INT), the
EKF using GPS (the status text "EKF3 IMU0 is using GPS", or EKF_STATUS_REPORT with absolute
horizontal and vertical position), a home (HOME_POSITION), pre-arm checks passing (SYS_STATUS's
MAV_SYS_STATUS_PREARM_CHECK health bit) and, for a vehicle that is booting, "ArduPilot Ready"
(uploads before it are refused). A vehicle that sends none of those streams unasked (ArduCopter
3.x and 4.0 with their own default parameters send only HEARTBEAT and STATUSTEXT) is asked for them:
SET_MESSAGE_INTERVAL, else REQUEST_DATA_STREAM (:meth:`.link.Link.stream`).
"""
from __future__ import annotations

import asyncio
import re
import time
from dataclasses import dataclass

from .firmware import Firmware, from_text, from_version_number
from .link import (MSG_AUTOPILOT_VERSION, MSG_EKF_STATUS_REPORT, MSG_GPS_RAW_INT, MSG_HOME_POSITION, MSG_SYS_STATUS, Link,
                   LinkError)

PREARM_CHECK = 0x10000000  # MAV_SYS_STATUS_PREARM_CHECK
EKF_POS_HORIZ_ABS, EKF_POS_VERT_ABS = 16, 32
GPS_FIX_3D = 3
EKF_TEXT = re.compile(r"EKF\d IMU\d is using GPS")
VERSION_TEXT = re.compile(r"\b(ArduCopter|APM:Copter|ArduPlane|ArduRover|ArduSub|Rover|Blimp)\s+(V\S+|solo-\d\S*)(\s+\([0-9a-f]+\))?")
MAV_CMD_DO_SEND_BANNER = 42428
FW_TYPES = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}
ASK_EVERY_S = 2.0
# The streams readiness is judged from, and the rate asked where one has not been heard for STREAM_GRACE_S:
# ArduCopter 3.x and 4.0 with their own defaults send only HEARTBEAT and STATUSTEXT until asked. (2 Hz,
# copter-mstlbo.parm's own rates: a vehicle that streams them already is never asked.)
READINESS_STREAMS = {"SYS_STATUS": MSG_SYS_STATUS, "GPS_RAW_INT": MSG_GPS_RAW_INT, "EKF_STATUS_REPORT": MSG_EKF_STATUS_REPORT}
READINESS_STREAM_HZ = 2.0
STREAM_GRACE_S = 3.0
STREAMS_AGAIN_S = 5.0  # asked again while still silent (a request lost, or sent while the vehicle booted)


class ReadinessError(Exception):
    """The vehicle did not become ready in time; the message says what was missing."""


@dataclass
class Readiness:
    heartbeat: bool = False
    gps_3d: bool = False
    ekf_gps: bool = False
    home: tuple[float, float, float] | None = None  # lat, lon deg; alt m AMSL
    prearm: bool = False
    prearm_reported: bool = False  # whether SYS_STATUS carries the pre-arm bit at all
    booted: bool = False  # "ArduPilot Ready" seen
    version_text: str | None = None
    version: str | None = None  # from AUTOPILOT_VERSION
    version_number: int = 0  # AUTOPILOT_VERSION's flight_sw_version
    version_seen: bool = False  # an AUTOPILOT_VERSION came (3DR's stock firmware sends one with version 0)

    def missing(self, need_boot: bool) -> list[str]:
        gaps = [("heartbeat", self.heartbeat), ("3D GPS fix", self.gps_3d), ("EKF using GPS", self.ekf_gps),
                ("home position", self.home is not None), ("pre-arm checks passing", self.prearm or not self.prearm_reported)]
        if need_boot:
            gaps.insert(1, ("'ArduPilot Ready'", self.booted or self.main_loop_ran))
        return [name for name, ok in gaps if not ok]

    @property
    def main_loop_ran(self) -> bool:
        """What "ArduPilot Ready" says, from facts that can be asked for again: it is sent once, at the end
        of AP_Vehicle::setup(), and a tool that listens later (SITL at --speedup 50 boots in a blink) never
        hears it. The EKF using GPS, a home and pre-arm checks reported passing only come from the main
        loop's tasks, which run after setup() has returned: all three, and the boot is done."""
        return self.ekf_gps and self.home is not None and self.prearm and self.prearm_reported

    @property
    def firmware(self) -> Firmware | None:
        return from_version_number(self.version_number) or (from_text(self.version_text) if self.version_text else None)

    @property
    def autopilot(self) -> str | None:
        return self.version_text or self.version

    def update(self, name: str, m: dict) -> None:
        if name == "HEARTBEAT":
            self.heartbeat = True
        elif name == "GPS_RAW_INT":
            self.gps_3d = int(m.get("fix_type", 0)) >= GPS_FIX_3D
        elif name == "EKF_STATUS_REPORT":
            flags = int(m.get("flags", 0))
            self.ekf_gps = self.ekf_gps or (flags & EKF_POS_HORIZ_ABS and flags & EKF_POS_VERT_ABS)
        elif name == "SYS_STATUS":
            present = int(m.get("onboard_control_sensors_present", 0))
            self.prearm_reported = bool(present & PREARM_CHECK)
            self.prearm = bool(int(m.get("onboard_control_sensors_health", 0)) & PREARM_CHECK)
        elif name == "HOME_POSITION":
            self.home = (m["latitude"] / 1e7, m["longitude"] / 1e7, m["altitude"] / 1000.0)
        elif name == "AUTOPILOT_VERSION":
            self.version_seen = True
            self.version_number = int(m.get("flight_sw_version", 0))
            self.version = decode_version(self.version_number, m.get("flight_custom_version") or [])
        elif name == "STATUSTEXT":
            self.text(str(m.get("text", "")))

    def text(self, text: str) -> None:
        if "ArduPilot Ready" in text:
            self.booted = True
        if EKF_TEXT.search(text):
            self.ekf_gps = True
        match = VERSION_TEXT.search(text)
        if match and self.version_text is None:
            self.version_text = match.group(0)


def decode_version(v: int, custom=()) -> str | None:
    """AUTOPILOT_VERSION: flight_sw_version is major, minor, patch, release type, a byte each;
    ArduPilot puts its git hash in flight_custom_version (8 characters)."""
    if v == 0:
        return None
    kind = FW_TYPES.get(v & 0xFF, f"type {v & 0xFF}")
    text = f"{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}-{kind}"
    git = bytes(int(c) & 0xFF for c in custom).split(b"\0")[0].decode("ascii", "replace")
    return f"{text} ({git})" if git.strip() else text


WATCHED = ("HEARTBEAT", "GPS_RAW_INT", "EKF_STATUS_REPORT", "SYS_STATUS", "HOME_POSITION", "AUTOPILOT_VERSION", "STATUSTEXT")


async def wait_ready(link: Link, timeout: float = 120.0, need_boot: bool = False, say=print) -> Readiness:
    """Wait until the vehicle is ready (see the module docstring); ReadinessError after ``timeout``."""
    state = Readiness()
    for _, text in list(link.heard.texts):  # what it said before we started listening
        state.text(text)
    for name in WATCHED:
        if name in link.heard.latest and name != "STATUSTEXT":
            state.update(name, link.heard.latest[name])
    started = time.monotonic()
    deadline = started + timeout
    last_gaps = None
    with link.listen(*WATCHED) as q:
        next_ask, next_streams, streams_said = 0.0, started + STREAM_GRACE_S, False
        while gaps := state.missing(need_boot and not (state.firmware and state.firmware.lacks("ready_text"))):
            link.firmware = state.firmware or link.firmware  # which fallbacks the requests below use
            now = time.monotonic()
            if now >= deadline:
                raise ReadinessError(f"vehicle not ready after {timeout:.0f} s: no " + ", no ".join(gaps))
            if gaps != last_gaps:
                say(f"waiting for the vehicle: {', '.join(gaps)}")
                last_gaps = gaps
            if now >= next_ask:
                next_ask = now + ASK_EVERY_S
                await _ask(link, state)
            if now >= next_streams:
                next_streams = now + STREAMS_AGAIN_S
                streams_said = await _ask_streams(link, say if not streams_said else None) or streams_said
            await _next(q, state, min(0.5, max(0.01, deadline - now)))
        if state.autopilot is None:  # nice to have for run.json; worth a short wait, no more
            await _ask(link, state)
            end = time.monotonic() + 3.0
            while state.autopilot is None and time.monotonic() < end:
                await _next(q, state, 0.5)
    link.firmware = state.firmware or link.firmware
    return state


async def _next(q: asyncio.Queue, state: Readiness, timeout: float) -> None:
    try:
        async with asyncio.timeout(timeout):
            name, m = await q.get()
    except TimeoutError:
        return
    state.update(name, m)


async def _ask_streams(link: Link, say) -> bool:
    """Ask for the readiness streams not heard at all since the link opened; whether any was asked for."""
    silent = [name for name in READINESS_STREAMS if name not in link.heard.latest]
    if not silent:
        return False
    if say is not None:
        say(f"the vehicle sends no {', '.join(silent)} unasked: asking for {READINESS_STREAM_HZ:g} Hz")
    for name in silent:
        try:
            await link.stream(READINESS_STREAMS[name], READINESS_STREAM_HZ)
        except LinkError:
            pass  # asked again; readiness times out naming what never came
    return True


async def _ask(link: Link, state: Readiness) -> None:
    """Ask for the messages ArduPilot only sends on request (or rarely)."""
    wants = []
    if state.home is None and state.ekf_gps:
        wants.append(MSG_HOME_POSITION)
    if state.version is None:
        wants.append(MSG_AUTOPILOT_VERSION)
    if state.version_seen and state.firmware is None:  # no version number: the banner names the firmware
        try:
            await link.command(MAV_CMD_DO_SEND_BANNER)
        except LinkError:
            pass
    for mid in wants:
        try:
            await link.request_message(mid)
        except LinkError:
            pass  # asked again on the next round
