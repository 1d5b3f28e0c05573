"""The vehicle's DataFlash log, downloaded after landing and with ``plan-and-fly fetch-log`` (issue 23, item 2).

Against the loopback test vehicle serving logs as ArduPilot does (tests/logvehicle.py), over MAVLink 2
(MAVSDK, TCP) and over MAVLink 1 (pymavlink, the SoloLink stand-in on UDP), with lost chunks and a link
that goes quiet mid-download. The log served is a synthetic DataFlash flight of the plan (tests/synthetic_logs.py),
so the analysis's log check runs on what was downloaded.
"""
from __future__ import annotations

import json
import math
import random

import pytest

from logvehicle import LogVehicle
from mission.cli import main
from mission.items import DEFAULT_END, DEFAULT_SPEED_M_S, build_mission
from mission.vehicle import logdownload
from mission_plans import AROUND, HOME, plan_doc, write_plan
from mstlbo.world.scenario import scenario_from_dict
from sitl_support import free_udp_port
from synthetic_logs import dataflash_flight


def flight_log(tmp_path) -> bytes:
    """The DataFlash log of this plan's flight, with the mission the CLI uploads (default speed and end)."""
    doc = plan_doc(AROUND)
    items = build_mission(doc["waypoints"], DEFAULT_SPEED_M_S, DEFAULT_END)
    path, _ = dataflash_flight(doc, scenario_from_dict(doc["scenario"]), tmp_path / "served.BIN", mission_items=items)
    return path.read_bytes()


def logs(tmp_path) -> dict[int, bytes]:
    return {1: random.Random(1).randbytes(7000), 2: flight_log(tmp_path)}  # 2, the newest: the flight's


def fly(tmp_path, vehicle_args: list[str], *extra):
    plan = write_plan(tmp_path / "in", AROUND)
    out = tmp_path / "run"
    code = main([*vehicle_args, "--plan", str(plan), "--out", str(out), "--no-progress", "--yes", *extra])
    return code, out, json.loads((out / "run.json").read_text())


def _downloaded(out, served: bytes, run: dict, vehicle) -> None:
    got = run["log_download"]
    assert got["complete"] and got["file"] == "log2.BIN" and got["size"] == len(served)
    assert (out / "log2.BIN").read_bytes() == served  # byte for byte, the lost chunks and the quiet link made good
    assert not list(out.glob("*.part")) and not list(out.glob("*.ranges"))
    assert vehicle.log_ends == 1 and len(vehicle.log_requests) > 1  # the holes were asked for again
    report = json.loads((out / "report.json").read_text())
    check = report["dataflash_check"]
    assert check["file"] == "log2.BIN" and check["mission_matches_upload"] is True  # the log check ran on it


def test_the_flight_log_is_downloaded_after_landing_over_mavlink2(tmp_path, capsys):
    served = logs(tmp_path)
    with LogVehicle(home=HOME, time_scale=10.0, logs=served, log_drop=0.05, log_pause=(20_000, 2.5)) as v:
        v.still_writing = 2  # the flight's log grows for two listings after landing: its final size is waited for
        code, out, run = fly(tmp_path, ["--connect", v.url])
    assert v.log_lists >= 4  # two growing, two that agree
    assert code == 0, run.get("error")
    assert run["vehicle_lock"]["backend"] == "mavsdk"
    _downloaded(out, served[2], run, v)
    text = capsys.readouterr().out
    assert "log download: log 2 of 2" in text and "log download: log 2 complete" in text
    assert any(line.startswith("log download: ") and "%" in line for line in text.splitlines())  # progress


def test_the_flight_log_is_downloaded_over_mavlink1(tmp_path):
    """The SoloLink stand-in: MAVLink 1 frames only, over UDP, at a tenth of TCP's rate."""
    served = logs(tmp_path)
    port = free_udp_port()
    with LogVehicle(home=HOME, time_scale=10.0, udp_to=("127.0.0.1", port), mavlink1=True, logs=served, log_drop=0.05,
                    log_rate=300.0) as v:
        # 4.7 over MAVLink 1: its FENCE_TOTAL probe is never answered (altitude and circle); 1 s for that, not 5
        code, out, run = fly(tmp_path, ["--udp", f"127.0.0.1:{port}"], "--fence-probe-wait", "1")
    assert code == 0, run.get("error")
    assert run["vehicle_lock"]["backend"] == "pymavlink" and v.dropped_mavlink2 == 0
    _downloaded(out, served[2], run, v)


