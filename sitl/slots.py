"""SITL instances and loopback ports claimed for as long as they are used, so that what runs at once on one
machine (``verify --ray``'s flights, the test suite's xdist workers, two test runs side by side) never takes
the same one.

A claim is an exclusive ``flock`` on a file in :data:`LOCK_DIR` (``$TMPDIR/plan-and-fly-sitl``):
``instance-I.lock`` for SITL instance I (TCP 5760+10*I, and SERIAL1 and SERIAL2 on +2 and +3), ``port-P.lock``
for port P (TCP and UDP alike). It is granted only where what it names is also free now (a bind succeeds), so a
SITL or a program that takes no lock is stepped around rather than collided with. The kernel drops a claim when
its file is closed or its holder dies: a killed run leaves nothing to clean up. Only those who claim see the
claims: ``plan-and-fly --sitl --instance I`` flies the instance it is given, so whoever hands it one claims it
first. ``verify --ray``'s flights (mission/cli/ray_flights.py, ``_claim_instance``) lock the same instance files.
"""
from __future__ import annotations

import errno
import fcntl
import os
import socket
import tempfile
from pathlib import Path

from .process import BASE_PORT, _port_in_use

LOCK_DIR = Path(tempfile.gettempdir()) / "plan-and-fly-sitl"
MAX_INSTANCES = 64  # SITL instances 0-63 (TCP 5760-6390)
SERIAL_OFFSETS = (0, 2, 3)  # SITL's SERIAL0, SERIAL1, SERIAL2 on TCP 5760+10*I + offset


class Claim:
    """Held instances or ports (``values``) until :meth:`release` (or the end of a ``with`` block)."""

    def __init__(self, values: list[int], fds: list[int]):
        self.values, self._fds = values, fds

    def release(self) -> None:
        while self._fds:
            os.close(self._fds.pop())  # closing the file drops its flock

    def __enter__(self) -> "Claim":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"Claim({self.values}, {'held' if self._fds else 'released'})"


def _lock(name: str, lock_dir: Path) -> int | None:
    """The descriptor of ``lock_dir/name`` locked exclusively, or None where someone else holds it."""
    lock_dir.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(lock_dir / name, os.O_RDONLY | os.O_CREAT | os.O_CLOEXEC, 0o644)  # not inherited by children
    except PermissionError:  # another user's lock file: theirs
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def instance_free(instance: int) -> bool:
    """Whether SITL instance ``instance`` could start now: its TCP ports bind (as SITL binds them)."""
    return not any(_port_in_use(BASE_PORT + 10 * instance + k) for k in SERIAL_OFFSETS)


def port_free(port: int) -> bool:
    """Whether ``port`` binds now on every address, for TCP (with SO_REUSEADDR, as servers bind) and for UDP."""
    if _port_in_use(port):
        return False
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return False
            raise
    return True


def _claim_run(kind: str, starts, count: int, free, lock_dir: Path | None) -> Claim | None:
    lock_dir = LOCK_DIR if lock_dir is None else Path(lock_dir)
    for start in starts:
        fds = []
        for value in range(start, start + count):
            fd = _lock(f"{kind}-{value}.lock", lock_dir)
            if fd is None:
                break
            fds.append(fd)
            if not free(value):  # checked under the lock: no claimer can take it meanwhile
                break
        else:
            return Claim(list(range(start, start + count)), fds)
        Claim([], fds).release()
    return None


def claim_instances(count: int = 1, candidates=range(MAX_INSTANCES), lock_dir: Path | None = None) -> Claim | None:
    """``count`` consecutive SITL instances (as ``verify --instance I --jobs count`` flies I..I+count-1), the
    first run that starts at one of ``candidates``, lies within 0..MAX_INSTANCES-1, nobody has claimed and
    whose ports are free; None where there is none."""
    starts = [i for i in candidates if 0 <= i and i + count <= MAX_INSTANCES]
    return _claim_run("instance", starts, count, instance_free, lock_dir)


def claim_port(candidates, lock_dir: Path | None = None) -> Claim | None:
    """The first port of ``candidates`` nobody has claimed and that is free for TCP and UDP; None where there is none."""
    return _claim_run("port", candidates, 1, port_free, lock_dir)
