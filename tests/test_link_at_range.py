"""A Solo at the edge of its Wi-Fi, against the loopback test vehicle: every exchange of a whole flight
through sitl.linkloss.LossyRelay (Gilbert-Elliott burst loss and delay with jitter, each way, MAVLink 1
only as SoloLink), with plan-and-fly listening on UDP as for `--udp solo`."""
from __future__ import annotations

import json

import pytest

from fakevehicle import FakeVehicle
from logvehicle import LogVehicle
from mission.cli import main
from mission_plans import AROUND, HOME, write_plan
from sitl.linkloss import Channel, LossyRelay
from sitl_support import free_udp_port

SPEEDUP = 10.0
# The test vehicle is ArduCopter 4.7: no FENCE_POINT, so it never answers the FENCE_TOTAL probe and every flight is
# fenced with the altitude and a circle; the probe waits 1 s for the answer that never comes, not the default 5.
PROBE = ("--fence-probe-wait", "1")


def lossy(loss: float, delay: float = 0.1, seed: int = 0) -> tuple[Channel, Channel]:
    """Down (vehicle to GCS) and up channels: ``loss`` in bursts of 3 frames, ``delay`` +- 20 % (vehicle s)."""
    return (Channel(loss=loss, burst=3, delay=delay, jitter=0.2 * delay, seed=seed),
            Channel(loss=loss, burst=3, delay=delay, jitter=0.2 * delay, seed=seed + 1))


def fly_at_range(tmp_path, down, up, *extra, vehicle_cls=FakeVehicle, faults: dict | None = None, speedup=SPEEDUP,
                 **vehicle_kw):
    """A flight of the small plan through the relay; ``faults``: the test vehicle's fault attributes. A test that
    waits on the ground flies at a lower ``speedup``: a busy machine's stall of a tenth of a second would be a
    second-long telemetry gap of the test vehicle's clock at 10x."""
    plan = write_plan(tmp_path / "in", AROUND)
    out = tmp_path / "run"
    gcs_port = free_udp_port()
    with LossyRelay(gcs_port, down, up, udp=True, time_scale=speedup, mavlink1_only=True) as relay:
        vehicle = vehicle_cls(home=HOME, time_scale=speedup, udp_to=("127.0.0.1", relay.vehicle_port), mavlink1=True,
                              **vehicle_kw)
        for name, value in (faults or {}).items():
            setattr(vehicle, name, value)
        with vehicle:
            code = main(["--udp", f"127.0.0.1:{gcs_port}", "--plan", str(plan), "--out", str(out), "--no-progress", *PROBE,
                         *extra])
        stats = relay.stats()
    return code, out, json.loads((out / "run.json").read_text()), vehicle, stats


def test_a_whole_flight_through_a_link_losing_30_percent_each_way(tmp_path):
    down, up = lossy(0.3)
    code, out, run, vehicle, stats = fly_at_range(tmp_path, down, up, "--yes", "--no-log-download")
    assert stats["vehicle_to_gcs"]["lost"] > 0 and stats["gcs_to_vehicle"]["lost"] > 0  # the link did lose frames
    assert code == 0, run.get("error")
    assert run["verify"]["verified"] and run["flight"]["done"] and not vehicle.armed
    assert vehicle.errors == []


def test_a_lost_final_mission_ack_costs_no_attempt(tmp_path):
    """The vehicle stored the whole mission and its MISSION_ACK was lost: a listing shows the new count, the
    read-back verifies it, and the first attempt stands (before: it waited out its 30 s and began again)."""
    code, out, run, vehicle, _ = fly_at_range(tmp_path, Channel(), Channel(), "--yes", "--no-log-download",
                                              faults=dict(lose_upload_acks=1))
    assert code == 0, run.get("error")
    assert [a["attempt"] for a in run["verify"]["attempts"]] == [1] and run["verify"]["verified"]
    assert vehicle.got("MISSION_COUNT") and len(vehicle.got("MISSION_REQUEST_LIST")) >= 2  # the probe, then the read-back


def test_a_start_whose_acks_are_lost_counts_once_the_flight_shows(tmp_path):
    code, out, run, vehicle, _ = fly_at_range(tmp_path, Channel(), Channel(), "--yes", "--no-log-download",
                                              faults=dict(lose_command_acks={300: 20}))
    assert code == 0, run.get("error")
    start = run["flight"]["start"]
    assert "ACCEPTED" not in start["acks"] and vehicle.lose_command_acks[300] < 20  # no ack ever came back
    assert start["shown_by"].startswith(("climbing", "mission item"))


def test_an_accepted_start_that_never_shows_is_asked_again(tmp_path):
    """As seen at 30 % loss: ACCEPTED, and the vehicle sat armed in AUTO on the ground."""
    code, out, run, vehicle, _ = fly_at_range(tmp_path, Channel(), Channel(), "--yes", "--no-log-download",
                                              faults=dict(ignore_starts=1), speedup=3.0)
    assert code == 0, run.get("error")
    assert run["flight"]["start"]["tries"] == 2 and len(vehicle.commands(300)) >= 2


def test_a_vehicle_that_disarms_itself_on_the_ground_is_said_at_once(tmp_path, capsys):
    """It never takes off and disarms itself (ArduCopter's auto-disarm): one line, and no limit waited out."""
    code, out, run, vehicle, _ = fly_at_range(tmp_path, Channel(), Channel(), "--yes", "--no-log-download",
                                              faults=dict(ignore_starts=100, auto_disarm_s=2.0))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "Disarming motors" in err[0], err
    assert "longer than" not in err[0] and not vehicle.armed
    assert run["flight"]["wall_s"] < run["flight"]["limit_vehicle_s"]  # the answer was known: nothing waited out


