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
import bisect
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..dataflash import ASSEMBLED_SUFFIX
from .link import Link, LinkError

CHUNK = 90  # LOG_DATA's payload
WINDOW = CHUNK * 512  # bytes asked for per LOG_REQUEST_DATA (a hole is asked for in windows of this)
STALL_S = 0.5  # at most this long without LOG_DATA after a round's last request: the round is over
MAX_STALLS = 60  # STALL_S times this without a byte: the link is gone, keep the partial file and stop
PACE_STEP_S = 0.001  # the requests of a sweep are slept for in steps of at least this
PACE_TICK_S = 0.5  # ... and of at most this (progress shown between)
REQUEST_OVERHEAD_S = 0.001  # a request's own cost (sending, scheduling), until measured
MIN_QUIET_S, QUIET_RTTS, DEFAULT_RTT_S = 0.08, 3.0, 0.1  # the first stream ends after max(MIN_QUIET_S, 3 round trips) of quiet
TAIL_CHUNKS = 16  # ... once it came within this many chunks of its end (a loss burst may take the last few)
STREAM_STALL_S, STALL_RTTS = 1.0, 10.0  # ... or after max(1 s, 10 round trips) of quiet short of its end
DUE_RTTS, DUE_MARGIN_S = 2.0, 0.02  # a request's answer is overdue its stream's time + 2 round trips + this
MERGE_CHUNKS, MERGE_MAX_CHUNKS = 4, 12  # holes closer than 4..12 chunks (by what a request costs) go as one range
MAX_COPIES = 3  # a short sweep's requests sent up to this many times over (see copies())
SPACING_MARGIN = 1.05  # a request's stream is given 5 % more than the measured rate says before the next one
SETTLE_S = 1.0  # between two listings that must agree on the newest log's size
LIST_WITHIN_S = 9.0  # LOG_REQUEST_LIST asked again for this long while no LOG_ENTRY answers (a vehicle with
# no log says so); after a flight, for as long as the log budget (at 30 % burst loss a Solo-like link lost
# six listings in a row, 1.5 s apart, on 4.0.7 SITL)
PROGRESS_EVERY_S = 2.0
# The parts covering telemetry gaps first (_gaps_first): the head asked for in this many bytes, doubled until its FMT
# messages end (HEAD_TRIES times at most); probe windows of a few chunks (each asked up to PROBE_TRIES times while
# none of it comes), MAX_PROBES in all; each gap widened by GAP_MARGIN_S each side; at most MAX_GAPS gaps.
HEAD_BYTES, HEAD_TRIES = 24_000, 6
PROBE_BYTES, PROBE_TRIES, MAX_PROBES = 4 * CHUNK, 3, 24
GAP_MARGIN_S, MAX_GAPS = 1.0, 8


class LogDownloadError(LinkError):
    """The vehicle offers no log, or the download stopped; the partial file (if any) is kept."""


class LogDownloadBudget(LogDownloadError):
    """The time given to the download ran out; the partial file is kept for ``plan-and-fly fetch-log``."""

    def __init__(self, received: int, size: int):
        super().__init__(f"log download paused after its time: {received / size:.0%} ({_mb(received)} of {_mb(size)} MB) "
                         "received and kept, `plan-and-fly fetch-log` goes on from there")
        self.received, self.size = received, size


