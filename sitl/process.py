"""One ArduCopter SITL instance as a managed child process that never outlives its owner.

SITL serves MAVLink on TCP 5760+10*I (SERIAL0) and does not boot the vehicle until a client
connects there. So :meth:`SitlProcess.start` waits only until the port is open (SITL's own
"SERIAL0 on TCP port N" line, printed right after ``listen()``), without connecting: a probe
connection would boot the vehicle before the real client is there, and that client would miss the
boot messages ("ArduPilot Ready", the EKF's "is using GPS") it waits for. The MAVLink layer
connects to :attr:`url` and checks readiness itself.

No orphans: the child runs in its own session (so the whole process group can be signalled), asks
the kernel for SIGKILL when its parent thread dies (PR_SET_PDEATHSIG, Linux), is stopped at
interpreter exit (atexit) and by both context managers on any exception, KeyboardInterrupt and
asyncio cancellation included.
"""
from __future__ import annotations

import asyncio
import atexit
import ctypes
import errno
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from .generations import binary_version, plan_params, write_params

BASE_PORT = 5760
LOG_NAME = "sitl.log"
DEFAULT_START_TIMEOUT = 30.0  # seconds for the port to open; it takes well under one normally
_POLL = 0.05
_PR_SET_PDEATHSIG = 1

_LIVE: set["SitlProcess"] = set()  # started and not yet stopped, for the atexit clean-up


class SitlError(RuntimeError):
    """SITL could not be started; the message says why and ends with the tail of its output."""


def _resolve_prctl():
    """libc's prctl, looked up now: the child must not load libraries between fork and exec."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _resolve_prctl()


def _die_with_parent(parent_pid: int):
    """A preexec_fn that makes the kernel SIGKILL the child when the thread that forked it dies."""
    def preexec() -> None:
        if _PRCTL is not None:
            _PRCTL(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        if os.getppid() != parent_pid:  # the parent died before prctl took effect
            os._exit(1)
    return preexec


def _port_in_use(port: int) -> bool:
    """Whether binding TCP ``port`` would fail, as SITL's own bind would (SO_REUSEADDR, all addresses).

    Binding instead of connecting: a connection to another SITL waiting there would boot it."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("0.0.0.0", port))
        except OSError as exc:
            return exc.errno == errno.EADDRINUSE
    return False


def _check_home(home) -> tuple[float, float, float, float]:
    try:
        lat, lon, alt, heading = (float(v) for v in home)
    except (TypeError, ValueError):
        raise ValueError(f"home must be (lat, lon, alt, heading), got {home!r}") from None
    if not all(math.isfinite(v) for v in (lat, lon, alt, heading)):
        raise ValueError(f"home must be finite numbers, got {home!r}")
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise ValueError(f"home latitude/longitude out of range: {lat}, {lon}")
    return lat, lon, alt, heading


def default_params() -> Path:
    """The parameter file shipped with the project (ArduPilot's essential copter SITL defaults plus ours)."""
    return Path(__file__).with_name("copter-mstlbo.parm")


def _ready_pattern(port: int) -> re.Pattern[bytes]:
    # "SERIAL0 on TCP port 5760" (current SITL, after listen()); older builds said "... on TCP port N"
    return re.compile(rb"(SERIAL0|[Ss]erial port 0) on TCP port %d\b" % port)


