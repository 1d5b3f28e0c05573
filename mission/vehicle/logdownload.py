"""The vehicle's own DataFlash log, downloaded over MAVLink after landing (common.xml's log protocol).

LOG_REQUEST_LIST -> one LOG_ENTRY per log (id, size); LOG_REQUEST_DATA (id, offset, count) -> LOG_DATA
messages of up to 90 bytes at their offsets; LOG_REQUEST_END when done (ArduPilot stops streaming and
resumes logging). The messages go through the link's own send and listen, so the one download serves
both backends: MAVSDK's mavlink_direct (MAVLink 2) and pymavlink (MAVLink 1, the Solo's link).

A lost LOG_DATA, or a link that drops for a while, leaves holes: what arrived is kept in
``log<ID>.BIN.part`` with the byte ranges received beside it (``.ranges``, JSON), the holes are asked
for again after a stall, and a later download of the same log (``plan-and-fly fetch-log``) resumes
from those files. Only a complete log is renamed to ``log<ID>.BIN``. Nothing here commands the
vehicle; ArduPilot serves logs only while disarmed, and the callers ask only then.
"""
from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from .link import Link, LinkError

CHUNK = 90  # LOG_DATA's payload
WINDOW = CHUNK * 512  # bytes asked for per LOG_REQUEST_DATA (a hole is asked for in windows of this)
STALL_S = 0.5  # no LOG_DATA this long: the outstanding request is lost, ask for the holes again (a link round trip is far less)
MAX_STALLS = 60  # in a row, without a byte between them: the link is gone, keep the partial file and stop
SETTLE_S = 1.0  # between two listings that must agree on the newest log's size
LIST_TIMEOUT_S = 3.0  # ArduPilot answers at once; a vehicle that never does costs this much per flight
PROGRESS_EVERY_S = 2.0


class LogDownloadError(LinkError):
    """The vehicle offers no log, or the download stopped; the partial file (if any) is kept."""


@dataclass
class Ranges:
    """Sorted, merged [start, end) byte ranges received."""

    spans: list[list[int]] = field(default_factory=list)

    def add(self, start: int, end: int) -> None:
        merged: list[list[int]] = []
        for a, b in sorted([*self.spans, [start, end]]):
            if merged and a <= merged[-1][1]:  # overlapping or touching: one range
                merged[-1][1] = max(merged[-1][1], b)
            else:
                merged.append([a, b])
        self.spans = merged

    def holes(self, size: int) -> list[tuple[int, int]]:
        out, at = [], 0
        for a, b in self.spans:
            if a > at:
                out.append((at, min(a, size)))
            at = max(at, b)
        if at < size:
            out.append((at, size))
        return out

    @property
    def received(self) -> int:
        return sum(b - a for a, b in self.spans)


async def list_logs(link: Link, timeout: float = LIST_TIMEOUT_S) -> list[dict]:
    """Every log the vehicle offers (LOG_ENTRY fields: id, size, time_utc), oldest first; [] if none."""
    entries: dict[int, dict] = {}
    with link.listen("LOG_ENTRY") as q:
        await link.send("LOG_REQUEST_LIST", {**_target(link), "start": 0, "end": 0xFFFF})
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                async with asyncio.timeout(max(0.05, deadline - time.monotonic())):
                    _, m = await q.get()
            except TimeoutError:
                break
            if int(m["num_logs"]) == 0:
                return []
            entries[int(m["id"])] = {"id": int(m["id"]), "size": int(m["size"]), "time_utc": int(m["time_utc"])}
            if len(entries) >= int(m["num_logs"]):
                break
    return [entries[k] for k in sorted(entries)]


async def settled_logs(link: Link, settle_s: float = SETTLE_S, tries: int = 5) -> list[dict]:
    """:func:`list_logs` until the newest log's size stops changing (ArduPilot writes out its buffer for a
    moment after disarming, and a LOG_ENTRY's size is the size when it was sent)."""
    entries = await list_logs(link)
    for _ in range(tries):
        if not entries:
            return entries
        await asyncio.sleep(settle_s)
        again = await list_logs(link)
        if again and again[-1] == entries[-1]:
            return again
        entries = again
    return entries


def _target(link: Link) -> dict:
    return {"target_system": link.sysid, "target_component": link.lock.component or 1}


def part_paths(dest: Path, log_id: int) -> tuple[Path, Path, Path]:
    """(the finished log, its partial file, the partial file's received ranges)."""
    final = dest / f"log{log_id}.BIN"
    return final, final.with_name(final.name + ".part"), final.with_name(final.name + ".ranges")


