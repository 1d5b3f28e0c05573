"""A SoloLink stand-in for the SITL tests: ArduCopter SITL whose SERIAL0 speaks MAVLink 1, behind a relay
on loopback that forwards only MAVLink 1 frames, as a 3DR Solo's controller forwards the vehicle's
telemetry to UDP 14550 (and drops what is framed as MAVLink 2).

The relay is a TCP client of SITL's SERIAL0 and sends every MAVLink 1 frame it reads to
127.0.0.1:DEST from its own UDP port; frames that come back to that port go into SITL's TCP
stream if they are MAVLink 1, and are counted and dropped if not. ``cut`` drops everything both ways
(a link cut); ``inject`` writes a frame into SITL's stream as a second MAVLink client would. The relay is
sitl.linkloss.LossyRelay: ``down`` and ``up`` channels give it the burst loss and latency of a Solo at range.

SITL runs with the firmware's OWN default parameters, as a user's vehicle has its own: ArduPilot's
Tools/autotest/default_params/copter.parm of the tree the binary was built in (found from the binary's
path, TREE/build/sitl/bin/arducopter), not the project's copter-mstlbo.parm, whose stream rates once hid
that old firmware streams nothing until asked. A binary with no tree beside it (a downloaded one) gets
the project's file, and ``relay.params`` says which. The faults a test injects are named as each
generation names them (``gps_off``, ``low_battery``).
"""
from __future__ import annotations

import contextlib
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.linkloss import Channel, LossyRelay

SOLO_PARM = "SERIAL0_PROTOCOL 1\n"  # MAVLink 1 on SITL's first port, as CubeSolo's SERIAL1 is


class SoloLinkRelay(LossyRelay):
    """SITL's TCP port to UDP ``dest_port``, MAVLink 1 only; ``down`` / ``up`` make the link lossy and latent
    (sitl.linkloss.Channel, delays in vehicle time: ``time_scale`` is SITL's speed-up)."""

    def __init__(self, sitl_port: int, dest_port: int = 14550, down: Channel | None = None, up: Channel | None = None,
                 time_scale: float = 1.0):
        super().__init__(dest_port, down, up, tcp_port=sitl_port, time_scale=time_scale, mavlink1_only=True)
        self.dest = self.gcs
        self._second = mavlink.MAVLink(None, srcSystem=200, srcComponent=190)  # a second GCS

    def inject(self, msg) -> None:
        """A message from a second MAVLink client (system 200) straight into the vehicle's stream."""
        data = msg.pack(self._second, force_mavlink1=True)
        self._second.seq = (self._second.seq + 1) % 256
        super().inject(data)

    def set_param(self, name: str, value: float) -> None:
        self.inject(self._second.param_set_encode(1, 1, name.encode(), float(value), mavlink.MAV_PARAM_TYPE_REAL32))

    def set_mode(self, custom_mode: int) -> None:
        """MAV_CMD_DO_SET_MODE; the SET_MODE message before 3.6, which has no such command."""
        if version_of(self.sitl.binary) < (3, 6):
            self.inject(self._second.set_mode_encode(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode))
            return
        self.inject(self._second.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, custom_mode, 0, 0, 0, 0, 0))


def cut_for(seconds: float):
    """An action for test_solo_sitl.fly: the relay drops everything, both ways, for SECONDS of wall time."""
    def cut(relay) -> None:
        relay.cut = True
        try:
            time.sleep(seconds)
        finally:
            relay.cut = False
    return cut


def own_defaults(binary) -> Path | None:
    """The copter.parm of the ArduPilot tree ``binary`` was built in (TREE/build/sitl/bin/arducopter)."""
    path = Path(binary).resolve()
    if len(path.parents) < 4:
        return None
    parm = path.parents[3] / "Tools" / "autotest" / "default_params" / "copter.parm"
    return parm if parm.is_file() else None


def version_of(binary) -> tuple:
    from sitl.generations import binary_version

    return binary_version(binary) or (99, 0, 0)  # no banner found: take it as today's


def gps_off(binary) -> tuple[str, float]:
    """The parameter that cuts the simulated GPS: SIM_GPS1_ENABLE 0 from 4.7, SIM_GPS_DISABLE 1 before."""
    return ("SIM_GPS1_ENABLE", 0) if version_of(binary) >= (4, 7) else ("SIM_GPS_DISABLE", 1)


def low_battery(binary, volts: float = 13.5) -> list[tuple[str, float]]:
    """A low-battery failsafe that returns home (RTL), at ``volts`` (above the simulated battery's):
    BATT_FS_LOW_ACT / BATT_LOW_TIMER / BATT_LOW_VOLT from 3.6, FS_BATT_ENABLE / FS_BATT_VOLTAGE in 3.5."""
    if version_of(binary) >= (3, 6):
        return [("BATT_FS_LOW_ACT", 2), ("BATT_LOW_TIMER", 1), ("BATT_LOW_VOLT", volts)]
    return [("FS_BATT_ENABLE", 2), ("FS_BATT_VOLTAGE", volts)]


@contextlib.contextmanager
def solo_stand_in(binary, workdir: Path, instance: int, home, dest_port: int = 14550, speedup: float = 5.0,
                  down: Channel | None = None, up: Channel | None = None):
    """SITL (SERIAL0 MAVLink 1) at ``home`` behind a :class:`SoloLinkRelay` (lossy and latent with ``down`` /
    ``up``: vehicle to GCS and back, delays in vehicle time); both stopped on exit."""
    from sitl import SitlProcess
    from sitl.process import default_params

    workdir.mkdir(parents=True, exist_ok=True)
    parm = workdir / "solo-link.parm"
    parm.write_text(SOLO_PARM)
    defaults = own_defaults(binary) or default_params()
    proc = SitlProcess(binary, home=(home[0], home[1], 0.0, 0.0), instance=instance, speedup=speedup,
                       workdir=workdir / "sitl", params=[defaults, parm])
    proc.start()
    relay = None
    try:
        deadline = time.monotonic() + 20
        while relay is None:
            try:
                relay = SoloLinkRelay(proc.port, dest_port, down, up, time_scale=speedup)
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        relay.sitl, relay.params = proc, defaults
        yield relay
    finally:
        if relay is not None:
            relay.close()
        proc.stop()