class SitlProcess:
    """One ArduCopter SITL instance; see the module docstring.

    ``home`` is (lat, lon, alt AMSL metres, heading degrees); relative altitudes are above it.
    Start and stop it from the thread that should own it (the main thread, or the asyncio loop's):
    the kernel kills the child when the thread that started it ends.
    """

    def __init__(self, binary, home, instance: int = 0, speedup: float = 5.0, workdir=None,
                 model: str = "+", params: list | None = None, wipe: bool = True, *,
                 start_timeout: float = DEFAULT_START_TIMEOUT, extra_args: tuple | list = ()):
        if workdir is None:
            raise ValueError("SitlProcess needs a workdir (it writes eeprom.bin, logs/ and sitl.log there)")
        if not isinstance(instance, int) or instance < 0 or BASE_PORT + 10 * instance + 9 > 65535:
            raise ValueError(f"instance must be an integer 0..6476, got {instance!r}")
        if not (isinstance(speedup, (int, float)) and math.isfinite(speedup) and speedup > 0):
            raise ValueError(f"speedup must be a positive number, got {speedup!r}")
        if not model or any(c.isspace() for c in model):
            raise ValueError(f"model must be a SITL model name such as '+', got {model!r}")
        self.binary = Path(binary).expanduser().absolute()
        self.home = _check_home(home)
        self.instance, self.speedup, self.model, self.wipe = instance, float(speedup), model, bool(wipe)
        self._workdir = Path(workdir).expanduser().absolute()
        self.params = [Path(p).expanduser().absolute() for p in (params if params is not None else [default_params()])]
        for p in self.params:
            if "," in str(p):
                raise ValueError(f"parameter file path {p} contains a comma, which SITL's --defaults cannot take")
        self.start_timeout = float(start_timeout)
        self.extra_args = [str(a) for a in extra_args]
        self._proc: subprocess.Popen | None = None
        self._plan = None  # the parameter files as this binary's generation names them (generations.py)

    @property
    def firmware_version(self) -> tuple[int, int, int] | None:
        """The ArduCopter version in the binary's banner (None where it holds none)."""
        return self._param_plan()[0]

    @property
    def param_changes(self) -> list[str]:
        """What the parameter files were changed for this binary's generation (empty: passed as they are)."""
        return self._param_plan()[2]

    def _param_plan(self):
        if self._plan is None:
            version = binary_version(self.binary)
            if any(not p.is_file() for p in self.params):
                version = None  # _spawn refuses the missing file, naming it
            plan, changes = plan_params(self.params, version, self._workdir, self.home[2])
            self._plan = (version, plan, changes)
        return self._plan

    # ---- what the MAVLink layer reads -------------------------------------------------------
    @property
    def port(self) -> int:
        return BASE_PORT + 10 * self.instance

    @property
    def url(self) -> str:
        """The MAVSDK connection URL (pymavlink: ``tcp:127.0.0.1:PORT``)."""
        return f"tcpout://127.0.0.1:{self.port}"

    @property
    def workdir(self) -> Path:
        return self._workdir

    @property
    def stdout_path(self) -> Path:
        """SITL's stdout and stderr, together (a file, so a chatty SITL can never block on a full pipe)."""
        return self._workdir / LOG_NAME

    @property
    def command(self) -> list[str]:
        lat, lon, alt, heading = self.home
        cmd = [str(self.binary), "--model", self.model, "--home", f"{lat:.8f},{lon:.8f},{alt:.2f},{heading:.1f}",
               "--speedup", f"{self.speedup:g}", "--instance", str(self.instance)]
        if self.params:
            cmd += ["--defaults", ",".join(str(p) for p, _ in self._param_plan()[1])]
        if self.wipe:
            cmd.append("--wipe")  # start from the defaults, not from what an earlier run left in eeprom.bin
        return cmd + self.extra_args

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc else None

    @property
    def returncode(self) -> int | None:
        """None while running or before start; the exit status after (negative: killed by that signal)."""
        return self._proc.poll() if self._proc else None

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def log_files(self) -> list[Path]:
        """SITL's dataflash logs (workdir/logs/*.BIN), newest last."""
        logs = self._workdir / "logs"
        files = [p for p in logs.glob("*.BIN") if p.is_file()] if logs.is_dir() else []
        return sorted(files, key=lambda p: (p.stat().st_mtime_ns, p.name))

    def output_tail(self, lines: int = 12) -> str:
        """The last lines SITL wrote, joined with ' | ' so an error stays on one line."""
        try:
            text = self.stdout_path.read_bytes()[-8192:].decode("utf-8", "replace")
        except OSError:
            return "(no output)"
        kept = [ln.strip() for ln in text.splitlines() if ln.strip()][-lines:]
        return " | ".join(kept) if kept else "(no output)"

    # ---- lifecycle ----------------------------------------------------------------------------
    def start(self) -> "SitlProcess":
        """Start SITL and wait until its MAVLink port is open; raises :class:`SitlError`."""
        self._spawn()
        try:
            deadline = time.monotonic() + self.start_timeout
            while not self._port_open(deadline):
                time.sleep(_POLL)
        except BaseException:
            self.stop()
            raise
        return self

    async def start_async(self) -> "SitlProcess":
        """:meth:`start` without blocking the event loop while waiting for the port."""
        self._spawn()  # in the loop's thread, so PDEATHSIG ties SITL to it and not to a worker thread
        try:
            deadline = time.monotonic() + self.start_timeout
            while not self._port_open(deadline):
                await asyncio.sleep(_POLL)
        except BaseException:  # CancelledError included
            self.stop()
            raise
        return self

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGTERM the process group, SIGKILL after ``timeout`` s, reap it. Idempotent; returns the exit status."""
        proc = self._proc
        if proc is None:
            return None
        try:
            if proc.poll() is None:
                self._signal_group(signal.SIGTERM)  # SITL 4.0 on exits cleanly, closing its logs; 3.x dies of it
                if not self._wait_exited(timeout):
                    self._signal_group(signal.SIGKILL)
                    self._wait_exited(timeout)
            # Anything SITL itself started dies with it. The leader is not reaped yet, so its
            # group id cannot have been reused by an unrelated process.
            self._signal_group(signal.SIGKILL)
            proc.wait(timeout)
        finally:
            _LIVE.discard(self)
        return proc.returncode

    def __enter__(self) -> "SitlProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    async def __aenter__(self) -> "SitlProcess":
        return await self.start_async()

    async def __aexit__(self, *exc) -> None:
        self.stop()  # synchronous on purpose: a second cancellation must not interrupt the clean-up

    def __repr__(self) -> str:
        state = "not started" if self._proc is None else (f"pid {self.pid}" if self.running else f"exited {self.returncode}")
        return f"SitlProcess(instance={self.instance}, port={self.port}, {state})"

    # ---- internals ----------------------------------------------------------------------------
    def _spawn(self) -> None:
        if self._proc is not None:
            raise RuntimeError("this SitlProcess was already started; make a new one")
        if not (self.binary.is_file() and os.access(self.binary, os.X_OK)):
            raise SitlError(f"{self.binary}: not an executable file")
        for p in self.params:
            if not p.is_file():
                raise SitlError(f"parameter file {p}: no such file")
        if _port_in_use(self.port):
            raise SitlError(f"TCP port {self.port} (SITL instance {self.instance}) is already in use, "
                            f"probably by another SITL; pick another instance")
        self._workdir.mkdir(parents=True, exist_ok=True)
        write_params(self._param_plan()[1])
        with open(self.stdout_path, "wb") as out:  # the child keeps its own copy of the descriptor
            try:
                self._proc = subprocess.Popen(
                    self.command, cwd=self._workdir, stdin=subprocess.DEVNULL, stdout=out,
                    stderr=subprocess.STDOUT, start_new_session=True, close_fds=True,
                    preexec_fn=_die_with_parent(os.getpid()))
            except OSError as exc:
                raise SitlError(f"cannot run {self.binary}: {exc.strerror or exc}") from None
        _LIVE.add(self)

    def _port_open(self, deadline: float) -> bool:
        """True once SITL says SERIAL0 listens; raises SitlError if it died or the deadline passed."""
        code = self._proc.poll()
        try:
            if _ready_pattern(self.port).search(self.stdout_path.read_bytes()):
                if code is None:
                    return True
        except OSError:
            pass
        if code is not None:
            self._fail(f"SITL exited with status {code} before opening TCP port {self.port}")
        if time.monotonic() > deadline:
            self._fail(f"SITL did not open TCP port {self.port} within {self.start_timeout:g} s")
        return False

    def _fail(self, why: str):
        tail = self.output_tail()
        self.stop()
        raise SitlError(f"{why} (command: {' '.join(self.command)}); output in {self.stdout_path}: {tail}")

    def _signal_group(self, sig: int) -> None:
        try:
            os.killpg(self._proc.pid, sig)  # start_new_session: the group id is the child's pid
        except (ProcessLookupError, PermissionError):
            pass

    def _wait_exited(self, timeout: float) -> bool:
        """Wait until the child has exited, without reaping it (WNOWAIT) where the OS allows."""
        if not hasattr(os, "waitid"):  # not Linux: reap it, accepting a tiny group-id reuse window
            try:
                self._proc.wait(timeout)
                return True
            except subprocess.TimeoutExpired:
                return False
        deadline = time.monotonic() + timeout
        while True:
            try:
                if os.waitid(os.P_PID, self._proc.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None:
                    return True
            except ChildProcessError:  # already reaped
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.02)


def _stop_all() -> None:
    for sitl in list(_LIVE):
        sitl.stop(timeout=2.0)


atexit.register(_stop_all)
