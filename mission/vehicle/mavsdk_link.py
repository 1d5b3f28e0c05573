"""The vehicle interface (:mod:`.link`) over MAVSDK (mavsdk 4.x, ``mavsdk.asyncio``): MAVLink 2 only.

Every raw MAVLink message arrives once through MavlinkDirect (as JSON) and goes to the shared
dispatch, which keeps only the locked vehicle's autopilot; commands go out as COMMAND_LONG and wait
for their COMMAND_ACK. Over UDP MAVSDK never sees the network itself: it talks to
:class:`.transport.Gate` on loopback, which has locked onto one vehicle's address and sends there
alone (MAVSDK's own udpin sends every packet to every host that ever wrote to its port).
"""
from __future__ import annotations

import asyncio
import collections
import json
import time

from ..items import Item
from .link import COMMAND_TIMEOUT_S, Link, LinkError, Lock, TransferError, command_name

_mavsdk_log: collections.deque = collections.deque(maxlen=2000)


def _settle(fut: asyncio.Future, value) -> None:
    if not fut.done():
        fut.set_result(value)


async def native_call(start, *args, timeout: float):
    """One of MAVSDK's callback-style ``*_async`` calls as a coroutine: (result, data or None).

    The blocking variants hold a worker thread until MAVSDK answers, and with a vehicle gone
    silent (or MAVSDK destroyed meanwhile) that can be never, which would hang the interpreter's
    exit. Here nothing waits but a future; TimeoutError after ``timeout`` seconds.
    """
    loop = asyncio.get_running_loop()
    fut = loop.create_future()
    token = object()
    _IN_FLIGHT.add(token)

    def done(result, *rest):  # (result, user_data) or (result, data, user_data)
        _IN_FLIGHT.discard(token)
        value = (result, rest[0] if len(rest) > 1 else None)
        try:
            loop.call_soon_threadsafe(_settle, fut, value)
        except RuntimeError:
            pass  # the loop has closed: nobody waits any more

    start(*args, done)
    return await asyncio.wait_for(fut, timeout)


# Native calls whose callback has not come back yet. Destroying MAVSDK while one is out crashes the
# process (seen: a segmentation fault in close() after a timed-out upload to a silent vehicle), so
# close() waits for them; MAVSDK always answers in the end, with its own timeout if need be.
_IN_FLIGHT: set = set()
NATIVE_DRAIN_S = 20.0


def quiet_mavsdk() -> None:
    """Keep MAVSDK's own log lines off the terminal; they are kept for mavsdk.log in the run dir."""
    from mavsdk.logging import log_subscribe

    def keep(level, message, file, line):
        _mavsdk_log.append(f"{time.strftime('%H:%M:%S')} {level.name} {message}")
        return True

    log_subscribe(keep)


def mavsdk_log_lines() -> list[str]:
    return list(_mavsdk_log)