@dataclass
class Ranges:
    """Sorted, merged [start, end) byte ranges received."""

    spans: list[list[int]] = field(default_factory=list)
    # The vehicle's measured send rate (bytes a second), kept with the spans: a resumed download's holes are
    # many small ones (lost chunks) that stream too briefly to measure it, and without it each would be asked
    # for alone, a round trip apiece (2 kB/s through 0.1 MB of them on V4.7.0-dev SITL at 10 % loss).
    rate: float | None = None

    def __post_init__(self):
        self._received = sum(b - a for a, b in self.spans)

    def add(self, start: int, end: int) -> None:
        """In O(log n) for the usual case (a chunk next to what came before it): a log has thousands of spans
        over a lossy link, and every chunk is added."""
        spans = self.spans
        i = bisect.bisect_left(spans, [start, -1])
        j = i
        if i > 0 and spans[i - 1][1] >= start:  # overlapping or touching the one before: one range
            i -= 1
            start = spans[i][0]
        while j < len(spans) and spans[j][0] <= end:
            end = max(end, spans[j][1])
            j += 1
        end = max(end, spans[i][1]) if i < j else end
        self._received += (end - start) - sum(b - a for a, b in spans[i:j])
        spans[i:j] = [[start, end]]

    def holes(self, size: int) -> list[tuple[int, int]]:
        out, at = [], 0
        for a, b in self.spans:
            if a > at:
                out.append((at, min(a, size)))
            at = max(at, b)
        if at < size:
            out.append((at, size))
        return out

    def spans_within(self, a: int, b: int) -> list[tuple[int, int]]:
        """The received parts of [a, b)."""
        i = max(0, bisect.bisect_right(self.spans, [a, float("inf")]) - 1)
        out = []
        for s, e in self.spans[i:]:
            if s >= b:
                break
            if e > a:
                out.append((max(s, a), min(e, b)))
        return out

    def missing(self, a: int, b: int) -> list[tuple[int, int]]:
        """The holes in [a, b)."""
        out, at = [], a
        for s, e in self.spans_within(a, b):
            if s > at:
                out.append((at, s))
            at = e
        if at < b:
            out.append((at, b))
        return out

    @property
    def received(self) -> int:
        """Bytes received, kept as they come: summed over the spans for every chunk, it was what slowed the
        ground station most over a lossy link (1,500 spans at 7,000 chunks a second), until its UDP buffer overflowed."""
        return self._received


async def list_logs(link: Link, within_s: float = LIST_WITHIN_S) -> list[dict]:
    """Every log the vehicle offers (LOG_ENTRY fields: id, size, time_utc), oldest first; [] if it has none.
    LOG_REQUEST_LIST is asked again (every ``link.retry_s()``, for ``within_s``) while no LOG_ENTRY answers, and
    the entries a lossy link dropped are asked for by id; LogDownloadError names the request and the tries
    when none ever came."""
    entries: dict[int, dict] = {}
    num_logs, last_id = None, None
    tries, t0 = 0, time.monotonic()
    with link.listen("LOG_ENTRY") as q:
        while tries == 0 or time.monotonic() - t0 < within_s:
            if num_logs is None:
                await link.send("LOG_REQUEST_LIST", {**_target(link), "start": 0, "end": 0xFFFF})
            else:
                missing = [i for i in range(last_id - num_logs + 1, last_id + 1) if i not in entries]
                if not missing:
                    break
                await link.send("LOG_REQUEST_LIST", {**_target(link), "start": missing[0], "end": missing[-1]})
            tries += 1
            deadline = time.monotonic() + link.retry_s()
            while time.monotonic() < deadline:
                try:
                    async with asyncio.timeout(max(0.05, deadline - time.monotonic())):
                        _, m = await q.get()
                except TimeoutError:
                    break
                if int(m["num_logs"]) == 0:
                    return []
                num_logs, last_id = int(m["num_logs"]), int(m["last_log_num"])
                entries[int(m["id"])] = {"id": int(m["id"]), "size": int(m["size"]), "time_utc": int(m["time_utc"])}
                if len(entries) >= num_logs:
                    return [entries[k] for k in sorted(entries)]
    if num_logs is None:
        raise LogDownloadError(f"the vehicle did not answer LOG_REQUEST_LIST ({tries} tries in "
                               f"{time.monotonic() - t0:.0f} s)")
    return [entries[k] for k in sorted(entries)]


async def settled_logs(link: Link, settle_s: float = SETTLE_S, tries: int = 5,
                       within_s: float = LIST_WITHIN_S) -> list[dict]:
    """:func:`list_logs` until the newest log's size stops changing (ArduPilot writes out its buffer for a
    moment after disarming, and a LOG_ENTRY's size is the size when it was sent). The first listing is asked
    for ``within_s``; a later one that a lossy link loses whole (for LIST_WITHIN_S) keeps the last: the log is
    there, only its last second's size is not confirmed."""
    entries = await list_logs(link, within_s)
    for _ in range(tries):
        if not entries:
            return entries
        await asyncio.sleep(settle_s)
        try:
            again = await list_logs(link)
        except LogDownloadError:
            return entries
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


