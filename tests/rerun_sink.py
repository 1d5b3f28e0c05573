"""rerun's own headless viewer stand-in: ``rerun --port P --save FILE`` takes a live stream on gRPC and
appends what arrives to FILE, which rerun's RrdReader reads while it grows (no footer yet). For the
--live tests (each on a port it claims: tests/conftest.py) and scripts/live_latency.py (ports 9870-9899)."""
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


# An .rrd file: a 12-byte header (FourCC, version, options), then messages, each a 16-byte header (kind u64,
# payload length u64, little-endian) and its payload. The sink appends them as they come, so the file
# read mid-flight most often ends in a partial one, and rerun's reader refuses the whole file for it.
RRD_FILE_HEADER, RRD_MESSAGE_HEADER = 12, 16


def whole_messages(data: bytes) -> int:
    """The length of ``data``'s prefix that ends on a whole message (the file header alone: 12)."""
    end = RRD_FILE_HEADER
    while end + RRD_MESSAGE_HEADER <= len(data):
        n = int.from_bytes(data[end + 8:end + 16], "little")
        if end + RRD_MESSAGE_HEADER + n > len(data):
            break
        end += RRD_MESSAGE_HEADER + n
    return end


def flight_times(path: Path, entity: str = "/world/vehicle/marker", upto: int | None = None) -> np.ndarray:
    """The flight_time (s) of every row of ``entity`` the sink has written so far (empty before any): read
    from a copy cut at the last whole message (of the first ``upto`` bytes: what the file, which only grows,
    held when it was that long)."""
    import tempfile

    from rerun.chunk import RrdReader

    data = path.read_bytes()[:upto] if path.exists() else b""
    data = data[:whole_messages(data)]
    if len(data) <= RRD_FILE_HEADER:
        return np.empty(0)
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer": the file is still being written, as meant
        copy = Path(tmp) / "so-far.rrd"
        copy.write_bytes(data)
        try:
            chunks = list(RrdReader(copy).stream())
        except ValueError:  # no recording store yet (only the viewer's blueprint so far)
            return np.empty(0)
    out = [ch.to_record_batch().column("flight_time").cast("int64").to_numpy() / 1e9
           for ch in chunks if ch.entity_path == entity and not ch.is_static and "flight_time" in ch.timeline_names]
    return np.concatenate(out) if out else np.empty(0)


def static_entities(path: Path) -> set[str]:
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {ch.entity_path for ch in RrdReader(path).stream() if ch.is_static}
