"""The disturbance script (sitl/disturbance_script.py) sets, on the simulator's clock, the series Python
computed (the GPS error, the wind with its gusts), cell by cell, and holds it at the mission's end; run here under a stock Lua 5.3 with ArduPilot's bindings
played by a small harness: millis() advancing 50 ms a call as the scheduler would, param:set recorded, the
mission's item and the mode set by the test. In SITL the same script flies (tests/test_replay_sitl.py)."""
import math
import shutil
import subprocess

import pytest

from sitl import disturbance_script
from sitl.disturbance import Disturbance, glitch_params

LUA = shutil.which("lua5.3")
needs_lua = pytest.mark.skipif(LUA is None, reason="no lua5.3 here (Debian: apt-get install lua5.3)")

# ArduPilot's bindings as the script uses them; the scheduler calls update() every POLL_MS of sim time.
HARNESS = r"""
local now_ms = 0
local nav_index, mode, armed, state = 0, 3, false, 0
local set_log = io.open(arg[2], "w")
local ud = {}
ud.__index = ud
function ud:toint() return self.v end
function ud:tofloat() return self.v + 0.0 end
function millis() return setmetatable({v = now_ms}, ud) end
param = {set = function(self, name, value) set_log:write(string.format("%d,%s,%.17g\n", now_ms, name, value)) return true end}
mission = {MISSION_STOPPED = 0, MISSION_RUNNING = 1, MISSION_COMPLETE = 2,
           get_current_nav_index = function(self) return nav_index end, state = function(self) return state end}
arming = {is_armed = function(self) return armed end}
vehicle = {get_mode = function(self) return mode end, get_likely_flying = function(self) return armed end}
gcs = {send_text = function(self, sev, text) set_log:write(string.format("%d,TEXT,%s\n", now_ms, text)) end}
local chunk = assert(loadfile(arg[1]))
local fn, delay = chunk()
local end_ms, start_at, hold_at = tonumber(arg[3]), tonumber(arg[4]), tonumber(arg[5])
while now_ms < end_ms do
  now_ms = now_ms + delay
  if now_ms >= start_at then armed, state, nav_index = true, 1, 1 end
  if now_ms >= hold_at then nav_index = 99 end
  fn, delay = fn()
end
set_log:close()
"""