async def download_log(link: Link, entry: dict, dest: Path, say=print, budget_s: float | None = None,
                       gaps=None) -> dict:
    """Download one log (a LOG_ENTRY from :func:`list_logs`) into ``dest``; returns what run.json keeps.
    ``budget_s``: seconds after which the download pauses
    (``complete`` False, the partial file kept for a resume). ``gaps``: [t_from, t_to] on the vehicle's boot clock
    (seconds) where the telemetry had none: the parts of the log that cover them come first (``first`` in the
    result says what came, the probes and the seconds). Raises LogDownloadError when it stalls for
    good (the partial file stays, for a resume)."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    log_id, size = entry["id"], entry["size"]
    final, part, ranges_path = part_paths(dest, log_id)
    ranges = _resume(part, ranges_path, size)
    resumed = ranges.received
    if resumed:
        say(f"log download: resuming log {log_id} at {resumed / size:.0%} ({_mb(resumed)} of {_mb(size)} MB)")
    t0 = time.monotonic()
    first: dict = {}
    extra = lambda: {"first": first} if first else {}  # noqa: E731
    try:
        with open(part, "r+b" if part.exists() else "w+b") as fh, link.listen("LOG_DATA") as q:
            fh.truncate(size)
            await _fetch(link, q, fh, log_id, size, ranges, ranges_path, say, t0, resumed, budget_s, gaps, first)
    except LogDownloadBudget as exc:
        await link.send("LOG_REQUEST_END", _target(link))  # the vehicle stops streaming and logs again
        seconds = time.monotonic() - t0
        say(f"log download: {exc}")
        return {"file": part.name, "id": log_id, "size": size, "seconds": round(seconds, 3), "received_bytes": exc.received,
                "rate_kB_s": round((exc.received - resumed) / seconds / 1000, 1) if seconds > 0 else None,
                "resumed_from_bytes": resumed, "complete": False, "paused": True, "error": str(exc), **extra()}
    await link.send("LOG_REQUEST_END", _target(link))
    part.replace(final)
    ranges_path.unlink(missing_ok=True)
    final.with_name(final.name + ASSEMBLED_SUFFIX).unlink(missing_ok=True)  # the analysis's file of the parts: the whole is here
    seconds = time.monotonic() - t0
    rate = (size - resumed) / seconds / 1000 if seconds > 0 else None
    say(f"log download: log {log_id} complete, {_mb(size)} MB in {seconds:.1f} s"
        + (f" ({rate:.0f} kB/s)" if rate else "") + f": {final.name}")
    return {"file": final.name, "id": log_id, "size": size, "seconds": round(seconds, 3),
            "rate_kB_s": None if rate is None else round(rate, 1), "resumed_from_bytes": resumed, "complete": True, **extra()}


def _resume(part: Path, ranges_path: Path, size: int) -> Ranges:
    """What an earlier, interrupted download of this log left; nothing if its files do not agree."""
    if not part.exists() or not ranges_path.exists():
        part.unlink(missing_ok=True)
        return Ranges()
    try:
        doc = json.loads(ranges_path.read_text())
        if not isinstance(doc.get("size"), int) or doc["size"] > size:
            raise ValueError("another log")
        # The same size, or larger: the same log, grown since (ArduPilot goes on writing a log for a while after
        # disarming, and SITL after its listing settled: V4.7.0-dev's from 5.43 to 5.44 MB before fetch-log); what came is
        # the same bytes, and the rest is a hole like any other.
        rate = doc.get("rate_B_s")
        return Ranges([[int(a), min(int(b), size)] for a, b in doc["spans"]],
                      float(rate) if isinstance(rate, (int, float)) and rate > 0 else None)
    except (ValueError, KeyError, TypeError, OSError):
        part.unlink(missing_ok=True)
        return Ranges()


class _Receiver:
    """Writes every LOG_DATA of one log as it comes, and measures the stream: when data last came, and the
    vehicle's send rate (offsets advanced per second within one request, lost chunks included)."""

    def __init__(self, q, fh, log_id: int, size: int, ranges: Ranges):
        self.q, self.fh, self.log_id, self.size, self.ranges = q, fh, log_id, size, ranges
        self.last_data = time.monotonic()
        self.got = 0  # bytes newly received
        self.rate: float | None = None  # bytes a second the vehicle streams
        self._stream: tuple[float, int] | None = None  # (when, offset) a lone streaming request was sent
        self.top = 0  # one past the highest byte received

    async def run(self) -> None:
        while True:
            _, m = await self.q.get()
            if int(m["id"]) != self.log_id:
                continue
            ofs, count = int(m["ofs"]), min(int(m["count"]), self.size - int(m["ofs"]), CHUNK)
            now = time.monotonic()
            self.last_data = now
            if count <= 0:
                continue
            self.fh.seek(ofs)
            self.fh.write(bytes(m["data"][:count]))
            before = self.ranges.received
            self.ranges.add(ofs, ofs + count)
            self.got += self.ranges.received - before
            self.top = max(self.top, ofs + count)
            self._measure(now, ofs)

    def begin_stream(self, ofs: int) -> None:
        """A request that streams alone from ``ofs``: its offsets, lost chunks included, give the vehicle's rate."""
        self._stream = (time.monotonic(), ofs)
        self.top = ofs

    def _measure(self, now: float, ofs: int) -> None:
        if self._stream is None:
            return
        t0, o0 = self._stream
        if ofs > o0 and now - t0 > 0.2 and ofs - o0 > 20 * CHUNK:
            rate = (ofs - o0) / (now - t0)  # from the request's first offset: the round trip is a small part of it
            self.rate = self.ranges.rate = rate if self.rate is None else max(self.rate, rate)


