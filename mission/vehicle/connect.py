"""Open the vehicle interface: which backend, over which transport, locked onto which vehicle.

- UDP (``udpin://``, ``udpout://``; ``--udp``): our own socket (:mod:`.transport`) locks onto the first
  autopilot heard and reads the framing of its heartbeats. MAVLink 1 -> pymavlink at MAVLink 1 (MAVSDK
  cannot send MAVLink 1: a Solo's link would drop every command). MAVLink 2 -> MAVSDK behind the gate.
- TCP (``tcpout://``, SITL): MAVSDK straight on the URL, unless ``--mavlink 1`` asks for pymavlink.
- ``--mavlink 1|2`` forces the choice; forcing MAVLink 2 onto a vehicle whose heartbeats are MAVLink 1
  is refused here, in one line naming why, before anything is uploaded or armed.
"""
from __future__ import annotations

from .link import SOLO_CONTROLLER, Link, LinkError, Lock
from .transport import Gate, Transport, parse_url


def mavlink1_refusal(lock: Lock) -> str:
    return (f"the vehicle at {lock.address or 'the link'} speaks MAVLink 1 (its heartbeats are MAVLink 1 frames) and "
            "--mavlink 2 (MAVSDK) would send MAVLink 2, which a MAVLink 1 link such as a Solo's drops: nothing would "
            "reach the vehicle; use --mavlink 1, or leave --mavlink out to follow the vehicle")


async def open_link(url: str, timeout: float = 30.0, mavlink: str = "auto", solo: bool = False, say=print) -> Link:
    """The link to the first autopilot heard at ``url``; LinkError (one line) if there is none or the
    framing forced cannot reach it."""
    from .mavsdk_link import MavsdkLink
    from .pymavlink_link import PymavlinkLink

    try:
        kind, _, _ = parse_url(url)
    except ValueError:
        kind = "other"  # serial:// and the like: MAVSDK's own
    if kind == "other" or (kind == "tcpout" and mavlink != "1"):
        if mavlink == "1":
            raise LinkError(f"--mavlink 1 needs a udpin://, udpout:// or tcpout:// connection, not {url}")
        return await MavsdkLink.open(url, timeout)
    transport = await Transport(url).open()
    try:
        lock = await transport.wait_lock(timeout)
        if solo and lock.address and not lock.address.startswith(SOLO_CONTROLLER + ":"):
            say(f"WARNING: --udp solo, but the telemetry comes from {lock.address}, not the Solo's controller "
                f"{SOLO_CONTROLLER}: this may not be the Solo you mean to fly")
        if mavlink == "2" and lock.mavlink == 1:
            raise LinkError(mavlink1_refusal(lock))
        if mavlink == "1" or (mavlink == "auto" and lock.mavlink == 1):
            lock.mavlink = 1
            return PymavlinkLink(transport, lock)
        gate = Gate(transport)
        return await MavsdkLink.open(await gate.open(), timeout, gate=gate, lock=lock)
    except BaseException:
        transport.close()
        raise