def run_script(tmp_path, disturbance, lat, last_seq, end_ms, hold_at_ms, start_at_ms=0):
    script = disturbance_script.install(tmp_path, disturbance, lat, last_seq)
    assert (tmp_path / disturbance_script.SERIES_NAME).exists()
    (tmp_path / "harness.lua").write_text(HARNESS)
    done = subprocess.run([LUA, str(tmp_path / "harness.lua"), str(script), str(tmp_path / "set.csv"), str(end_ms), str(start_at_ms),
                           str(hold_at_ms)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    sets = [line.split(",", 2) for line in (tmp_path / "set.csv").read_text().splitlines()]
    return disturbance_script.read_record(tmp_path), sets


@needs_lua
@pytest.mark.parametrize("name", ["rtk", "standard"])
def test_the_script_sets_the_series_python_computed_from_the_take_off(tmp_path, name):
    d = Disturbance(seed=424242, gps=name)
    process = d.gps_process()
    (record, held), sets = run_script(tmp_path, d, lat=-35.36, last_seq=1 << 30, end_ms=70_200, hold_at_ms=10 ** 9,
                                      start_at_ms=10_030)
    assert disturbance_script.started(tmp_path) and held is None
    # nothing set before the take-off; then cell k at the k-th fix after it (fixes every 0.2 s from boot)
    anchor = 10.2
    assert len(record) == 300 and record[0][0] == pytest.approx(anchor + 0.2)
    series = process.series(302)
    for k, (t, e, n, u) in enumerate(record, start=1):
        assert t == pytest.approx(anchor + 0.2 * k)
        assert (e, n, u) == tuple(round(v, 4) for v in series[k])
    # the parameters set are the sample's, in degrees and metres, as the Python driver sends them
    xs = [(int(t), float(v)) for t, what, v in sets if what == "SIM_GPS1_GLTCH_X"]
    assert len(xs) == 300 and xs[0][0] >= 10_030
    assert math.isclose(xs[-1][1], glitch_params(series[300], -35.36)["SIM_GPS1_GLTCH_X"], rel_tol=1e-8)


@needs_lua
def test_each_sample_is_set_before_its_fix_and_held_at_the_end(tmp_path):
    (record, held), sets = run_script(tmp_path, Disturbance(seed=7, gps="standard"), lat=12.18, last_seq=14, end_ms=20_000, hold_at_ms=12_000,
                                      start_at_ms=3_000)
    set_times = [int(t) for t, what, _ in sets if what == "SIM_GPS1_GLTCH_X"]
    for (t_cell, *_), t_set in zip(record, set_times, strict=True):
        assert t_cell * 1000 - disturbance_script.LEAD_MS <= t_set < t_cell * 1000  # before the fix that reads it
    assert held == 12.0 and record[-1][0] <= 12.0 + disturbance_script.LEAD_MS / 1000  # nothing set after the end action
    assert any(what == "TEXT" and "held: the mission reached its end action" in text for _, what, text in sets)


def test_scripting_is_found_in_the_binary_by_its_parameter_group(tmp_path):
    with_scr, without = tmp_path / "a", tmp_path / "b"
    with_scr.write_bytes(b"\x7fELF...GPS_\x00SCR_\x00SIM_\x00")
    without.write_bytes(b"\x7fELF...GPS_\x00SIM_\x00")
    assert disturbance_script.has_scripting(with_scr) and not disturbance_script.has_scripting(without)
    assert not disturbance_script.has_scripting(tmp_path / "missing")


@needs_lua
def test_the_gusts_are_set_from_the_take_off_and_their_statistics_are_the_turbulence_asked(tmp_path):
    d = Disturbance(seed=3, wind_speed=5.0, wind_dir=90.0, turbulence=2.0)  # from the east: the air moves west
    (record, held), sets = run_script(tmp_path, d, lat=12.18, last_seq=1 << 30, end_ms=600_200, hold_at_ms=10 ** 9,
                                      start_at_ms=10_000)
    assert disturbance_script.boot_params(d)["SIM_WIND_TURB"] == 0.0  # SITL's own turbulence off: these gusts instead
    spd = [(int(t), float(v)) for t, what, v in sets if what == "SIM_WIND_SPD"]
    frm = [float(v) for t, what, v in sets if what == "SIM_WIND_DIR"]
    assert spd[0][0] >= 10_000 and len(spd) == len(record)
    v_e = [-s * math.sin(math.radians(f)) for (_, s), f in zip(spd, frm)]
    v_n = [-s * math.cos(math.radians(f)) for (_, s), f in zip(spd, frm)]
    gust_e, gust_n = [x + 5.0 for x in v_e], v_n  # the mean wind, 5 m/s westward, taken off
    for g in (gust_e, gust_n):
        mean = sum(g) / len(g)
        sd = (sum((x - mean) ** 2 for x in g) / len(g)) ** 0.5
        assert abs(mean) < 0.6 and 1.5 < sd < 2.5  # 2950 samples of a process with a 2 s time constant
    lag1 = sum(a * b for a, b in zip(gust_n, gust_n[1:])) / sum(a * a for a in gust_n)
    assert lag1 == pytest.approx(d.gust_process().autocorrelation(1), abs=0.03)
    (record, held), sets = run_script(tmp_path, d, lat=12.18, last_seq=14, end_ms=40_000, hold_at_ms=30_000,
                                      start_at_ms=10_000)
    last = [(what, float(v)) for t, what, v in sets if what in ("SIM_WIND_SPD", "SIM_WIND_DIR") and int(t) >= 30_000]
    assert last == [("SIM_WIND_SPD", 5.0), ("SIM_WIND_DIR", 90.0)]  # held: the gusts end, the mean wind stays
    calm = Disturbance(seed=3, wind_speed=5.0, wind_dir=90.0)
    assert not disturbance_script.needed(calm) and disturbance_script.needed(d)
