"""A poor radio link between a vehicle and a ground station: burst loss and delay with jitter, each way.

A 3DR Solo's telemetry is Wi-Fi; at range, behind trees or beside other access points it loses frames in
bursts and its latency grows to a hundred milliseconds and more. :class:`Channel` is one direction of
such a link: a two-state Gilbert-Elliott channel (a good state that loses nothing, a bad state that loses
every frame; the mean loss and the mean burst length set the two transition probabilities) and a delay
with uniform jitter that keeps the frames' order, as one radio link does. :class:`LossyRelay` puts one
channel each way between a vehicle (SITL's TCP port, or a vehicle that sends UDP) and a ground station
listening on UDP, as the Solo's controller relays the vehicle's MAVLink to UDP 14550. It works on whole
MAVLink frames (v1 and v2), optionally forwarding only MAVLink 1 as SoloLink does, and counts what it
dropped. Every channel is seeded: the same seed drops the same frames.

Delays are given in the vehicle's time: with SITL at ``--speedup N`` the relay waits ``delay / N`` of wall
time, so that the vehicle sees the latency a real link has.

Only the standard library: the tests, the benchmark (scripts/link_benchmark.py) and a user's rehearsal at
range all run it beside SITL.
"""
from __future__ import annotations

import heapq
import random
import select
import socket
import threading
import time
from dataclasses import dataclass, field

QUEUE_S = 0.25  # a link's queue: this much (wall time at its rate) waits to go out, then SITL is paced / UDP dropped


@dataclass
class Channel:
    """One direction: Gilbert-Elliott burst loss (``loss`` in 0..1, mean ``burst`` frames per loss
    burst), then ``delay`` +- ``jitter`` seconds (vehicle time), order kept."""

    loss: float = 0.0
    burst: float = 3.0
    delay: float = 0.0
    jitter: float = 0.0
    seed: int = 0
    rate: float | None = None  # bytes a (vehicle) second the link carries; None: no limit
    sent: int = 0
    lost: int = 0
    _bad: bool = False
    _last_due: float = 0.0
    _busy_until: float = 0.0
    _rng: random.Random = field(default=None, repr=False)

    def __post_init__(self):
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {self.loss}")
        if self.burst < 1.0:
            raise ValueError(f"burst must be at least one frame, got {self.burst}")
        if self.delay < 0 or self.jitter < 0 or self.jitter > self.delay:
            raise ValueError(f"delay {self.delay} and jitter {self.jitter}: need 0 <= jitter <= delay")
        if self.rate is not None and not self.rate > 0:
            raise ValueError(f"rate must be more than 0 bytes/s, got {self.rate}")
        self._rng = random.Random(self.seed)

    @property
    def transitions(self) -> tuple[float, float]:
        """(good -> bad, bad -> good) per frame: a burst lasts 1/r frames on average, and the share of
        frames in the bad state, p / (p + r), is the loss."""
        r = 1.0 / self.burst
        return (self.loss * r / (1.0 - self.loss) if self.loss else 0.0), r

    def passes(self) -> bool:
        """One frame through the loss process: True if it gets through."""
        p, r = self.transitions
        self._bad = (self._rng.random() >= r) if self._bad else (self._rng.random() < p)
        self.sent += 1
        if self._bad:
            self.lost += 1
        return not self._bad

    def due(self, now: float, time_scale: float = 1.0, size: int = 0) -> float:
        """The wall time a frame of ``size`` bytes sent at ``now`` arrives: after the frames before it have
        gone out at ``rate``, then the delay; never before the one sent before it."""
        if self.rate is not None:
            self._busy_until = max(self._busy_until, now) + size / (self.rate * time_scale)
            now = self._busy_until
        d = self.delay + (self._rng.uniform(-self.jitter, self.jitter) if self.jitter else 0.0)
        self._last_due = max(self._last_due, now + d / time_scale)
        return self._last_due

    def backlog_s(self, now: float) -> float:
        """Wall seconds of frames waiting to go out at ``rate`` (a link's queue)."""
        return max(0.0, self._busy_until - now)

    def to_dict(self) -> dict:
        return {"loss": self.loss, "burst": self.burst, "delay_s": self.delay, "jitter_s": self.jitter, "seed": self.seed,
                "rate_B_s": self.rate, "frames": self.sent, "lost": self.lost}


def split_frames(buf: bytearray) -> list[tuple[int, bytes]]:
    """Complete MAVLink frames from the front of ``buf`` as (version, bytes); consumes them (and junk).
    One pass and one deletion: a relay at a megabyte a second must not copy its buffer per frame."""
    out, at, size = [], 0, len(buf)
    while at < size:
        if buf[at] not in (0xFE, 0xFD):
            nxt = [i for i in (buf.find(b"\xfe", at), buf.find(b"\xfd", at)) if i >= 0]
            if not nxt:
                at = size
                break
            at = min(nxt)
        if size - at < 3:
            break
        n = buf[at + 1] + 8 if buf[at] == 0xFE else buf[at + 1] + 12 + (13 if buf[at + 2] & 0x01 else 0)
        if size - at < n:
            break
        out.append((1 if buf[at] == 0xFE else 2, bytes(buf[at:at + n])))
        at += n
    del buf[:at]
    return out


