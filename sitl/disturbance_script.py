"""The disturbance set inside the simulator, on its own clock: a Lua script for ArduPilot's scripting.

Why: driven from outside by PARAM_SET every 0.1 s of wall time (mission/vehicle/gps_error.py), the GPS
error's steps landed at moments of simulated time that depend on the machine's load and the speed-up,
and SITL's own turbulence (SIM_WIND_TURB) draws from the simulator's random generator, whose sequence
depends on how long the simulation ran before take-off: the same seeds gave different flights.
ArduPilot's Lua scripting runs in the simulator's own scheduler, whose clock (``millis()``) is simulated
time; a script there sets SIM_GPS1_GLTCH_X/Y/Z and SIM_WIND_SPD/DIR at the same simulated moments
whatever the load, so the same seed gives the same disturbance, sample by sample. The gusts are then
plan-and-fly's own (sitl.disturbance: a Gauss-Markov per horizontal axis, sigma ``--turbulence``,
time constant GUST_TAU_S), and SITL's turbulence is switched off.

The series itself is computed here, by :class:`sitl.disturbance.GaussMarkov` as before, and written
to a file in SITL's working directory, one line per 0.2 s cell (one per simulated 5 Hz fix): the
five parameter values, then the GPS error's (east, north, up) in metres. The script only reads the next
line when its cell comes. (ArduPilot builds Lua with 32-bit integers and floats, LUA_32BITS, so the
process could not be run there as Python runs it; the values it sets are float32 parameters either
way, exactly what a PARAM_SET of the same value sets.)

Timing: the series is anchored to the mission's take-off, not to the boot: until the vehicle leaves
the ground in its mission (armed, the mission running, ArduCopter's land detector saying it flies)
the error stays at its boot value, cell 0; from the first simulated GPS fix after that (fixes come
every 0.2 s from boot), cell k is the k-th fix's. Why: the mission starts when this process's
commands arrive, at a simulated moment that depends on the machine's load, and the take-off follows
the start after a spool-up that depends on how long before it the vehicle was armed (0.45 s apart in
two SITL flights of one seed); an error keyed to the boot, or to the start, met each flight at a
different point of its series. Each cell's sample is set 100 ms before its fix (the script runs every
20 ms), so the fix always reads it, never the one before. (The script runs in the simulator's own
thread, which on busy cores is now and then a few milliseconds late: more simulated time the higher
the speed-up, which is why replays agree less closely at 20 or 40 than at 5; docs/verification.md.) Once the mission reaches its end action, or the vehicle is in LAND, RTL or
SMART_RTL, the GPS error is held (mission/cli/disturb.py says why) and the gusts end, the mean wind
staying: a landed copter in a strong held gust was never seen to land by ArduCopter's land detector
(SITL 4.7, --wind 5 --turbulence 2: 3 of 3 flights still armed at the 180 s limit), and SITL's own
turbulence stops on the ground too. Every sample set is written to ``gps_error.csv`` in SITL's
working directory (flushed each line), the record of what was flown.

Where it runs: the binary must have scripting (:func:`has_scripting` looks for its parameter group
in the binary: a parameter the firmware does not know in a defaults file stops old SITL from booting)
and the Lua API this uses (io, param:set, mission, vehicle: 4.1 on). Where the script does not start,
nothing of it runs (it opens its files before anything else) and the caller drives the error by
PARAM_SET as before.
"""
from __future__ import annotations

import math
from pathlib import Path

from .disturbance import GPS_DT_S, Disturbance, glitch_params

SCRIPT_NAME = "plan_and_fly_disturbance.lua"
SERIES_NAME = "gps_error_series.csv"
RECORD_NAME = "gps_error.csv"
CSV_HEADER = "t_boot_s,east_m,north_m,up_m"
RUNNING_LINE = "# running"  # written once the script's first pass used every binding it needs
LEAD_MS = 100  # set each cell's sample this long before the cell starts
POLL_MS = 20
SERIES_S = 7200.0  # the series written: two hours of vehicle time (then the last value is held, and said)
HOLD_MODES = (6, 9, 21)  # RTL, LAND, SMART_RTL
BOOT_PARAMS = {"SCR_ENABLE": 1.0}