async def _fetch(link, q, fh, log_id, size, ranges: Ranges, ranges_path: Path, say, t0, resumed,
                 budget_s: float | None = None, gaps=None, first: dict | None = None) -> None:
    """Selective repeat over a protocol with one request at a time (see :func:`_rounds`); where ``gaps`` (vehicle
    boot seconds, [t_from, t_to]) are given, the parts of the log that cover them come first (:func:`_gaps_first`,
    which fills ``first`` with what it did), then the rest in order."""
    rx = _Receiver(q, fh, log_id, size, ranges)
    rx.rate = ranges.rate  # measured by the download this one resumes, if any
    task = asyncio.create_task(rx.run(), name="log-receiver")
    progress = _Progress(ranges, ranges_path, size, say, t0, resumed)
    deadline = float("inf") if budget_s is None else t0 + budget_s
    d = _Download(link, rx, fh, log_id, size, ranges, ranges_path, progress, t0, budget_s, deadline)
    try:
        if gaps and ranges.holes(size):
            first = first if first is not None else {}
            began = time.monotonic()
            try:
                await _gaps_first(d, gaps, first, say)
            finally:
                first.setdefault("seconds", round(time.monotonic() - began, 3))
        await _rounds(d, lambda: ranges.holes(size))
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


@dataclass
class _Download:
    """One log's download in progress: what every phase of it shares."""

    link: Link
    rx: _Receiver
    fh: object
    log_id: int
    size: int
    ranges: Ranges
    ranges_path: Path
    progress: _Progress
    t0: float
    budget_s: float | None
    deadline: float

    def over_budget(self) -> bool:
        return self.budget_s is not None and time.monotonic() - self.t0 > self.budget_s

    def pause(self) -> None:
        _save(self.ranges_path, self.ranges, self.size)
        raise LogDownloadBudget(self.ranges.received, self.size)

    async def request(self, a: int, b: int) -> None:
        await self.link.send("LOG_REQUEST_DATA", {**_target(self.link), "id": self.log_id, "ofs": a, "count": b - a})

    async def lone(self, a: int, b: int) -> None:
        """[a, b) asked for alone and waited for: until all of it is in, or its stream is over (:func:`_stream_end`:
        4.x drops a request that comes while one streams, so the next must wait for this one's end)."""
        rtt = self.link.health.rtt_median_s or DEFAULT_RTT_S
        self.rx.begin_stream(a)
        await self.request(a, b)
        await _stream_end(self.rx, b, time.monotonic(), rtt, self.progress.tick, self.deadline,
                          done=lambda: not self.ranges.missing(a, b))

    def read(self, a: int, b: int) -> bytes:
        """The received bytes [a, b) from the partial file (no await between the seek and the read: the receiver
        writes into the same file)."""
        self.fh.seek(a)
        return self.fh.read(b - a)


