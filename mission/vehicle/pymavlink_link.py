"""The vehicle interface (:mod:`.link`) over pymavlink: MAVLink 1 or 2, as the vehicle speaks.

What a 3DR Solo needs: its controller relays MAVLink 1 and drops MAVLink 2 frames, which MAVSDK
cannot avoid sending. Here every frame we send has the framing of the vehicle's own heartbeats
(``wire``), goes to the locked vehicle's address alone (:class:`.transport.Transport`), and the
mission protocol (MISSION_COUNT / MISSION_REQUEST(_INT) answered with MISSION_ITEM_INT / MISSION_ACK) is run here
with a bounded number of retries. Over MAVLink 1 there is no mission_type field, so a fence can only
go up as FENCE_POINTs (:mod:`.fence`); asking for a fence transfer over MAVLink 1 is refused rather
than sent as a mission.
"""
from __future__ import annotations

import asyncio
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..items import Item
from .link import COMMAND_TIMEOUT_S, MISSION_RESULTS, RETRY_S, Link, LinkError, Lock, TransferError, command_name
from .transport import GCS_COMPID, GCS_SYSID, Transport


class PymavlinkLink(Link):
    backend = "pymavlink"

    def __init__(self, transport: Transport, lock: Lock):
        super().__init__(lock)
        self.t = self.transport = transport
        self.mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        transport.on_message = self._on_message
        self._heartbeat = asyncio.create_task(self._send_heartbeats(), name="gcs-heartbeat")

    def _on_message(self, msg) -> None:
        fields = msg.to_dict()
        fields.pop("mavpackettype", None)
        self._dispatch(msg.get_type(), fields, msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq())

    async def _send_heartbeats(self) -> None:
        """A ground station's 1 Hz HEARTBEAT (what ArduPilot's GCS failsafe and SoloLink expect), and every
        other second a TIMESYNC for the link's round-trip time."""
        n = 0
        while True:
            try:
                await self.send("HEARTBEAT", {"type": 6, "autopilot": 8, "base_mode": 0, "custom_mode": 0, "system_status": 4,
                                              "mavlink_version": 3})
                if n % 2 == 0 and self.lock.component is not None:
                    await self.timesync()
            except LinkError:
                pass
            n += 1
            await asyncio.sleep(1.0)

    async def close(self) -> None:
        self._heartbeat.cancel()
        await asyncio.gather(self._heartbeat, return_exceptions=True)
        self.t.close()

    # ------------------------------------------------------------------ sending

    async def send(self, name: str, fields: dict) -> None:
        encode = getattr(self.mav, f"{name.lower()}_encode", None)
        if encode is None:
            raise LinkError(f"sending {name}: not a MAVLink message pymavlink knows")
        args = {k: (v.encode() if isinstance(v, str) else v) for k, v in fields.items()}
        try:
            msg = encode(**args)
            data = msg.pack(self.mav, force_mavlink1=self.wire == 1)
        except Exception as exc:  # a field out of range: our bug, but one line, not a traceback
            raise LinkError(f"sending {name}: {exc}") from None
        self.mav.seq = (self.mav.seq + 1) % 256
        self.t.write(data)

    async def command(self, command: int, *params: float, timeout: float = COMMAND_TIMEOUT_S) -> int:
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        deadline = time.monotonic() + timeout
        confirmation = 0
        with self.listen("COMMAND_ACK") as q:
            for confirmation in range(256):
                await self.send("COMMAND_LONG", {**self.target, "command": command, "confirmation": confirmation,
                                                 **{f"param{i + 1}": p[i] for i in range(7)}})
                sent = time.monotonic()
                left = deadline - sent
                try:
                    async with asyncio.timeout(max(0.01, min(self.retry_s(), left))):
                        while True:
                            _, m = await q.get()
                            if int(m["command"]) == command and int(m["result"]) != 5:  # 5: IN_PROGRESS, wait on
                                self.health.request(answered=True)
                                if confirmation == 0:  # the first try's ack: a clean round trip
                                    self.health.round_trip(time.monotonic() - sent)
                                return int(m["result"])
                except TimeoutError:
                    self.health.request(answered=False)
                    if time.monotonic() >= deadline:
                        break
        raise LinkError(f"{command_name(command)}: no COMMAND_ACK from the vehicle to {confirmation + 1} tries in {timeout:g} s")

    # ------------------------------------------------------------------ mission protocol

    def _check_type(self, fence: bool, operation: str) -> int:
        if fence and self.wire == 1:
            raise TransferError(operation, "UNSUPPORTED (MAVLink 1 has no mission_type: the fence goes up as FENCE_POINTs)")
        return 1 if fence else 0

    async def upload(self, items, fence: bool = False, timeout: float = 30.0) -> None:
        """MISSION_COUNT, then each item the vehicle requests, until its MISSION_ACK. A lost count is said
        again; a lost item the vehicle asks for again itself; a lost final ACK would leave us waiting for
        nothing, so once the last item went out and the vehicle fell quiet we ask for its count
        (MISSION_REQUEST_LIST): the new count means the transfer completed (the read-back then verifies
        every item), DENIED means it is still receiving (its next request comes), another count means the
        transfer was dropped and starts again."""
        mtype = self._check_type(fence, "upload_geofence" if fence else "upload_mission")
        target = self.target
        deadline = time.monotonic() + timeout
        count_msg = {**target, "count": len(items), "mission_type": mtype}
        requested = last_sent = probing = False
        with self.listen("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT") as q:
            await self.send("MISSION_COUNT", count_msg)
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError
                try:
                    async with asyncio.timeout(min(RETRY_S, left)):
                        name, m = await q.get()
                except TimeoutError:
                    if not requested:  # the count was lost: say it again; later the vehicle re-requests
                        await self.send("MISSION_COUNT", count_msg)
                    elif last_sent:  # the last item went out and nothing came back: was its ACK lost?
                        probing = True
                        await self.send("MISSION_REQUEST_LIST", {**target, "mission_type": mtype})
                    continue
                if int(m.get("mission_type", 0)) != mtype:
                    continue
                if name == "MISSION_COUNT":
                    if not probing:
                        continue
                    if int(m["count"]) == len(items):
                        return  # complete, its ACK lost: the read-back decides
                    requested = last_sent = probing = False  # the vehicle dropped the transfer: start again
                    await self.send("MISSION_COUNT", count_msg)
                    continue
                if name == "MISSION_ACK":
                    result = int(m["type"])
                    if result == 0 and (requested or not items):
                        return
                    if probing and result == 14:  # DENIED: our probe, during a transfer still going on
                        continue
                    if result != 0:
                        raise TransferError("upload", MISSION_RESULTS.get(result, str(result)))
                    continue
                requested, probing = True, False
                seq = int(m["seq"])
                if 0 <= seq < len(items):
                    # Always MISSION_ITEM_INT: ArduPilot (3.4 on) takes it whichever request it sent, and
                    # over MAVLink 1 SITL asks with MISSION_REQUEST; a float MISSION_ITEM answer was stored
                    # to float32 precision (seen: 2e-7 degrees off, refused by the read-back).
                    await self._send_item(items[seq], target)
                    last_sent = seq == len(items) - 1

    async def _send_item(self, it: Item, target: dict) -> None:
        await self.send("MISSION_ITEM_INT", {**target, "seq": it.seq, "frame": it.frame, "command": it.command,
                                             "current": it.current, "autocontinue": it.autocontinue, "param1": it.param1,
                                             "param2": it.param2, "param3": it.param3, "param4": it.param4, "x": it.x,
                                             "y": it.y, "z": it.z, "mission_type": it.mission_type})

    async def download(self, fence: bool = False, timeout: float = 30.0) -> list:
        mtype = self._check_type(fence, "download_geofence" if fence else "download_mission")
        target = self.target
        deadline = time.monotonic() + timeout
        count = await self._ask(lambda: self.send("MISSION_REQUEST_LIST", {**target, "mission_type": mtype}),
                                "MISSION_COUNT", lambda m: int(m.get("mission_type", 0)) == mtype, deadline)
        items = []
        for seq in range(int(count["count"])):
            m = await self._ask(lambda: self.send("MISSION_REQUEST_INT", {**target, "seq": seq, "mission_type": mtype}),
                                "MISSION_ITEM_INT", lambda m: int(m["seq"]) == seq and int(m.get("mission_type", 0)) == mtype,
                                deadline)
            items.append(Item(seq=seq, frame=int(m["frame"]), command=int(m["command"]), param1=float(m["param1"]),
                              param2=float(m["param2"]), param3=float(m["param3"]), param4=float(m["param4"]), x=int(m["x"]),
                              y=int(m["y"]), z=float(m["z"]), current=int(m["current"]), autocontinue=int(m["autocontinue"]),
                              mission_type=mtype))
        await self.send("MISSION_ACK", {**target, "type": 0, "mission_type": mtype})
        return items

    async def _ask(self, request, name: str, predicate, deadline: float) -> dict:
        with self.listen(name, "MISSION_ACK") as q:
            while True:
                await request()
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError
                try:
                    async with asyncio.timeout(min(self.retry_s(), left)):
                        while True:
                            got, m = await q.get()
                            if got == "MISSION_ACK" and int(m["type"]) != 0:
                                raise TransferError("download", MISSION_RESULTS.get(int(m["type"]), str(m["type"])))
                            if got == name and predicate(m):
                                return m
                except TimeoutError:
                    continue

    async def clear_mission(self, timeout: float = 10.0) -> None:
        target = self.target
        m = await self._ask(lambda: self.send("MISSION_CLEAR_ALL", {**target, "mission_type": 0}), "MISSION_ACK",
                            lambda m: True, time.monotonic() + timeout)
        if int(m["type"]) != 0:
            raise TransferError("clear_mission", MISSION_RESULTS.get(int(m["type"]), str(m["type"])))