SCRIPT = """-- plan-and-fly: this run's GPS error and wind, set inside the simulator on its own clock (sitl/disturbance_script.py).
-- Cell k's line of SERIES: SIM_GPS1_GLTCH_X, _Y, _Z, SIM_WIND_SPD, _DIR, then the GPS error's east, north, up (m);
-- cell 0 is in the boot parameters.
local series = io.open("{series}", "r")
local out = io.open("{record}", "w")
out:write("{header}\\n")
out:flush()
local DT_MS, LEAD_MS, POLL_MS, LAST_SEQ = {dt_ms}, {lead_ms}, {poll_ms}, {last_seq}
local RUNNING = "{running}"
local MEAN_WIND_SPD, MEAN_WIND_DIR = {mean_spd}, {mean_dir}
local HOLD = {{{hold}}}
local k, held, line, anchor, running = 0, false, nil, nil, false

local function stamp(t_ms)  -- seconds with three decimals, from integers (this Lua's floats are 32-bit)
  return string.format("%d.%03d", t_ms // 1000, t_ms % 1000)
end

local function hold(why)  -- the GPS error stays as it is; the gusts end (the mean wind), as SITL's own do on the ground
  held = true
  param:set("SIM_WIND_SPD", MEAN_WIND_SPD)
  param:set("SIM_WIND_DIR", MEAN_WIND_DIR)
  out:write("# held from t_boot_s " .. stamp(millis():toint()) .. ": " .. why .. "\\n")
  out:flush()
  gcs:send_text(6, "plan-and-fly: disturbance held: " .. why)
end

local function update()
  if not held and mission:get_current_nav_index() >= LAST_SEQ then
    hold("the mission reached its end action")
  elseif not held and HOLD[vehicle:get_mode()] then
    hold("a landing or return mode")
  end
  if held then
    return update, POLL_MS
  end
  local now = millis():toint()
  if not running and arming:is_armed() ~= nil and mission:state() ~= nil and vehicle:get_likely_flying() ~= nil then
    -- every binding used has answered
    running = true
    out:write(RUNNING .. "\\n")
    out:flush()
  end
  if anchor == nil then  -- cell 0 until the mission's take-off; then cell k at the k-th GPS fix after it
    if not (arming:is_armed() and mission:state() == mission.MISSION_RUNNING and vehicle:get_likely_flying()) then
      return update, POLL_MS
    end
    anchor = (now // DT_MS + 1) * DT_MS
    out:write("# took off: cells from t_boot_s " .. stamp(anchor) .. "\\n")
  end
  local want = (now - anchor + LEAD_MS) // DT_MS
  if want > k then
    while k < want do
      local next_line = series:read("l")
      if next_line == nil then
        hold("the series ended")
        return update, POLL_MS
      end
      line, k = next_line, k + 1
    end
    local x, y, z, spd, dir, enu = string.match(line, "^([^,]+),([^,]+),([^,]+),([^,]+),([^,]+),(.*)$")
    param:set("SIM_GPS1_GLTCH_X", tonumber(x))
    param:set("SIM_GPS1_GLTCH_Y", tonumber(y))
    param:set("SIM_GPS1_GLTCH_Z", tonumber(z))
    param:set("SIM_WIND_SPD", tonumber(spd))
    param:set("SIM_WIND_DIR", tonumber(dir))
    out:write(stamp(anchor + k * DT_MS) .. "," .. enu .. "\\n")
    out:flush()
  end
  return update, POLL_MS
end

gcs:send_text(6, "plan-and-fly: disturbance script running")
return update, POLL_MS
"""


