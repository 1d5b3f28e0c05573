"""rerun's own headless viewer stand-in: ``rerun --port P --save FILE`` takes a live stream on gRPC and
appends what arrives to FILE, which rerun's RrdReader reads while it grows (no footer yet). For the
--live tests and scripts/live_latency.py; ports 9870-9899."""
from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import time
import warnings
from pathlib import Path

import numpy as np

from mission.analysis.viewer import viewer_executable


@contextlib.contextmanager
def rerun_sink(port: int, path: Path, ready_s: float = 20.0):
    """The sink listening on ``port``, saving to ``path``; stopped (continued first, if stopped) and reaped after."""
    exe = viewer_executable()
    assert exe is not None, "rerun-sdk's viewer (rerun_cli) is part of the project's dependencies"
    proc = subprocess.Popen([exe, "--port", str(port), "--save", str(path)], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + ready_s
        while not _listening(port):
            assert proc.poll() is None, f"rerun --port {port} --save ended at once (exit {proc.returncode})"
            assert time.monotonic() < deadline, f"rerun --port {port} was not listening after {ready_s:g} s"
            time.sleep(0.05)
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGCONT)
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def url(port: int) -> str:
    return f"rerun+http://127.0.0.1:{port}/proxy"


def flight_times(path: Path, entity: str = "/world/vehicle/marker") -> np.ndarray:
    """The flight_time (s) of every row of ``entity`` the sink has written so far (empty before any)."""
    from rerun.chunk import RrdReader

    if not path.exists() or path.stat().st_size == 0:
        return np.empty(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer": the file is still being written, as meant
        try:
            chunks = list(RrdReader(path).stream())
        except Exception:  # caught mid-write before its first whole message
            return np.empty(0)
    out = [ch.to_record_batch().column("flight_time").cast("int64").to_numpy() / 1e9
           for ch in chunks if ch.entity_path == entity and not ch.is_static and "flight_time" in ch.timeline_names]
    return np.concatenate(out) if out else np.empty(0)


def static_entities(path: Path) -> set[str]:
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {ch.entity_path for ch in RrdReader(path).stream() if ch.is_static}
