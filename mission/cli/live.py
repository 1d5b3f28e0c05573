"""``--live [URL]``: the flight streamed to a rerun viewer while it flies (mission.analysis.live).

On by default where a display is and a person runs it (stdout a terminal): a viewer is spawned; ``--live URL`` streams to a running viewer or
server instead (``rerun --port P``, ``rerun --serve-web``: ``rerun+http://HOST:PORT/proxy``), so that
another laptop or a browser can watch; ``--no-viewer`` means no stream. The stream starts when the
link has its first heartbeat and ends after the flight. The flight's side is one small task: it
listens to the link and offers each message to the stream's bounded queue (``put_nowait``); the
stream's own thread does the rest.
"""
from __future__ import annotations

import asyncio
import re
import sys

from ..analysis.viewer import has_display, viewer_executable
from .common import UsageError, say

SPAWN = "spawn"  # --live without a URL
STREAMED = ("GLOBAL_POSITION_INT", "SIM_STATE", "HEARTBEAT", "MISSION_CURRENT", "STATUSTEXT",
            "CAMERA_FEEDBACK")  # each photo the vehicle takes (every ArduCopter generation sends one per photo)
LINK_CHECK_S = 0.5
LINK_LOST_S = 5.0  # as the flight's own rule (mission.vehicle.fly.TELEMETRY_SILENCE_S)
LINK_HEALTH_EVERY_S = 5.0  # the link's loss, round trip and silences into the viewer's status log
URL_FORM = re.compile(r"^(rerun|rerun\+https?)://[^/\s]+/proxy$")


def add_options(group) -> None:
    group.add_argument("--live", nargs="?", const=SPAWN, metavar="URL",
                       help="stream the flight to a rerun viewer while it flies: without URL spawn one (the default "
                            "where a display is, run from a terminal); with URL a running viewer or server, rerun+http://HOST:PORT/proxy "
                            "(what `rerun --port P` and `rerun --serve-web` listen on)")


def live_target(args) -> str | None:
    """SPAWN, a viewer's URL, or None (no stream); UsageError for contradictory or malformed options."""
    live = getattr(args, "live", None)
    if args.no_viewer:
        if live is not None:
            raise UsageError("--live and --no-viewer contradict each other: give one of them")
        return None
    if live is None:  # the default: a viewer where one can be shown, to a person at a terminal (not a script's run)
        return SPAWN if has_display() and sys.stdout.isatty() and viewer_executable() else None
    if live == SPAWN:
        if not has_display():
            raise UsageError("--live without URL spawns a viewer, and there is no display (DISPLAY/WAYLAND_DISPLAY unset): "
                             "give a viewer's URL, rerun+http://HOST:PORT/proxy")
        if viewer_executable() is None:
            raise UsageError("--live: no rerun viewer found (rerun-sdk's rerun_cli or `rerun` on PATH)")
        return SPAWN
    if not URL_FORM.match(live):
        raise UsageError(f"--live: {live!r} is not a rerun viewer's URL; expected rerun+http://HOST:PORT/proxy")
    return live


def start_live(job, link):
    """The stream and its feeding task for this flight, or (None, None) where --live is off."""
    target = job.args.live_target
    if target is None:
        return None, None
    from ..analysis.live import FlightClock, LiveStream
    from ..items import waypoint_seqs

    first, goal = waypoint_seqs(job.items)
    clock = FlightClock(t0_ms=lambda: job.recorder.t0_ms if job.recorder is not None else None,
                        truth_reference=lambda: job.recorder.truth.reference_amsl if job.recorder is not None
                        and job.recorder.truth is not None else None,
                        mode_name=link.mode_name, first_seq=first, goal_seq=goal)
    stream = LiveStream(job.doc, job.scenario, job.path_enu, clock, None if target == SPAWN else target,
                        executable=viewer_executable()).start()
    say(f"live: streaming the flight to {'a rerun viewer spawned here' if target == SPAWN else target}")
    job.record["live"] = {"target": target}
    return stream, asyncio.get_running_loop().create_task(feed(link, stream))


async def feed(link, stream) -> None:
    """Every streamed message as it arrives, and the link's state when it changes: offered, never awaited on."""
    import time

    from ..analysis.text import link_line
    from ..vehicle.linkhealth import assess

    lost, next_health = False, time.monotonic() + LINK_HEALTH_EVERY_S
    with link.listen(*STREAMED) as q:
        for name in ("HEARTBEAT", "GLOBAL_POSITION_INT"):  # what the link had before this task listened
            if name in link.heard.latest:
                stream.offer(name, link.heard.latest[name])
        while True:
            try:
                async with asyncio.timeout(LINK_CHECK_S):
                    name, m = await q.get()
                stream.offer(name, m)
            except TimeoutError:
                pass
            silence = link.silence_s("HEARTBEAT")  # inf: none heard yet (that is no loss)
            if (LINK_LOST_S <= silence < float("inf")) != lost:
                lost = not lost
                text = f"link: no heartbeat for {silence:.0f} s" if lost else "link: telemetry back"
                stream.offer("LINK", {"lost": lost, "text": text})
            if time.monotonic() >= next_health:
                next_health = time.monotonic() + LINK_HEALTH_EVERY_S
                stream.offer("LINK", {"lost": assess(link.health)[0] != "ok", "text": link_line(link.health.to_dict())})


async def stop_live(job, stream, task) -> None:
    """End the feeding task, then let the stream finish (bounded: CLOSE_WAIT_S); its figures go into run.json."""
    if stream is None:
        return
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    stats = await asyncio.to_thread(stream.close)
    job.record["live"].update(stats)
    note = f"; {stats['dropped']} of {stats['offered']} messages dropped (the viewer fell behind)" if stats["dropped"] else ""
    say(f"live: stream ended{note}" + (f"; {stats['error']}" if stats["error"] else ""))