def test_no_log_download_and_fetch_log_resumes_later(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(logdownload, "STALL_S", 0.4)  # so that the test's dead link is given up on in seconds
    monkeypatch.setattr(logdownload, "MAX_STALLS", 4)
    served = logs(tmp_path)
    with LogVehicle(home=HOME, time_scale=10.0, logs=served, log_pause=(15_000, math.inf)) as v:
        code, out, run = fly(tmp_path, ["--connect", v.url], "--no-log-download")
        assert code == 0 and "log_download" not in run and not list(out.glob("log*"))
        assert v.log_requests == []
        capsys.readouterr()
        # The link dies for the log after 15 kB: the command says so in one line, exit 1, the part kept.
        assert main(["fetch-log", str(out)]) == 1
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "log download stopped" in err and "fetch-log" in err
        part = json.loads((out / "log2.BIN.ranges").read_text())
        assert part["size"] == len(served[2]) and 0 < part["spans"][0][1] <= 15_000
        assert json.loads((out / "run.json").read_text())["log_download"]["complete"] is False
        v._quiet_until = 0.0  # the link is back
        assert main(["fetch-log", str(out)]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["log_download"]["resumed_from_bytes"] == part["spans"][0][1]  # went on from where it stopped
    assert (out / "log2.BIN").read_bytes() == served[2]
    assert json.loads((out / "report.json").read_text())["dataflash_check"]["mission_matches_upload"] is True
    assert "log check: the mission in log2.BIN matches the upload" in capsys.readouterr().out


def test_fetch_log_without_a_vehicle_to_ask_is_refused_in_one_line(tmp_path, capsys):
    (tmp_path / "run.json").write_text(json.dumps({"status": "ok", "vehicle": "sitl"}))
    assert main(["fetch-log", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "run.json: vehicle" in err


def test_ranges_merge_and_holes():
    r = logdownload.Ranges()
    for a, b in ((90, 180), (0, 90), (270, 360), (100, 120)):
        r.add(a, b)
    assert r.spans == [[0, 180], [270, 360]] and r.received == 270
    assert r.holes(400) == [(180, 270), (360, 400)] and r.holes(360) == [(180, 270)]


def test_ranges_count_what_they_cover_as_chunks_come_in_any_order():
    """The received count is kept as chunks are added (not summed over the spans per chunk): it must still be
    the bytes covered, whatever the overlaps, repeats and order, and from a resumed file's spans."""
    rng = random.Random(7)
    covered = bytearray(20_000)
    r = logdownload.Ranges([[1000, 1900], [5000, 5090]])
    covered[1000:1900] = b"\x01" * 900
    covered[5000:5090] = b"\x01" * 90
    for _ in range(3000):
        a = rng.randrange(0, 19_000)
        b = a + rng.choice((90, 90, 90, 45, 180, 900))
        r.add(a, b)
        covered[a:b] = b"\x01" * (b - a)
        assert r.received == sum(covered)
    assert r.holes(len(covered)) == [(i, j) for i, j in _runs(covered, 0)]


def _runs(flags: bytearray, value: int):
    i = 0
    while i < len(flags):
        if flags[i] == value:
            j = i
            while j < len(flags) and flags[j] == value:
                j += 1
            yield i, j
            i = j
        else:
            i += 1


@pytest.mark.parametrize("armed", [True])
def test_no_log_is_asked_of_an_armed_vehicle(tmp_path, armed):
    """ArduPilot serves logs disarmed only, and a flying vehicle is not to be busied: nothing is asked."""
    import asyncio

    from mission.cli.fetchlog import vehicle_log
    from mission.vehicle.connect import open_link

    async def ask(v):
        link = await open_link(v.url, 10.0)
        try:
            v.armed = armed
            await link.wait_message("HEARTBEAT", lambda m: bool(m["base_mode"] & 128), 5.0, fresh=True)
            return await vehicle_log(link, tmp_path)
        finally:
            await link.close()

    with LogVehicle(home=HOME, time_scale=10.0, logs={1: b"x" * 500}) as v:
        found = asyncio.run(ask(v))
        assert not found["complete"] and "not seen disarmed" in found["error"]
        assert v.log_requests == [] and not any(n == "LOG_REQUEST_LIST" for n, _ in v.received)


def test_listings_lost_in_a_burst_are_asked_again_for_the_budget_not_six_times(tmp_path):
    """Seen on 4.0.7 SITL at 30 % burst loss, 100 ms each way: six LOG_REQUEST_LISTs lost in a row, and the
    flight's log was given up ("did not answer LOG_REQUEST_LIST (6 tries in 9 s)") with 300 s of budget left.
    Here the listing that confirms the log's size (the second) and the six after it are lost: seven in a row.
    (A later listing lost whole for LIST_WITHIN_S would keep the first: the log is there.)"""
    import asyncio

    from mission.cli.fetchlog import vehicle_log
    from mission.vehicle.connect import open_link

    served = random.Random(4).randbytes(20_000)

    async def fetch(v):
        link = await open_link(v.url, 10.0)
        try:
            await link.timesync()  # the round trip measured: the listing is asked again after four of them
            async with asyncio.timeout(5.0):
                while link.health.rtt_median_s is None:
                    await asyncio.sleep(0.05)
            return await vehicle_log(link, tmp_path, budget_s=30.0)
        finally:
            await link.close()

    with LogVehicle(home=HOME, time_scale=10.0, logs={1: served}, log_rate=5000.0, deaf_lists=range(2, 9),
                    timesync=True) as v:
        got = asyncio.run(fetch(v))
        assert v.log_lists >= 9, v.log_lists  # asked until the size was confirmed
        assert got["complete"] and (tmp_path / "log1.BIN").read_bytes() == served, got


def test_a_stall_mid_stream_is_waited_out_not_swept_over(tmp_path):
    """A stream that stops for a moment and goes on (a busy vehicle or ground station) is not over: 4.x drops a
    request that comes while it streams (3.x cuts the stream short for it), so sweeping early costs the rest of
    the stream. Seen on V4.7.0-dev SITL at 10 % loss, speed-up 5: the first stream 'ended' at 3.3 of 5 MB and the
    sweep that followed was ignored while the stream went on."""
    import asyncio

    from mission.vehicle.connect import open_link

    served = random.Random(3).randbytes(200_000)

    async def fetch(v):
        link = await open_link(v.url, 10.0)
        try:
            entry = (await logdownload.list_logs(link))[-1]
            return await logdownload.download_log(link, entry, tmp_path, say=lambda *a: None, budget_s=60)
        finally:
            await link.close()

    with LogVehicle(home=HOME, time_scale=10.0, logs={1: served}, log_rate=5000.0, log_stall=(60_000, 0.6),
                    busy_ignores=True) as v:
        got = asyncio.run(fetch(v))
        assert v.log_stall is None  # the stall happened
        assert got["complete"] and (tmp_path / "log1.BIN").read_bytes() == served
        assert v.ignored_requests == 0 and len(v.log_requests) == 1  # one request, streamed to its end


def test_a_short_sweep_goes_out_more_than_once_a_long_one_once():
    """The last few holes: the wait for their answers is paid anyway, so their requests fill it (a hole lost again
    costs a sweep more); a sweep that streams longer than that wait goes once."""
    quiet = 0.24
    assert logdownload.copies(streamed=0.001, quiet=quiet) == logdownload.MAX_COPIES
    assert logdownload.copies(streamed=0.1, quiet=quiet) == 2
    assert logdownload.copies(streamed=1.5, quiet=quiet) == 1
    assert logdownload.merged([(0, 90), (180, 270), (2000, 2090)], 200) == [(0, 270), (2000, 2090)]
