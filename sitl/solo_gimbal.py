"""The Solo's MAVLink gimbal simulation (SITL's ``--gimbal``) wired to its vehicle through a relay of ours, with the
one gimbal parameter the simulation lacks (issue 31; ``plan-and-fly --sitl --sitl-gimbal mavlink``).

Why a relay. The simulated gimbal (libraries/SITL/SIM_Gimbal.cpp on 3.5.4, 3.6.12 and 4.0.7, SIM_SoloGimbal.cpp on
V4.7.0-dev) is a TCP client of 127.0.0.1:5762, hard-coded, and its parameter table starts every value at 0, GMB_K_RATE
included. ArduPilot's SoloGimbal driver (AP_Mount/SoloGimbal.cpp, ``SoloGimbal::get_mode``, the same on every
generation read) stays in GIMBAL_MODE_IDLE while the gimbal's GMB_K_RATE is 0 and then sends no GIMBAL_CONTROL at
all: the simulated gimbal never moves (flown on 4.0.7 without the relay: 17 photos, the joints' elevation 0 whatever
the mission asked, the azimuth joint turning against every yaw of the vehicle, pointing errors up to 179.6 degrees).
The real gimbal's firmware holds GMB_K_RATE 2.0 (its volatile default). ArduPilot never sets it and, from 4.0, keeps
the gimbal's port private (no GCS message is routed to it), so the value is set on the wire: the relay listens on
127.0.0.1:5762 for the gimbal, SITL's SERIAL1 (the port the gimbal would otherwise reach) is made a TCP client of the
relay's second port (``--uartC tcpclient:...`` before 4.5, ``--serial1 tcpclient:...`` from 4.5: V4.7.0-dev refuses
``--uartC``), every byte is passed on unchanged both ways, and once the vehicle's first HEARTBEAT has reached the
gimbal (the simulation answers nothing before) the relay sends the gimbal one PARAM_SET GMB_K_RATE 2.0, again with
each vehicle HEARTBEAT until the gimbal's PARAM_VALUE of it passes back to the vehicle (which reads it as the real
gimbal's: SoloGimbal_Parameters::handle_param_value, and logs it as a PARM record).

Where the simulation has no parameter protocol at all (3.5.4 and 3.6.12's SIM_Gimbal.cpp handle HEARTBEAT and
GIMBAL_CONTROL only: no PARAM_REQUEST_LIST, no PARAM_SET), ArduPilot's driver never finishes reading the gimbal's
parameters and never gets past initialising (probed on 3.5.4 through this relay, 125 s of simulated time: 15,613
PARAM_SET GMB_MAX_TORQUE from the vehicle, unanswered, no GMB1 in the log). There the relay answers for the
gimbal (``serve_params``), as its firmware would: the 18 parameters the driver tracks (SoloGimbal_Parameters.h,
the names and zeros of 4.0.7's simulated table, GMB_K_RATE 2.0), a PARAM_VALUE for each on PARAM_REQUEST_LIST,
for one on PARAM_REQUEST_READ, the new value echoed on PARAM_SET, each from component 154 and written into the
gimbal's stream to the vehicle where a chunk ends on a frame's end. The gimbal's motion stays the simulation's.

The port: 5762 is SITL instance 0's SERIAL1 (5760 + 10 * I + 2), so the relay needs instance 0 unused, and only one
such flight can run on a machine at a time; whoever starts one claims instance 0 (sitl/slots.py), wherever its own
SITL runs (mission/cli/flight.py).
"""
from __future__ import annotations

import selectors
import socket
import sys
import threading
import time
from pathlib import Path

from .process import BASE_PORT

GIMBAL_PORT = 5762  # SIM_Gimbal / SIM_SoloGimbal's target_port, on 127.0.0.1
GIMBAL_INSTANCE = 0  # the SITL instance whose SERIAL1 is GIMBAL_PORT
K_RATE = 2.0  # the Solo gimbal firmware's own GMB_K_RATE (its volatile default, k_rate = 2.0)
GIMBAL_COMPONENT = 154  # MAV_COMP_ID_GIMBAL
GCS_SYSTEM, GCS_COMPONENT = 255, 190
assert BASE_PORT + 10 * GIMBAL_INSTANCE + 2 == GIMBAL_PORT
# the parameters ArduPilot's SoloGimbal driver tracks (AP_Mount/SoloGimbal_Parameters.h, gmb_param_t, in order)
GIMBAL_PARAMS = ("GMB_OFF_ACC_X", "GMB_OFF_ACC_Y", "GMB_OFF_ACC_Z", "GMB_GN_ACC_X", "GMB_GN_ACC_Y", "GMB_GN_ACC_Z",
                 "GMB_OFF_GYRO_X", "GMB_OFF_GYRO_Y", "GMB_OFF_GYRO_Z", "GMB_OFF_JNT_X", "GMB_OFF_JNT_Y", "GMB_OFF_JNT_Z",
                 "GMB_K_RATE", "GMB_POS_HOLD", "GMB_MAX_TORQUE", "GMB_SND_TORQUE", "GMB_SYSID", "GMB_FLASH")


