"""The vehicle's log downloaded from real ArduCopter SITL after a flight whose link was cut for 10 s
mid-mission: the analysis fills the gap from the downloaded log and judges the flight complete (issue 23).
Over MAVLink 1 behind the SoloLink stand-in (tests/sololink.py, UDP), and over MAVLink 2 with ``--connect``
through a TCP relay, as a new user would fly a simulator. Skipped without a SITL binary. The download rates
are printed (``pytest -s``) for the docs."""
import json
import select
import socket
import subprocess
import threading
import time

import pytest

from mission.flown import COLUMNS
from sitl import SitlProcess
from sitl.process import default_params
from sitl_support import free_instance, free_udp_port, processes_in
from sololink import cut_for, solo_stand_in
from test_solo_sitl import CLI, START, built_in_plan, fly, mid_mission  # noqa: F401 (built_in_plan: a fixture)

pytestmark = [pytest.mark.sitl, pytest.mark.slow]
LINK_CUT_S = 10.0


link_cut = cut_for(LINK_CUT_S)  # the relay drops everything, both ways, for LINK_CUT_S seconds


def test_a_link_cut_flight_is_judged_complete_from_the_downloaded_log(sitl_binary, built_in_plan, tmp_path):  # noqa: F811
    port, instance = free_udp_port(), free_instance()
    with solo_stand_in(sitl_binary, tmp_path / "solo", instance, START, dest_port=port, speedup=2) as relay:
        code, output, run = fly(relay, built_in_plan, tmp_path / "run", f"127.0.0.1:{port}", when=mid_mission,
                                action=link_cut, timeout=600)
    print(output)
    judged_complete_from_the_log(run, tmp_path / "run", "the MAVLink 1 relay")
    assert not processes_in(tmp_path / "solo" / "sitl")


def judged_complete_from_the_log(run: dict, out, link: str) -> None:
    got = run["log_download"]
    assert got["complete"], got
    print(f"log download over {link}: {got['size'] / 1e6:.2f} MB in {got['seconds']:.1f} s, {got['rate_kB_s']} kB/s")
    assert (out / got["file"]).stat().st_size == got["size"]
    report = json.loads((out / "report.json").read_text())
    assert report["dataflash_check"]["file"] == got["file"] and report["dataflash_check"]["mission_matches_upload"]
    filled = report["telemetry_from_log"]
    assert filled["samples_added"] > 0 and filled["intervals"][0]["t_to"] - filled["intervals"][0]["t_from"] >= 5
    assert "telemetry_complete" not in report["failed_checks"], report["failed_checks"]


class TcpRelay:
    """127.0.0.1:port forwarded to SITL's TCP port (as MAVProxy or a radio bridge forwards); ``cut`` drops
    everything both ways (a link cut)."""

    def __init__(self, upstream_port: int):
        self.upstream_port, self.cut = upstream_port, False
        self._server = socket.create_server(("127.0.0.1", 0))
        self.url = f"tcpout://127.0.0.1:{self._server.getsockname()[1]}"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5)
        self._server.close()

    def _run(self) -> None:
        while not self._stop.is_set() and not select.select([self._server], [], [], 0.05)[0]:
            pass
        if self._stop.is_set():
            return
        client, _ = self._server.accept()
        with client, socket.create_connection(("127.0.0.1", self.upstream_port), timeout=10) as vehicle:
            other = {client: vehicle, vehicle: client}
            while not self._stop.is_set():
                for s in select.select([client, vehicle], [], [], 0.05)[0]:
                    data = s.recv(65536)
                    if not data:
                        return
                    if not self.cut:
                        other[s].sendall(data)


def test_a_link_cut_over_connect_is_judged_complete_from_the_log_over_mavlink2(sitl_binary, built_in_plan, tmp_path):  # noqa: F811
    instance = free_instance()
    sitl = SitlProcess(sitl_binary, home=(START[0], START[1], 0.0, 0.0), instance=instance, speedup=2,
                       workdir=tmp_path / "sitl", params=[default_params()]).start()
    out = tmp_path / "run"
    try:
        with TcpRelay(sitl.port) as relay:
            proc = subprocess.Popen([*CLI, "--connect", relay.url, "--yes", "--plan", str(built_in_plan), "--out", str(out),
                                     "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            try:
                deadline = time.monotonic() + 300
                while not _row_shows(out / "flown.csv", mid_mission):
                    assert proc.poll() is None and time.monotonic() < deadline, "the flight never reached mid-mission"
                    time.sleep(0.1)
                link_cut(relay)
                output, _ = proc.communicate(timeout=600)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.communicate()
    finally:
        sitl.stop()
    print(output)
    run = json.loads((out / "run.json").read_text())
    assert run["vehicle_lock"]["backend"] == "mavsdk" and run["flight"]["link_losses"], output
    judged_complete_from_the_log(run, out, "TCP (--connect, MAVLink 2)")


def _row_shows(csv, when) -> bool:
    rows = csv.read_text().splitlines()[1:] if csv.exists() else []
    last = rows[-1].split(",") if rows else []
    return len(last) == len(COLUMNS) and when(dict(zip(COLUMNS, last)))