async def _rounds(d: _Download, holes_of) -> None:
    """Until ``holes_of()`` is empty. ArduPilot serves one LOG_REQUEST_DATA at a time and a new one replaces it
    (3.x) or is dropped while one streams (4.x), so the first request streams alone to its end; from then on the
    holes are asked for one after another, each request sent when the one before should be done at the vehicle's
    measured rate, sweeping forward through the log and round again: the stream never waits a round trip per
    hole, and a hole whose answer is overdue (lost either way, cut short by the next request on 3.x, or dropped
    on 4.x for coming while the one before still streamed) is asked for again on the next sweep."""
    link, rx, ranges, size, progress = d.link, d.rx, d.ranges, d.size, d.progress
    last_byte, got_seen, overhead = time.monotonic(), rx.got, REQUEST_OVERHEAD_S
    while True:
        now = time.monotonic()
        holes = holes_of()
        if not holes:
            _save(d.ranges_path, ranges, size)
            return
        if d.over_budget():
            d.pause()
        if rx.got > got_seen:
            got_seen, last_byte = rx.got, now
        elif now - last_byte > MAX_STALLS * STALL_S:
            _save(d.ranges_path, ranges, size)
            raise LogDownloadError(f"log download stopped: no data for {MAX_STALLS * STALL_S:.0f} s at "
                                   f"{ranges.received / size:.0%} ({_mb(ranges.received)} of {_mb(size)} MB); "
                                   f"kept {d.ranges_path.name[:-len('.ranges')]}, `plan-and-fly fetch-log` resumes it")
        rtt = link.health.rtt_median_s or DEFAULT_RTT_S
        if rx.rate is None:  # nothing measured yet: one request streams alone, to its end
            a, b = holes[0]
            rx.begin_stream(a)
            await d.request(a, b)
            await _stream_end(rx, b, time.monotonic(), rtt, progress.tick, d.deadline)
            continue
        # One sweep over the holes as they are now, each request when the one before should be served.
        # Holes closer than what the vehicle streams in one request's overhead go as one.
        requests = merged(holes, min(MERGE_MAX_CHUNKS * CHUNK, max(MERGE_CHUNKS * CHUNK, int(rx.rate * overhead))))
        quiet = max(MIN_QUIET_S, DUE_RTTS * rtt + DUE_MARGIN_S)
        streamed = sum(b - a for a, b in requests) / rx.rate * SPACING_MARGIN
        swept = due = time.monotonic()
        for a, b in requests * copies(streamed, quiet):
            if d.over_budget():
                break
            await d.request(a, b)
            # Paced to the schedule the measured rate gives, slept in steps of a millisecond or more: a
            # sleep per tiny hole would cost more than its stream.
            due += (b - a) / rx.rate * SPACING_MARGIN
            ahead = due - time.monotonic()
            if ahead > PACE_STEP_S:
                # One request may stream a long hole for seconds (a gap's part, the rest in order): slept in steps with
                # progress between, never past the budget.
                while ahead > PACE_STEP_S and time.monotonic() < d.deadline:
                    await asyncio.sleep(max(0.0, min(ahead, PACE_TICK_S, d.deadline - time.monotonic())))
                    progress.tick()
                    ahead = due - time.monotonic()
            else:
                await asyncio.sleep(0)  # the receiver's turn
                if ahead < -PACE_STEP_S:
                    due = time.monotonic()  # behind schedule (a busy machine): no burst to catch up
            progress.tick()
        if len(requests) > 10:  # what one request costs here beyond its stream
            overhead = max(0.0, (time.monotonic() - swept - streamed * copies(streamed, quiet)) / len(requests))
        # The sweep's last answers, before the holes are looked at again (no answer still in flight is asked twice).
        await _until_quiet(rx, time.monotonic(), quiet, progress.tick, d.deadline)