class LossyRelay:
    """A vehicle on one side, a ground station on UDP on the other, a :class:`Channel` each way.

    The vehicle side is either SITL's TCP port (``tcp_port``: the relay is its client) or UDP
    (``udp=True``: the relay binds ``vehicle_port``, the vehicle sends there and is answered at the
    address it sent from). The ground station's side sends every frame to ``127.0.0.1:gcs_port`` from
    the relay's own UDP port (``port``) and takes what comes back there. ``mavlink1_only`` drops MAVLink 2
    frames both ways (counted), as the Solo's controller does. ``cut`` drops everything (a link cut).
    """

    def __init__(self, gcs_port: int, down: Channel | None = None, up: Channel | None = None, *,
                 tcp_port: int | None = None, udp: bool = False, time_scale: float = 1.0, mavlink1_only: bool = False,
                 host: str = "127.0.0.1"):
        if (tcp_port is None) == (not udp):
            raise ValueError("LossyRelay: give tcp_port (SITL) or udp=True, not both")
        self.down, self.up = down or Channel(), up or Channel(seed=1)  # down: vehicle -> GCS
        self.gcs = (host, gcs_port)
        self.time_scale, self.mavlink1_only = time_scale, mavlink1_only
        self.cut = False
        self.to_gcs = self.to_vehicle = 0
        self.dropped_v2_from_vehicle = self.dropped_v2_from_gcs = 0
        self.queue_drops = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._queue: list = []  # (due, n, "gcs"|"vehicle", frame)
        self._n = 0
        self._vehicle_addr = None
        if udp:
            self._vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._vehicle.bind((host, 0))
            self._tcp = None
        else:
            self._tcp = self._vehicle = socket.create_connection((host, tcp_port), timeout=10)
            self._tcp.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.bind((host, 0))
        self._thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        """The relay's UDP port facing the ground station (where its frames come from)."""
        return self._udp.getsockname()[1]

    @property
    def vehicle_port(self) -> int:
        """Where a UDP vehicle sends (``udp=True``)."""
        return self._vehicle.getsockname()[1]

    def stats(self) -> dict:
        return {"vehicle_to_gcs": self.down.to_dict(), "gcs_to_vehicle": self.up.to_dict(),
                "dropped_mavlink2": {"from_vehicle": self.dropped_v2_from_vehicle, "from_gcs": self.dropped_v2_from_gcs},
                "queue_drops": self.queue_drops}

    def _run(self) -> None:
        from_vehicle, from_gcs = bytearray(), bytearray()
        while not self._stop.is_set():
            wait = 0.05 if not self._queue else max(0.0, min(0.05, self._queue[0][0] - time.monotonic()))
            # A full link queue: SITL's TCP is left unread, so that it paces itself as on a real link of that rate.
            full = self._tcp is not None and self.down.backlog_s(time.monotonic()) > QUEUE_S
            ready, _, _ = select.select([self._udp] if full else [self._vehicle, self._udp], [], [], wait)
            now = time.monotonic()
            if self._vehicle in ready:
                if self._tcp is not None:
                    data = self._tcp.recv(8192)  # a little at a time: the link's queue stays near QUEUE_S
                    if not data:
                        return
                else:
                    data, self._vehicle_addr = self._vehicle.recvfrom(65536)
                from_vehicle.extend(data)
                self._enqueue(from_vehicle, self.down, "gcs", now)
            if self._udp in ready:
                data, _ = self._udp.recvfrom(65536)
                from_gcs.extend(data)
                self._enqueue(from_gcs, self.up, "vehicle", now)
            self._deliver(time.monotonic())

    def _enqueue(self, buf: bytearray, channel: Channel, to: str, now: float) -> None:
        for version, frame in split_frames(buf):
            if self.mavlink1_only and version != 1:
                if to == "gcs":
                    self.dropped_v2_from_vehicle += 1
                else:
                    self.dropped_v2_from_gcs += 1
                continue
            if channel.backlog_s(now) > QUEUE_S and not (to == "gcs" and self._tcp is not None):
                self.queue_drops += 1  # a UDP sender faster than the link: its queue overflows (SITL's TCP is paced)
                continue
            if self.cut or not channel.passes():
                continue
            self._n += 1
            heapq.heappush(self._queue, (channel.due(now, self.time_scale, len(frame)), self._n, to, frame))

    def _deliver(self, now: float) -> None:
        while self._queue and self._queue[0][0] <= now:
            _, _, to, frame = heapq.heappop(self._queue)
            try:
                if to == "gcs":
                    self._udp.sendto(frame, self.gcs)
                    self.to_gcs += 1
                else:
                    self._to_vehicle(frame)
                    self.to_vehicle += 1
            except OSError:
                pass  # the GCS not listening yet: a lost datagram, as on a radio

    def _to_vehicle(self, frame: bytes) -> None:
        if self._tcp is not None:
            with self._lock:
                self._tcp.sendall(frame)
        elif self._vehicle_addr is not None:
            self._vehicle.sendto(frame, self._vehicle_addr)

    def inject(self, frame: bytes) -> None:
        """A frame straight into the vehicle's stream (a second client on the vehicle's side: no loss)."""
        self._to_vehicle(frame)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        for s in {self._vehicle, self._udp}:
            s.close()

    def __enter__(self) -> "LossyRelay":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
