"""Bytes to and from one vehicle (UDP listening or sending first, TCP), locked onto the first autopilot heard.

A UDP port that anyone may write to is how a 3DR Solo's controller delivers telemetry, and it is also
how a second vehicle, a second ground station or a stray simulator gets in. So the transport locks,
on the first HEARTBEAT from an autopilot (never autopilot INVALID: gimbals, cameras, GCSs), onto that
system id and the address its telemetry comes from; afterwards datagrams from any other address are
counted and dropped, and everything we send goes to that address alone. The framing of that
heartbeat (MAVLink 1 or 2) is what the link will speak.

:class:`Gate` puts MAVSDK behind the lock: MAVSDK listens on a private loopback port and hears only
the locked vehicle; what MAVSDK sends goes to the locked address only.
"""
from __future__ import annotations

import asyncio
import collections
import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .link import Lock, LinkError, is_autopilot_heartbeat

GCS_SYSID, GCS_COMPID = 255, 190  # MAV_COMP_ID_MISSIONPLANNER: what ground stations use
RELOCK_SILENCE_S = 5.0  # the locked address silent this long: the same vehicle may come back from a new port


def wire_of(msg) -> int:
    return 2 if msg.get_msgbuf()[:1] == b"\xfd" else 1


def parse_url(url: str) -> tuple[str, str, int]:
    """('udpin'|'udpout'|'tcpout', host, port); ValueError for anything else."""
    scheme, sep, rest = url.partition("://")
    host, colon, port = rest.rpartition(":")
    if not sep or scheme not in ("udpin", "udpout", "tcpout", "udp", "tcp") or not colon or not port.isdigit():
        raise ValueError(f"not a udpin://, udpout:// or tcpout:// URL: {url!r}")
    scheme = {"udp": "udpin", "tcp": "tcpout"}.get(scheme, scheme)
    return scheme, host or "0.0.0.0", int(port)


UDP_RCVBUF = 4 * 1024 * 1024  # asked for (the kernel caps it at net.core.rmem_max)