def serves_params(version: tuple | None) -> bool:
    """Whether the relay must answer the gimbal's parameters: the simulation before 4.0 has no parameter protocol
    (3.5.4 and 3.6.12 read; 4.0.7's and V4.7.0-dev's answer themselves)."""
    return version is not None and tuple(version[:2]) < (4, 0)


def serial1_args(version: tuple | None, port: int) -> list[str]:
    """SITL's arguments that make its SERIAL1 a TCP client of 127.0.0.1:``port`` (the relay's vehicle side)."""
    v = (99, 0) if version is None else tuple(version[:2])
    flag = "--serial1" if v >= (4, 5) else "--uartC"
    return [flag, f"tcpclient:127.0.0.1:{port}"]


def _mavlink():
    from pymavlink.dialects.v20 import ardupilotmega

    return ardupilotmega


class GimbalRelay:
    """The relay (module docstring): :meth:`start` binds both ports (raises OSError where 5762 is taken), serves them
    on a daemon thread until :meth:`stop`. :attr:`vehicle_port` is the port SITL's SERIAL1 connects to;
    :meth:`report` says what passed."""

    def __init__(self, gimbal_port: int = GIMBAL_PORT, k_rate: float = K_RATE, serve_params: bool = False):
        self.gimbal_port, self.k_rate, self.serve_params = gimbal_port, float(k_rate), bool(serve_params)
        self.params = {name: (self.k_rate if name == "GMB_K_RATE" else 0.0) for name in GIMBAL_PARAMS}
        self._to_vehicle_queue = bytearray()  # our PARAM_VALUEs, until the gimbal's stream is at a frame's end
        self._gimbal_listen = self._vehicle_listen = None
        self._gimbal = self._vehicle = None
        self._pending = {"gimbal": bytearray(), "vehicle": bytearray()}  # bytes for a side not yet connected
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()
        self.counts = {"to_gimbal": 0, "to_vehicle": 0, "param_sets": 0, "param_values_served": 0}
        self.events: dict[str, float] = {}
        self.k_rate_echoed: float | None = None
        m = _mavlink()
        self._to_gimbal_parser = m.MAVLink(None)
        self._to_vehicle_parser = m.MAVLink(None)
        for p in (self._to_gimbal_parser, self._to_vehicle_parser):
            p.robust_parsing = True  # bytes that are not a frame are skipped, never raised on
        self._encoder = m.MAVLink(None, srcSystem=GCS_SYSTEM, srcComponent=GCS_COMPONENT)
        self._as_gimbal = m.MAVLink(None, srcSystem=1, srcComponent=GIMBAL_COMPONENT)

    vehicle_port: int | None = None  # set by start(), as gimbal_port_bound (gimbal_port, or the kernel's for 0)
    gimbal_port_bound: int | None = None

    def start(self) -> "GimbalRelay":
        g = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        g.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as SITL binds: a closed run's TIME_WAIT is no owner
        try:
            g.bind(("127.0.0.1", self.gimbal_port))
        except OSError:
            g.close()
            raise
        g.listen(1)
        v = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        v.bind(("127.0.0.1", 0))  # an ephemeral port: the kernel's, nobody else's
        v.listen(1)
        self._gimbal_listen, self._vehicle_listen = g, v
        self.gimbal_port_bound, self.vehicle_port = g.getsockname()[1], v.getsockname()[1]
        self._thread = threading.Thread(target=self._serve, name="solo-gimbal-relay", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for s in (self._gimbal, self._vehicle, self._gimbal_listen, self._vehicle_listen):
            if s is not None:
                s.close()

    def __enter__(self) -> "GimbalRelay":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def report(self) -> dict:
        return {"gimbal_port": self.gimbal_port, "vehicle_port": self.vehicle_port,
                "k_rate_set": self.k_rate, "k_rate_echoed": self.k_rate_echoed, "param_sets_sent": self.counts["param_sets"],
                "params_served": self.serve_params, "param_values_served": self.counts["param_values_served"],
                "bytes_to_gimbal": self.counts["to_gimbal"], "bytes_to_vehicle": self.counts["to_vehicle"],
                "events_s": {k: round(v, 3) for k, v in self.events.items()}}

    # ---- the thread
    def _mark(self, what: str) -> None:
        self.events.setdefault(what, time.monotonic() - self._t0)

    def _serve(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._gimbal_listen, selectors.EVENT_READ, "gimbal_listen")
        sel.register(self._vehicle_listen, selectors.EVENT_READ, "vehicle_listen")
        try:
            while not self._stop.is_set():
                for key, _ in sel.select(timeout=0.2):
                    what = key.data
                    if what.endswith("_listen"):
                        side = what[:-len("_listen")]
                        conn, _ = key.fileobj.accept()
                        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                        if getattr(self, f"_{side}") is not None:  # one of each: a second gimbal is not ours to wire
                            conn.close()
                            continue
                        setattr(self, f"_{side}", conn)
                        self._mark(f"{side}_connected")
                        sel.register(conn, selectors.EVENT_READ, side)
                        if self._pending[side]:
                            self._send(side, bytes(self._pending[side]))
                            self._pending[side].clear()
                        continue
                    try:
                        data = key.fileobj.recv(65536)
                    except OSError:
                        data = b""
                    if not data:  # that side closed: SITL stopped
                        sel.unregister(key.fileobj)
                        self._mark(f"{what}_closed")
                        continue
                    if what == "vehicle":
                        self._send("gimbal", data)
                        self._watch_vehicle(data)
                    else:
                        self._send("vehicle", data)
                        self._watch_gimbal(data)
        finally:
            sel.close()

    def _send(self, side: str, data: bytes) -> None:
        conn = getattr(self, f"_{side}")
        if conn is None:
            self._pending[side] += data[-65536:]
            return
        try:
            conn.sendall(data)
            self.counts["to_" + side] += len(data)
        except OSError:
            pass

    def _watch_vehicle(self, data: bytes) -> None:
        """The vehicle's stream to the gimbal, parsed only until the gimbal has echoed GMB_K_RATE: with each vehicle
        HEARTBEAT, a PARAM_SET, written where the chunk ends on a frame's end (never inside one of the vehicle's).
        With ``serve_params``, parsed throughout, and the vehicle's parameter messages to the gimbal answered."""
        if self.serve_params:
            for m in self._to_gimbal_parser.parse_buffer(data) or []:
                self._answer(m)
            return
        if self.k_rate_echoed is not None or self._gimbal is None:
            return
        msgs = self._to_gimbal_parser.parse_buffer(data) or []
        if any(m.get_type() == "HEARTBEAT" for m in msgs) and self._to_gimbal_parser.buf_len() == 0:
            self._mark("vehicle_heartbeat")
            frame = self._encoder.param_set_encode(1, GIMBAL_COMPONENT, b"GMB_K_RATE", self.k_rate,
                                                   _mavlink().MAV_PARAM_TYPE_REAL32).pack(self._encoder, force_mavlink1=True)  # every generation's simulation parses MAVLink 1
            self._send("gimbal", frame)
            self.counts["param_sets"] += 1
            self._mark("k_rate_sent")

    def _answer(self, m) -> None:
        """A PARAM_VALUE (or all 18) for the vehicle's parameter message to the gimbal, as the gimbal's firmware sends."""
        kind = m.get_type()
        if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET") or \
                getattr(m, "target_component", None) not in (0, GIMBAL_COMPONENT):
            return
        names = list(GIMBAL_PARAMS)
        if kind == "PARAM_SET":
            if m.param_id not in self.params:
                return
            if m.param_id != "GMB_K_RATE":  # ours: the value the driver needs to leave IDLE
                self.params[m.param_id] = float(m.param_value)
            names = [m.param_id]
        elif kind == "PARAM_REQUEST_READ":
            names = [m.param_id] if m.param_id in self.params else \
                [GIMBAL_PARAMS[m.param_index]] if 0 <= m.param_index < len(GIMBAL_PARAMS) else []
        mav = _mavlink()
        for name in names:
            self._to_vehicle_queue += self._as_gimbal.param_value_encode(
                name.encode(), self.params[name], mav.MAV_PARAM_TYPE_REAL32, len(GIMBAL_PARAMS),
                GIMBAL_PARAMS.index(name)).pack(self._as_gimbal, force_mavlink1=True)
            self.counts["param_values_served"] += 1
            if name == "GMB_K_RATE" and self.k_rate_echoed is None:
                self.k_rate_echoed = self.params[name]
                self._mark("k_rate_served")
        self._mark("params_served")

    def _watch_gimbal(self, data: bytes) -> None:
        if self.serve_params:
            self._to_vehicle_parser.parse_buffer(data)
            if self._to_vehicle_queue and self._to_vehicle_parser.buf_len() == 0:  # at a frame's end: ours go in
                queued, self._to_vehicle_queue = bytes(self._to_vehicle_queue), bytearray()
                self._send("vehicle", queued)
            return
        if self.k_rate_echoed is not None:
            return
        for m in self._to_vehicle_parser.parse_buffer(data) or []:
            if m.get_type() == "PARAM_VALUE" and m.param_id == "GMB_K_RATE" and abs(m.param_value - self.k_rate) < 1e-6:
                self.k_rate_echoed = float(m.param_value)
                self._mark("k_rate_echoed")


class RelayProcess:
    """The relay in a process of its own (``python -m sitl.solo_gimbal``), so that nothing the flight's own process
    does can hold it up: ArduPilot's driver takes the gimbal for gone after 3 s of the vehicle's time without a
    GIMBAL_REPORT (``SoloGimbal::present``) and starts it again from scratch, its estimator unaligned and no control
    sent meanwhile; at --speedup 5 that is 0.6 s of wall time. As a thread of the flight's process the relay once
    fell silent 3.77 s of vehicle time (4.0.7, the forest mast): the gimbal was reset and held a 19.7-degree azimuth
    error through the next photo. The child dies with its parent (PR_SET_PDEATHSIG), binds both ports before it says
    the vehicle's, and writes its :meth:`GimbalRelay.report` to ``report_path`` when stopped."""

    def __init__(self, report_path, serve_params: bool = False, gimbal_port: int = GIMBAL_PORT):
        self.report_path, self.serve_params, self.gimbal_port = Path(report_path), serve_params, gimbal_port
        self.vehicle_port: int | None = None
        self._proc = None

    def start(self, timeout: float = 20.0) -> "RelayProcess":
        """Start it and wait for its vehicle port; raises OSError with its reason where it could not bind."""
        import os
        import subprocess

        from .process import _die_with_parent

        self.report_path.parent.mkdir(parents=True, exist_ok=True)
        self.report_path.unlink(missing_ok=True)
        cmd = [sys.executable, "-m", "sitl.solo_gimbal", "--gimbal-port", str(self.gimbal_port),
               "--report", str(self.report_path), *(["--serve-params"] if self.serve_params else [])]
        root = str(Path(__file__).resolve().parents[1])
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)}
        self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, env=env, close_fds=True, start_new_session=True,
                                      preexec_fn=_die_with_parent(os.getpid()))
        line = self._readline(timeout)
        if not line.startswith("vehicle_port "):
            try:
                self._proc.wait(5.0)  # it said nothing, or exits saying why on stderr
                err = self._proc.stderr.read()
            except subprocess.TimeoutExpired:
                err = ""
            self.stop()
            raise OSError((err.strip().splitlines() or [line.strip() or "the relay said nothing"])[-1])
        self.vehicle_port = int(line.split()[1])
        return self

    def _readline(self, timeout: float) -> str:
        import select

        ready, _, _ = select.select([self._proc.stdout], [], [], timeout)
        return self._proc.stdout.readline() if ready else ""

    def stop(self) -> None:
        import signal
        import subprocess

        if self._proc is None or self._proc.poll() is not None:
            return
        self._proc.send_signal(signal.SIGTERM)
        try:
            self._proc.wait(5.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(5.0)

    def report(self) -> dict:
        import json

        try:
            return json.loads(self.report_path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {"gimbal_port": self.gimbal_port, "vehicle_port": self.vehicle_port, "report": "none written"}


def main(argv=None) -> int:
    """``python -m sitl.solo_gimbal --gimbal-port 5762 --report FILE [--serve-params]``: the relay until SIGTERM;
    prints ``vehicle_port N`` once both ports are bound."""
    import argparse
    import json
    import signal

    p = argparse.ArgumentParser(prog="python -m sitl.solo_gimbal", description=__doc__.splitlines()[0])
    p.add_argument("--gimbal-port", type=int, default=GIMBAL_PORT)
    p.add_argument("--report", required=True)
    p.add_argument("--serve-params", action="store_true")
    args = p.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        relay = GimbalRelay(gimbal_port=args.gimbal_port, serve_params=args.serve_params).start()
    except OSError as exc:
        print(f"cannot listen on TCP {args.gimbal_port} for the gimbal: {exc.strerror or exc}", file=sys.stderr, flush=True)
        return 1
    print(f"vehicle_port {relay.vehicle_port}", flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        relay.stop()
        Path(args.report).write_text(json.dumps(relay.report(), indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