def test_a_link_losing_half_its_frames_is_refused_before_take_off(tmp_path, capsys):
    down, up = lossy(0.5)
    code, out, run, vehicle, stats = fly_at_range(tmp_path, down, up, "--yes", "--no-log-download")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1, err
    assert vehicle.commands(400) == [] and not vehicle.armed  # never armed


def test_link_health_counts_lost_frames_from_sequence_numbers():
    from mission.vehicle.linkhealth import LinkHealth, assess

    h = LinkHealth()
    seqs = [s % 256 for s in range(250, 250 + 400) if s % 10 != 3]  # every tenth lost, across the wrap at 255
    for i, s in enumerate(seqs):
        h.frame(s, now=1000.0 + i * 0.01)
    h.frame(seqs[-1], now=1005.0)  # a duplicate: not a loss, nor a frame
    assert h.lost == 40 and h.frames == len(seqs) + 40
    assert h.down_loss == pytest.approx(0.1, abs=0.005) and h.longest_silence_s == pytest.approx(5.0 - 0.01 * (len(seqs) - 1))
    for answered in [True] * 6 + [False] * 4:
        h.request(answered)
    assert h.up_loss == pytest.approx(1 - 0.6 / 0.9, abs=0.01)
    assert assess(h) == ("ok", None)  # the measured 10 % is not over WARN, and the uplink's estimate is not judged
    clean = LinkHealth()
    for i in range(300):
        clean.frame(i % 256, now=i * 0.01)
    assert assess(clean) == ("ok", None)


def _served_logs(tmp_path) -> dict[int, bytes]:
    from test_log_download import logs

    return logs(tmp_path)


def test_the_log_comes_whole_through_burst_loss_and_the_analysis_checks_it(tmp_path):
    served = _served_logs(tmp_path)
    down, up = lossy(0.1, delay=0.05)
    code, out, run, vehicle, stats = fly_at_range(tmp_path, down, up, "--yes", vehicle_cls=LogVehicle, logs=served,
                                                  log_rate=2000.0)
    assert code == 0, run.get("error")
    got = run["log_download"]
    assert got["complete"] and (out / "log2.BIN").read_bytes() == served[2]
    assert stats["vehicle_to_gcs"]["lost"] > 0
    # Rounds, not a round trip per hole: far fewer requests than the chunks the link lost.
    assert len(vehicle.log_requests) < 0.5 * stats["vehicle_to_gcs"]["lost"]
    assert json.loads((out / "report.json").read_text())["dataflash_check"]["mission_matches_upload"] is True
    assert run["link_health"]["downlink_loss"] > 0.02


def test_the_log_download_pauses_at_its_budget_and_fetch_log_goes_on(tmp_path, capsys):
    served = _served_logs(tmp_path)
    plan = write_plan(tmp_path / "in", AROUND)
    out = tmp_path / "run"
    gcs_port = free_udp_port()
    down, up = lossy(0.0, delay=0.05)  # a slow link (150 chunks a second), not a lossy one: the budget is what is tested
    with LossyRelay(gcs_port, down, up, udp=True, time_scale=SPEEDUP, mavlink1_only=True) as relay:
        with LogVehicle(home=HOME, time_scale=SPEEDUP, udp_to=("127.0.0.1", relay.vehicle_port), mavlink1=True, logs=served,
                        log_rate=150.0) as vehicle:
            code = main(["--udp", f"127.0.0.1:{gcs_port}", "--plan", str(plan), "--out", str(out), "--no-progress", "--yes",
                         "--log-budget", "1", *PROBE])
            run = json.loads((out / "run.json").read_text())
            text = capsys.readouterr().out
            assert code == 0, run.get("error")
            paused = run["log_download"]
            assert paused["complete"] is False and paused["paused"] and 0 < paused["received_bytes"] < len(served[2])
            assert (out / "log2.BIN.part").exists() and "fetch-log" in text and (out / "report.json").exists()
            vehicle.log_rate = 3000.0
            assert main(["fetch-log", str(out), "--udp", f"127.0.0.1:{gcs_port}"]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["log_download"]["complete"] and run["log_download"]["resumed_from_bytes"] >= paused["received_bytes"]
    assert (out / "log2.BIN").read_bytes() == served[2]


def test_a_vehicle_that_disarms_itself_while_a_slow_link_starts_it_is_armed_and_started_again(tmp_path):
    """Seen on V4.7.0-dev SITL at 30 % loss: armed, the mode change's acks lost, ArduCopter's auto-disarm (10 s on
    the ground; 2 s of wall time at speed-up 5) came first, and five ACCEPTED MISSION_STARTs of a disarmed vehicle
    showed nothing. Now: armed again, started again, flown."""
    code, out, run, vehicle, _ = fly_at_range(tmp_path, Channel(), Channel(), "--yes", "--no-log-download",
                                              faults=dict(lose_command_acks={176: 10}, auto_disarm_s=6.0), speedup=3.0)
    assert code == 0, run.get("error")
    assert run["flight"]["start"]["attempts"] == 2 and len(vehicle.commands(400)) >= 2
    assert run["flight"]["done"] and not vehicle.armed
