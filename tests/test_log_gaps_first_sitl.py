"""Real ArduCopter SITL behind the SoloLink stand-in (MAVLink 1, UDP) made lossy, latent and slow (sitl.linkloss),
the link cut for 5 s mid-mission, and a log budget too short for the whole log: the parts of SITL's own DataFlash log that cover the cut come first, found by
time with a few probes, the report fills the gap from them, and fetch-log completes the log (issue 28, item 3).
Skipped without a SITL binary; the figures are printed (``pytest -s``) for the docs."""
import json
import subprocess

import pytest

from sitl.linkloss import Channel
from sitl_support import free_instance, free_udp_port, processes_in
from sololink import cut_for, solo_stand_in
from test_solo_sitl import CLI, START, built_in_plan, fly, mid_mission  # noqa: F401 (built_in_plan: a fixture)

pytestmark = [pytest.mark.sitl, pytest.mark.slow]
# A Solo at range: 10 % burst loss, 50 ms each way and 60 kB a second (vehicle time; 120 kB/s of wall time at
# speed-up 2) down. V4.7.0-dev's log of this flight is 5.4 MB, about 75 kB a second of flight: 50 s or more whole
# over that link. The cut's part (10 s of vehicle time, a second each side: 0.9 MB) takes about 10 s.
LINK_CUT_S = 5.0
BUDGET_S = 25.0
SPEEDUP = 2.0


link_cut = cut_for(LINK_CUT_S)  # the relay drops everything, both ways, for LINK_CUT_S seconds


def test_the_cut_is_filled_from_the_log_parts_that_came_first(sitl_binary, built_in_plan, tmp_path):  # noqa: F811
    port, instance = free_udp_port(), free_instance()
    out = tmp_path / "run"
    down = Channel(loss=0.1, burst=3, delay=0.05, jitter=0.01, rate=60_000, seed=21)
    up = Channel(loss=0.1, burst=3, delay=0.05, jitter=0.01, seed=22)
    with solo_stand_in(sitl_binary, tmp_path / "solo", instance, START, dest_port=port, speedup=SPEEDUP, down=down,
                       up=up) as relay:
        code, output, run = fly(relay, built_in_plan, out, f"127.0.0.1:{port}", "--log-budget", str(BUDGET_S),
                                when=mid_mission, action=link_cut, timeout=600)
        print(output)
        got = run["log_download"]
        first = got["first"]
        report = json.loads((out / "report.json").read_text())
        print(f"log download, budget {BUDGET_S:g} s: {got['received_bytes'] if not got['complete'] else got['size']} of "
              f"{got['size']} bytes in {got['seconds']} s; first: gaps {first['gaps_boot_s']}, head {first.get('head_bytes')} B, "
              f"{first['probes']} probes, ranges {first['ranges']} ({first['bytes']} B), {first['seconds']} s")
        assert first["complete"] and first["probes"] <= 12, first
        # Progress every 2 s or so all along, the gaps' part's long stream included, to the pause (or, where the
        # generation's log is small enough to come whole within the budget, as 4.0.7's does, to its end).
        begin = output.index("log download: log ")
        end = output.index(" complete, ", begin) if got["complete"] else output.index("log download paused")
        lines = output[begin:end].splitlines()
        progress = [ln for ln in lines if ln.startswith("log download: ") and "% (" in ln]
        assert len(progress) >= min(BUDGET_S, got["seconds"]) / 2 / 2, lines
        longest = max(b - a for a, b in first["gaps_boot_s"])
        assert longest >= LINK_CUT_S  # the cut, on the vehicle's clock (speed-up 2: twice the wall's)
        print(f"the gaps' parts: {first['bytes']} B at {first['ranges']}; received when they were in: "
              f"{first['received_bytes']} B; the cut's part starts at {max(first['ranges'], key=lambda r: r[1] - r[0])[0]}")
        a, b = max(first["ranges"], key=lambda r: r[1] - r[0])
        # When the cut's part was in, the bytes outside the gaps' parts were fewer than those before it: the log was
        # not downloaded from its start to get there.
        assert first["received_bytes"] - first["bytes"] < a
        filled = report["telemetry_from_log"]
        assert filled["samples_added"] > 0 and "telemetry_complete" not in report["failed_checks"], report["failed_checks"]
        assert code == 0, output
        if got["complete"]:  # a fast machine: the whole log came within the budget after all
            pytest.skip(f"the whole log came within {BUDGET_S:g} s: nothing partial to judge from")
        spans = json.loads((out / got["file"].replace(".part", ".ranges")).read_text())["spans"]
        assert any(s <= a and b <= e for s, e in spans)  # the cut's part is whole in the partial file
        assert spans[0][1] < a  # and what comes before it is not all there even now
        assert filled["partial_log"]["from"] == got["file"]
        assert report["dataflash_check"]["skipped"] == "partial log"
        done = subprocess.run([*CLI, "fetch-log", str(out), "--udp", f"127.0.0.1:{port}"], capture_output=True, text=True,
                              timeout=300)
        print(done.stdout[-3000:], done.stderr[-2000:])
        assert done.returncode == 0
    run = json.loads((out / "run.json").read_text())
    # Resumed (SITL's log grew a little after its listing: what came is kept all the same), not begun again.
    assert run["log_download"]["complete"] and run["log_download"]["resumed_from_bytes"] >= got["received_bytes"]
    report = json.loads((out / "report.json").read_text())
    assert report["dataflash_check"]["mission_matches_upload"] is True
    assert "partial_log" not in report["telemetry_from_log"] and report["telemetry_from_log"]["samples_added"] > 0
    assert not processes_in(tmp_path / "solo" / "sitl")