class Transport:
    def __init__(self, url: str):
        self.url = url
        self.kind, self.host, self.port = parse_url(url)
        self.lock: Lock | None = None
        self.locked = asyncio.Event()
        self.peer: tuple | None = None  # where we send (UDP) once locked
        self.on_message = None  # callback(pymavlink message) from the locked address
        self.on_datagram = None  # callback(bytes): the raw datagrams from the locked address (the gate)
        self.ignored: collections.Counter = collections.Counter()  # "host:port" -> datagrams dropped
        self.heard_from: collections.Counter = collections.Counter()  # before the lock: who sent what
        self._parsers: dict = {}
        self._udp = None
        self._writer = None
        self._reader_task: asyncio.Task | None = None
        self.last_rx = None
        self.reconnects = 0
        self.relocks: list[str] = []  # the same vehicle heard again from a new port of the same host
        self._probe = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)

    # ------------------------------------------------------------------ opening and closing

    async def open(self) -> "Transport":
        loop = asyncio.get_running_loop()
        try:
            if self.kind == "udpin":
                if self.host not in ("0.0.0.0", ""):
                    self.host = socket.gethostbyname(self.host)  # compared with the senders' addresses
                # Listen on every interface: HOST is the vehicle's address (filtered below), not ours.
                self._udp, _ = await loop.create_datagram_endpoint(lambda: _Udp(self), local_addr=("0.0.0.0", self.port),
                                                                   family=socket.AF_INET)
            elif self.kind == "udpout":
                self._udp, _ = await loop.create_datagram_endpoint(lambda: _Udp(self), remote_addr=(self.host, self.port))
                self.peer = (self.host, self.port)
            else:
                reader, self._writer = await asyncio.wait_for(asyncio.open_connection(self.host, self.port), 10.0)
                self._reader_task = asyncio.create_task(self._read_tcp(reader), name="tcp-reader")
            if self._udp is not None:  # a log streamed over a fast link arrives in bursts: room for them
                sock = self._udp.get_extra_info("socket")
                try:
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF)
                except OSError:
                    pass  # the system's cap stands
        except OSError as exc:
            raise LinkError(f"could not open {self.url}: {exc.strerror or exc}") from None
        except TimeoutError:
            raise LinkError(f"could not open {self.url}: no answer within 10 s") from None
        return self

    async def wait_lock(self, timeout: float) -> Lock:
        """The first autopilot heard; LinkError naming what was heard instead after ``timeout``."""
        deadline = time.monotonic() + timeout
        while not self.locked.is_set():
            if self.kind != "udpin":  # a vehicle that waits to hear from us first (SITL's UDP, udpout)
                self._write_raw(self._probe.heartbeat_encode(6, 8, 0, 0, 4, 3).pack(self._probe, force_mavlink1=True))
            left = deadline - time.monotonic()
            if left <= 0:
                heard = ", ".join(f"{k} ({v})" for k, v in self.heard_from.most_common(4))
                raise LinkError(f"no autopilot heard at {self.url} within {timeout:.0f} s"
                                + (f"; heard only: {heard}" if heard else "; nothing arrived at all"))
            try:
                await asyncio.wait_for(self.locked.wait(), min(1.0, left))
            except TimeoutError:
                pass
        return self.lock

    def close(self) -> None:
        if self._udp is not None:
            self._udp.close()
            self._udp = None
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._reader_task is not None:
            self._reader_task.cancel()
            self._reader_task = None

    # ------------------------------------------------------------------ data

    def write(self, data: bytes) -> None:
        """To the locked vehicle only; nothing before the lock."""
        if self.lock is None:
            return
        self._write_raw(data)

    def _write_raw(self, data: bytes) -> None:
        try:
            if self._udp is not None and self.peer is not None:
                self._udp.sendto(data, self.peer)
            elif self._writer is not None:
                self._writer.write(data)
        except OSError:
            pass  # a network hiccup is link loss, seen as silence

    async def _read_tcp(self, reader) -> None:
        """Read until closed; a dropped connection is dialled again every second (link loss, not the end)."""
        while True:
            try:
                data = await reader.read(65536)
            except OSError:
                data = b""
            if data:
                self.received(data, ("tcp", self.port))
                continue
            self._writer = None
            while True:
                await asyncio.sleep(1.0)
                try:
                    reader, self._writer = await asyncio.wait_for(asyncio.open_connection(self.host, self.port), 5.0)
                    self._parsers.clear()
                    self.reconnects += 1
                    break
                except (OSError, TimeoutError):
                    continue

    def received(self, data: bytes, addr) -> None:
        key = f"{addr[0]}:{addr[1]}"
        if self.lock is not None and self.kind == "udpin" and addr != self.peer and not self._relock(data, addr):
            self.ignored[key] += 1  # another sender on the port: never the vehicle we fly
            return
        parser = self._parsers.get(addr)
        if parser is None:
            parser = self._parsers[addr] = mavlink.MAVLink(None)
            parser.robust_parsing = True
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:
            return
        if self.lock is not None:
            self.last_rx = time.monotonic()
            if self.on_datagram is not None:
                self.on_datagram(data)
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                continue
            if self.lock is None:
                self.heard_from[f"{key} system {msg.get_srcSystem()}/{msg.get_srcComponent()}"] += 1
                if not self._try_lock(msg, addr):
                    continue
                if self.on_datagram is not None:
                    self.on_datagram(data)
            if self.on_message is not None:
                self.on_message(msg)

    def _relock(self, data: bytes, addr) -> bool:
        """The locked vehicle back from a new port of the same host (a relay restarted) after it fell
        silent: its own autopilot HEARTBEAT, same system id, same host; nothing else is taken."""
        if addr[0] != self.peer[0] or self.last_rx is None or time.monotonic() - self.last_rx < RELOCK_SILENCE_S:
            return False
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:
            return False
        if not any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == self.lock.sysid
                   and m.get_srcComponent() == self.lock.component and is_autopilot_heartbeat(m.to_dict()) for m in msgs):
            return False
        self.relocks.append(f"{self.peer[0]}:{self.peer[1]} -> {addr[0]}:{addr[1]}")
        self.peer = addr
        self.lock.address = f"{addr[0]}:{addr[1]}"
        return True

    def _try_lock(self, msg, addr) -> bool:
        if msg.get_type() != "HEARTBEAT" or not is_autopilot_heartbeat(msg.to_dict()):
            return False
        if self.kind == "udpin" and self.host not in ("0.0.0.0", "") and addr[0] != self.host:
            return False  # --udp HOST:PORT: only HOST is the vehicle
        self.lock = Lock(msg.get_srcSystem(), msg.get_srcComponent(),
                         None if self.kind == "tcpout" else f"{addr[0]}:{addr[1]}", wire_of(msg))
        if self.kind == "udpin":
            self.peer = addr
        self.last_rx = time.monotonic()
        self.locked.set()
        return True


class _Udp(asyncio.DatagramProtocol):
    def __init__(self, transport: Transport):
        self.t = transport

    def datagram_received(self, data, addr):
        self.t.received(data, addr)

    def error_received(self, exc):
        pass  # ICMP port unreachable and kin: the vehicle not there yet; silence tells


class Gate:
    """MAVSDK behind the transport's lock: MAVSDK listens on a private loopback port; the gate forwards
    the locked vehicle's datagrams there and MAVSDK's answers to the locked address alone."""

    def __init__(self, transport: Transport):
        self.t = transport
        self._udp = None
        self.port = None

    async def open(self) -> str:
        loop = asyncio.get_running_loop()
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.bind(("127.0.0.1", 0))
        self.port = probe.getsockname()[1]  # free now; MAVSDK binds it next
        probe.close()
        gate = self

        class _FromMavsdk(asyncio.DatagramProtocol):
            def datagram_received(self, data, addr):
                gate.t.write(data)

        self._udp, _ = await loop.create_datagram_endpoint(_FromMavsdk, local_addr=("127.0.0.1", 0))
        self.t.on_datagram = lambda data: self._udp and self._udp.sendto(data, ("127.0.0.1", self.port))
        return f"udpin://127.0.0.1:{self.port}"

    def close(self) -> None:
        self.t.on_datagram = None
        if self._udp is not None:
            self._udp.close()
            self._udp = None
        self.t.close()