class MavsdkLink(Link):
    backend = "mavsdk"

    def __init__(self, mavsdk, system, lock: Lock, gate=None):
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

        super().__init__(lock)
        self._mavsdk, self.system, self._gate = mavsdk, system, gate
        self.transport = None if gate is None else gate.t
        self.direct = MavlinkDirectAsync(system)
        self.mission_raw = MissionRawAsync(system)
        self._pump: asyncio.Task | None = None

    # ------------------------------------------------------------------ opening

    @classmethod
    async def open(cls, url: str, timeout: float = 30.0, gate=None, lock: Lock | None = None) -> "MavsdkLink":
        """MAVSDK on ``url`` (for UDP: the gate's loopback URL, ``gate`` given)."""
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

        quiet_mavsdk()
        mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await asyncio.wait_for(mavsdk.add_any_connection(url), timeout)
            system = await mavsdk.first_autopilot(timeout_s=timeout)
            if system is None:
                raise LinkError(f"no autopilot heard at {url} within {timeout:.0f} s")
            sysid = await system.get_system_id()
            if lock is not None and lock.sysid != sysid:
                raise LinkError(f"MAVSDK found system {sysid}, not the locked vehicle {lock.sysid}")
            link = cls(mavsdk, system, lock or Lock(sysid, mavlink=2), gate)
        except BaseException as exc:
            mavsdk.destroy()
            if isinstance(exc, asyncio.TimeoutError):
                raise LinkError(f"could not open {url} within {timeout:.0f} s") from None
            if type(exc).__name__ == "MavsdkConnectionError":
                raise LinkError(f"could not open {url}: {exc}") from None
            raise
        link._pump = asyncio.create_task(link._run_pump(), name="mavlink-pump")
        return link

    async def close(self) -> None:
        if self._pump is not None:
            self._pump.cancel()
            await asyncio.gather(self._pump, return_exceptions=True)
            self._pump = None
        deadline = time.monotonic() + NATIVE_DRAIN_S
        while _IN_FLIGHT and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        if self._gate is not None:
            self._gate.close()
        if _IN_FLIGHT:
            return  # still out: leave MAVSDK to the process's exit rather than crash it now
        for plugin in (self.direct, self.mission_raw):
            plugin.destroy()
        self._mavsdk.destroy()

    # ------------------------------------------------------------------ incoming messages

    async def _run_pump(self) -> None:
        async for msg in self.direct.subscribe_message(""):
            try:
                fields = json.loads(msg.fields_json)
            except ValueError:
                continue
            self._dispatch(msg.message_name, fields, msg.system_id, msg.component_id)

    # ------------------------------------------------------------------ outgoing commands

    async def command(self, command: int, *params: float, timeout: float = COMMAND_TIMEOUT_S) -> int:
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage

        from mavsdk.plugins.mavlink_direct import MavlinkDirectResult

        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        comp = self.lock.component or 1
        fields = {"target_system": self.sysid, "target_component": comp, "command": command, "confirmation": 0,
                  **{f"param{i + 1}": p[i] for i in range(7)}}
        msg = MavlinkMessage(message_name="COMMAND_LONG", system_id=0, component_id=0, target_system_id=self.sysid,
                             target_component_id=comp, fields_json=json.dumps(fields))
        try:
            result, ack = await native_call(self.direct._plugin.send_command_async, msg, timeout=timeout)
        except TimeoutError:
            raise LinkError(f"{command_name(command)}: no COMMAND_ACK from the vehicle within {timeout:g} s") from None
        if result != MavlinkDirectResult.SUCCESS:
            raise LinkError(f"{command_name(command)}: no COMMAND_ACK from the vehicle ({result.name})")
        return int(json.loads(ack.fields_json)["result"])

    # ------------------------------------------------------------------ mission protocol (mission_raw)

    async def _mission_op(self, name: str, *args, timeout: float):
        from mavsdk.plugins.mission_raw import MissionRawResult

        plugin = self.mission_raw._plugin
        result, data = await native_call(getattr(plugin, f"{name}_async"), *args, timeout=timeout)
        if result != MissionRawResult.SUCCESS:
            raise TransferError(name, result.name)
        return data

    async def upload(self, items, fence: bool = False, timeout: float = 30.0) -> None:
        try:
            await self._mission_op("upload_geofence" if fence else "upload_mission", to_mavsdk(items), timeout=timeout)
        except TimeoutError:
            self._cancel("cancel_mission_upload")
            raise

    async def download(self, fence: bool = False, timeout: float = 30.0) -> list:
        try:
            return from_mavsdk(await self._mission_op("download_geofence" if fence else "download_mission", timeout=timeout))
        except TimeoutError:
            self._cancel("cancel_mission_download")
            raise

    async def clear_mission(self, timeout: float = 10.0) -> None:
        await self._mission_op("clear_mission", timeout=timeout)

    def _cancel(self, name: str) -> None:
        try:
            getattr(self.mission_raw._plugin, name)()
        except Exception:
            pass  # nothing in progress any more

    async def send(self, name: str, fields: dict) -> None:
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage

        msg = MavlinkMessage(message_name=name, system_id=0, component_id=0, target_system_id=self.sysid,
                             target_component_id=self.lock.component or 1, fields_json=json.dumps(fields))
        try:
            await asyncio.wait_for(self.direct.send_message(msg), 5.0)
        except TimeoutError:
            raise LinkError(f"sending {name}: no answer from MAVSDK within 5 s") from None
        except Exception as exc:  # MavlinkDirectError and kin: a link failure like any other, not a traceback
            if isinstance(exc, (asyncio.CancelledError, LinkError)):
                raise
            raise LinkError(f"sending {name}: {exc}") from None


# MAVSDK's mission_raw items and ours: the one place MAVSDK's types meet the mission's.

def to_mavsdk(items: list[Item]):
    from mavsdk.plugins.mission_raw import MissionItem

    return [MissionItem(seq=i.seq, frame=i.frame, command=i.command, current=i.current, autocontinue=i.autocontinue,
                        param1=i.param1, param2=i.param2, param3=i.param3, param4=i.param4, x=i.x, y=i.y, z=i.z,
                        mission_type=i.mission_type) for i in items]


def from_mavsdk(items) -> list[Item]:
    return [Item(seq=m.seq, frame=m.frame, command=m.command, param1=m.param1, param2=m.param2, param3=m.param3,
                 param4=m.param4, x=m.x, y=m.y, z=m.z, current=m.current, autocontinue=m.autocontinue,
                 mission_type=m.mission_type) for m in items]