async def download_log(link: Link, entry: dict, dest: Path, say=print) -> dict:
    """Download one log (a LOG_ENTRY from :func:`list_logs`) into ``dest``; returns what run.json keeps.
    Raises LogDownloadError when it stalls for good (the partial file stays, for a resume)."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    log_id, size = entry["id"], entry["size"]
    final, part, ranges_path = part_paths(dest, log_id)
    ranges = _resume(part, ranges_path, size)
    resumed = ranges.received
    if resumed:
        say(f"log download: resuming log {log_id} at {resumed / size:.0%} ({_mb(resumed)} of {_mb(size)} MB)")
    t0 = time.monotonic()
    with open(part, "r+b" if part.exists() else "w+b") as fh, link.listen("LOG_DATA") as q:
        fh.truncate(size)
        await _fetch(link, q, fh, log_id, size, ranges, ranges_path, say, t0, resumed)
    await link.send("LOG_REQUEST_END", _target(link))
    part.replace(final)
    ranges_path.unlink(missing_ok=True)
    seconds = time.monotonic() - t0
    rate = (size - resumed) / seconds / 1000 if seconds > 0 else None
    say(f"log download: log {log_id} complete, {_mb(size)} MB in {seconds:.1f} s"
        + (f" ({rate:.0f} kB/s)" if rate else "") + f": {final.name}")
    return {"file": final.name, "id": log_id, "size": size, "seconds": round(seconds, 3),
            "rate_kB_s": None if rate is None else round(rate, 1), "resumed_from_bytes": resumed, "complete": True}


def _resume(part: Path, ranges_path: Path, size: int) -> Ranges:
    """What an earlier, interrupted download of this log left; nothing if its files do not agree."""
    if not part.exists() or not ranges_path.exists():
        part.unlink(missing_ok=True)
        return Ranges()
    try:
        doc = json.loads(ranges_path.read_text())
        if doc.get("size") != size:
            raise ValueError("another log")
        return Ranges([[int(a), int(b)] for a, b in doc["spans"]])
    except (ValueError, KeyError, TypeError, OSError):
        part.unlink(missing_ok=True)
        return Ranges()


async def _fetch(link, q, fh, log_id, size, ranges: Ranges, ranges_path: Path, say, t0, resumed) -> None:
    stalls, shown, saved = 0, time.monotonic(), time.monotonic()
    while True:
        holes = ranges.holes(size)
        if not holes:
            _save(ranges_path, ranges, size)
            return
        start, end = holes[0]
        await link.send("LOG_REQUEST_DATA", {**_target(link), "id": log_id, "ofs": start, "count": min(end - start, WINDOW)})
        got = await _receive(q, fh, log_id, size, ranges, start + min(end - start, WINDOW))
        stalls = 0 if got else stalls + 1
        if stalls >= MAX_STALLS:
            _save(ranges_path, ranges, size)
            raise LogDownloadError(f"log download stopped: no data for {MAX_STALLS * STALL_S:.0f} s at "
                                   f"{ranges.received / size:.0%} ({_mb(ranges.received)} of {_mb(size)} MB); "
                                   f"kept {ranges_path.name[:-len('.ranges')]}, `plan-and-fly fetch-log` resumes it")
        now = time.monotonic()
        if now - saved >= 1.0:
            _save(ranges_path, ranges, size)
            saved = now
        if now - shown >= PROGRESS_EVERY_S:
            shown = now
            rate = (ranges.received - resumed) / (now - t0) / 1000
            say(f"log download: {ranges.received / size:.0%} ({_mb(ranges.received)} of {_mb(size)} MB, {rate:.0f} kB/s)")


async def _receive(q, fh, log_id, size, ranges: Ranges, window_end: int) -> int:
    """LOG_DATA until the window's end arrived or STALL_S passes without any; returns bytes newly written."""
    got = 0
    while True:
        try:
            async with asyncio.timeout(STALL_S):
                _, m = await q.get()
        except TimeoutError:
            return got
        if int(m["id"]) != log_id:
            continue
        ofs, count = int(m["ofs"]), int(m["count"])
        count = min(count, size - ofs, CHUNK)
        if count > 0:
            fh.seek(ofs)
            fh.write(bytes(m["data"][:count]))
            before = ranges.received
            ranges.add(ofs, ofs + count)
            got += ranges.received - before
        if ofs + max(count, 0) >= window_end or count <= 0:
            return got


def _save(path: Path, ranges: Ranges, size: int) -> None:
    path.write_text(json.dumps({"size": size, "spans": ranges.spans}))


def _mb(n: int) -> str:
    return f"{n / 1e6:.2f}"