async def _gaps_first(d: _Download, gaps, first: dict, say) -> None:
    """The parts of the log that cover the telemetry gaps (vehicle boot seconds), found by time without what comes
    before them: the head (until its FMT messages end: mission.dataflash.head_formats), a window at the end,
    then small windows where interpolation over the offsets puts each gap's start and end less GAP_MARGIN_S
    (mission.dataflash.TimeSearch, at most MAX_PROBES windows in all); then those byte ranges, in rounds as the
    rest. Every byte a probe brings is kept like any other. ``first`` gets what was done (run.json)."""
    from ..dataflash import DataflashLayoutError, TimeSearch, head_formats, times

    t_start = time.monotonic()
    gaps = sorted((float(a), float(b)) for a, b in gaps)[:MAX_GAPS]
    first.update(gaps_boot_s=[[round(a, 3), round(b, 3)] for a, b in gaps], probes=0, ranges=[], bytes=0, complete=False)
    size, ranges = d.size, d.ranges

    def prefix_end() -> int:
        return ranges.spans[0][1] if ranges.spans and ranges.spans[0][0] == 0 else 0

    want = min(size, HEAD_BYTES)
    for _ in range(HEAD_TRIES):  # the head, grown until its FMT messages are seen to end
        if d.over_budget():
            d.pause()
        missing = ranges.missing(0, want)
        if missing:
            await d.lone(missing[0][0], want)  # from the first byte not yet in (a chunk the link lost, or the growth)
        got = prefix_end()
        try:
            formats, fmt_end = head_formats(d.read(0, got))
        except DataflashLayoutError as exc:
            first["skipped"] = str(exc)
            say(f"log download: the gaps cannot be found by time ({exc}); the log comes in order")
            return
        if fmt_end is not None or got >= size:
            break
        if got >= want:
            want = min(size, want * 2)
    else:
        first["skipped"] = f"the head's FMT messages did not end within {_mb(want)} MB"
        say(f"log download: {first['skipped']}; the log comes in order")
        return
    search = TimeSearch(size, PROBE_BYTES)
    search.add(times(d.read(0, prefix_end()), formats))

    async def probe(ofs: int) -> int:
        """A window at ``ofs``, its missing part asked again while some of it is missing (a lost request, or lost
        chunks: a window cut by a loss may hold no whole message), PROBE_TRIES times at most; returns how many
        new (offset, time) points it gave."""
        ofs = max(0, min(ofs, size - PROBE_BYTES))
        end = min(size, ofs + PROBE_BYTES)
        for _ in range(PROBE_TRIES):
            missing = ranges.missing(ofs, end)
            if not missing or first["probes"] >= MAX_PROBES or d.over_budget():
                break
            first["probes"] += 1
            await d.lone(missing[0][0], missing[-1][1])
        before = len(search.offsets)
        for a, b in ranges.spans_within(ofs, min(size, ofs + PROBE_BYTES)):
            search.add(times(d.read(a, b), formats, a))
        return len(search.offsets) - before

    await probe(size - PROBE_BYTES)  # the end's time: interpolation needs both ends
    rate = _log_rate(search)
    tolerance = max(2 * PROBE_BYTES, int(rate * GAP_MARGIN_S / 2)) if rate else 4 * WINDOW
    spans = []
    for a, b in gaps:
        lo_us, hi_us = int((a - GAP_MARGIN_S) * 1e6), int((b + GAP_MARGIN_S) * 1e6)
        for target in (lo_us, hi_us):
            while first["probes"] < MAX_PROBES and not d.over_budget():
                at = search.next_probe(target, tolerance)
                # A window with no timed message in it (all of it in, or as much as its tries brought): the next one.
                if at is None or not (await probe(at) or await probe(at + PROBE_BYTES)):
                    break
        spans.append(list(search.span(lo_us, hi_us)))
    if d.over_budget():
        d.pause()
    wanted = Ranges()
    for a, b in spans:
        wanted.add(a, b)
    first.update(ranges=wanted.spans, bytes=wanted.received, head_bytes=prefix_end())
    await _rounds(d, lambda: [h for a, b in wanted.spans for h in ranges.missing(a, b)])
    first.update(complete=True, seconds=round(time.monotonic() - t_start, 3), received_bytes=ranges.received)
    where = ", ".join(f"{a / 1e6:.2f}-{b / 1e6:.2f}" for a, b in wanted.spans[:4]) + (" ..." if len(wanted.spans) > 4 else "")
    say(f"log download: the parts covering {len(gaps)} telemetry gap(s) are in: {wanted.received / 1000:.0f} kB at {where} MB "
        f"of {_mb(size)}, found with {first['probes']} probe(s), {first['seconds']:.1f} s")


