"""The vehicle's log downloaded from real ArduCopter SITL over MAVLink 1, behind the SoloLink stand-in
(tests/sololink.py), after a flight whose link was cut for 10 s mid-mission: the analysis fills the gap from
the downloaded log and judges the flight complete (issue 23). Skipped without a SITL binary. The download
rate over the relay is printed (``pytest -s``) for the docs."""
import json
import time

import pytest

from sitl_support import free_instance, free_udp_port, processes_in
from sololink import solo_stand_in
from test_solo_sitl import START, built_in_plan, fly, mid_mission  # noqa: F401 (built_in_plan: a fixture)

pytestmark = [pytest.mark.sitl, pytest.mark.slow]
LINK_CUT_S = 10.0


def link_cut(relay) -> None:
    """The relay drops everything, both ways, for LINK_CUT_S seconds."""
    relay.cut = True
    try:
        time.sleep(LINK_CUT_S)
    finally:
        relay.cut = False


def test_a_link_cut_flight_is_judged_complete_from_the_downloaded_log(sitl_binary, built_in_plan, tmp_path):  # noqa: F811
    port, instance = free_udp_port(), free_instance((1, 0))
    with solo_stand_in(sitl_binary, tmp_path / "solo", instance, START, dest_port=port, speedup=2) as relay:
        code, output, run = fly(relay, built_in_plan, tmp_path / "run", f"127.0.0.1:{port}", when=mid_mission,
                                action=link_cut, timeout=600)
    print(output)
    got = run["log_download"]
    assert got["complete"], output
    print(f"log download over the MAVLink 1 relay: {got['size'] / 1e6:.2f} MB in {got['seconds']:.1f} s, {got['rate_kB_s']} kB/s")
    assert (tmp_path / "run" / got["file"]).stat().st_size == got["size"]
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["dataflash_check"]["file"] == got["file"] and report["dataflash_check"]["mission_matches_upload"]
    filled = report["telemetry_from_log"]
    assert filled["samples_added"] > 0 and filled["intervals"][0]["t_to"] - filled["intervals"][0]["t_from"] >= 5
    assert "telemetry_complete" not in report["failed_checks"], report["failed_checks"]
    assert not processes_in(tmp_path / "solo" / "sitl")