def render(disturbance: Disturbance, last_seq: int) -> str:
    """The script; ``last_seq`` is the mission's end action, from which the disturbance is held."""
    return SCRIPT.format(mean_spd=repr(float(disturbance.wind_speed)), mean_dir=repr(float(disturbance.wind_dir)),
                         running=RUNNING_LINE, series=SERIES_NAME, record=RECORD_NAME, header=CSV_HEADER, dt_ms=int(round(GPS_DT_S * 1000)),
                         lead_ms=LEAD_MS, poll_ms=POLL_MS, last_seq=int(last_seq),
                         hold=", ".join(f"[{m}] = true" for m in HOLD_MODES))


def series_lines(disturbance: Disturbance, lat_deg: float, seconds: float = SERIES_S) -> list[str]:
    """Cells 1.. of the disturbance: SIM_GPS1_GLTCH_X/Y/Z, SIM_WIND_SPD, SIM_WIND_DIR, then the GPS error's
    east, north, up (m). Without a GPS error its columns are 0; without turbulence the wind is the mean wind."""
    n = int(math.ceil(seconds / GPS_DT_S))
    gps, gusts = disturbance.gps_process(), disturbance.gust_process()
    errors = gps.series(n + 1)[1:] if gps is not None else [(0.0, 0.0, 0.0)] * n
    gust = gusts.series(n + 1)[1:] if gusts is not None else [(0.0, 0.0, 0.0)] * n
    rows = []
    for (e, nn, u), (ge, gn, _) in zip(errors, gust):
        p = glitch_params((e, nn, u), lat_deg)
        spd, frm = disturbance.wind_with(ge, gn)
        rows.append(f"{p['SIM_GPS1_GLTCH_X']:.9g},{p['SIM_GPS1_GLTCH_Y']:.9g},{p['SIM_GPS1_GLTCH_Z']:.9g},"
                    f"{spd:.6g},{frm:.6g},{e:.4f},{nn:.4f},{u:.4f}")
    return rows


def needed(disturbance: Disturbance) -> bool:
    """Whether this disturbance changes during the flight (a GPS error, or gusts), which the script sets."""
    return disturbance.gps_model is not None or disturbance.turbulence > 0


def install(workdir: Path, disturbance: Disturbance, lat_deg: float, last_seq: int) -> Path:
    """Write the series into SITL's working directory and the script where SITL looks for scripts."""
    workdir = Path(workdir)
    path = workdir / "scripts" / SCRIPT_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    (workdir / SERIES_NAME).write_text("\n".join(series_lines(disturbance, lat_deg)) + "\n", encoding="utf-8")
    path.write_text(render(disturbance, last_seq), encoding="utf-8")
    return path


def boot_params(disturbance: Disturbance) -> dict[str, float]:
    """What the boot parameters change where the script runs: scripting on, and SITL's own turbulence off
    (the script's gusts replace it)."""
    return {**BOOT_PARAMS, **({"SIM_WIND_TURB": 0.0} if disturbance.turbulence > 0 else {})}


def has_scripting(binary: Path | str) -> bool:
    """Whether the firmware has Lua scripting: its parameter group's prefix, "SCR_", is in the binary."""
    try:
        return b"SCR_\x00" in Path(binary).read_bytes()
    except OSError:
        return False


def started(workdir: Path) -> bool:
    """Whether the script runs: its record says so once its first pass has used every binding it needs."""
    try:
        with open(Path(workdir) / RECORD_NAME, encoding="utf-8") as f:
            return any(line.rstrip("\n") == RUNNING_LINE for line in f)
    except OSError:
        return False


def read_record(workdir: Path) -> tuple[list[tuple[float, float, float, float]], float | None]:
    """What the script set, [(t_boot_s, east, north, up)], and when it began to hold (None: never); ([], None)
    where it never started. A last line cut short (SITL stopped mid-write) is left out."""
    try:
        lines = (Path(workdir) / RECORD_NAME).read_text(encoding="utf-8").splitlines()
    except OSError:
        return [], None
    rows, held = [], None
    for line in lines[1:]:
        if line.startswith("# held from t_boot_s "):
            held = float(line.split()[4].rstrip(":"))
            continue
        parts = line.split(",")
        try:
            if len(parts) == 4:
                rows.append(tuple(float(p) for p in parts))
        except ValueError:
            continue
    return rows, held