def _log_rate(search) -> float | None:
    """Log bytes per second of vehicle time, from the first and last points known."""
    if len(search.offsets) < 2 or search.times[-1] <= search.times[0]:
        return None
    return (search.offsets[-1] - search.offsets[0]) / ((search.times[-1] - search.times[0]) / 1e6)


async def _stream_end(rx, end: int, sent: float, rtt: float, tick, deadline: float, done=None) -> None:
    """Until the lone stream is over: its very last chunk came; or quiet for a few round trips once its last chunks
    came (a burst may take the very last ones), or quiet for STREAM_STALL_S short of its end. A stall mid-stream (a busy machine, the
    link gone for a moment) is not its end: 4.x ignores a LOG_REQUEST_DATA while it streams, 3.x cuts the
    stream short for it, so a sweep begun early costs the rest of the stream either way."""
    short, stall = max(MIN_QUIET_S, QUIET_RTTS * rtt), max(STREAM_STALL_S, STALL_RTTS * rtt)

    def over() -> bool:  # its very last chunk came (the vehicle sends them in order), or all that was wanted is in
        return rx.top >= end or (done is not None and done())

    while time.monotonic() < deadline:
        await _until_quiet(rx, sent, short, tick, deadline, over)
        if over() or rx.top >= end - TAIL_CHUNKS * CHUNK or time.monotonic() - max(rx.last_data, sent) >= stall:
            return
        await asyncio.sleep(short / 5)
        tick()


async def _until_quiet(rx, sent: float, quiet: float, tick, deadline: float = float("inf"), done=None) -> None:
    """Until no LOG_DATA came for ``quiet`` seconds (counted from ``sent`` at the earliest), or ``deadline``
    (the budget: a long log's first stream over a slow link must not hold the user), or ``done()``."""
    while time.monotonic() - max(rx.last_data, sent) < quiet and time.monotonic() < deadline:
        if done is not None and done():
            return
        await asyncio.sleep(quiet / 5)
        tick()


def copies(streamed: float, quiet: float) -> int:
    """How many times a sweep's requests go out, one round after another: once while streaming them takes longer
    than the wait for their last answers; more (up to MAX_COPIES) where the sweep is that short, a few last
    holes at the end: the wait is paid either way, and a hole lost again costs a whole sweep more."""
    return max(1, min(MAX_COPIES, int(quiet / streamed) if streamed > 0 else MAX_COPIES))


def merged(holes: list[tuple[int, int]], merge: int) -> list[tuple[int, int]]:
    """The holes as request ranges: holes closer than ``merge`` bytes go as one."""
    out: list[list[int]] = []
    for a, b in holes:
        if out and a - out[-1][1] < merge:
            out[-1][1] = b
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


@dataclass
class _Progress:
    """The .ranges file kept current (a cut-off download resumes from it), and progress every few seconds."""

    ranges: Ranges
    path: Path
    size: int
    say: object
    t0: float
    resumed: int
    shown: float = field(default_factory=time.monotonic)
    saved: float = field(default_factory=time.monotonic)

    def tick(self) -> None:
        now = time.monotonic()
        if now - self.saved >= 1.0:
            _save(self.path, self.ranges, self.size)
            self.saved = now
        if now - self.shown >= PROGRESS_EVERY_S:
            self.shown = now
            got = self.ranges.received
            rate = (got - self.resumed) / (now - self.t0) / 1000
            self.say(f"log download: {got / self.size:.0%} ({_mb(got)} of {_mb(self.size)} MB, {rate:.0f} kB/s)")


def _save(path: Path, ranges: Ranges, size: int) -> None:
    path.write_text(json.dumps({"size": size, "spans": ranges.spans, "rate_B_s": ranges.rate}))


def _mb(n: int) -> str:
    return f"{n / 1e6:.2f}"
