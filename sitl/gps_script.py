"""The GPS error replayed inside the simulator, on its own clock: a Lua script for ArduPilot's scripting.

Why: driven from outside by PARAM_SET every 0.1 s of wall time (mission/vehicle/gps_error.py), the
error's steps land at moments of simulated time that depend on the machine's load and the speed-up,
so the same seeds gave different flights. ArduPilot's Lua scripting runs in the simulator's own
scheduler, whose clock (``millis()``) is simulated time; a script there sets SIM_GPS1_GLTCH_X/Y/Z at
the same simulated moments whatever the load, so the same seed gives the same disturbance, sample by
sample.

The script is the same process as :class:`sitl.disturbance.GaussMarkov`, written again in Lua: the
same SplitMix64 generator and Box-Muller normals (64-bit integers wrap in Lua 5.3 as they are masked
in Python; the floating-point operations are the same, in the same order), started from the state
the Python process hands over after its burn-in (:meth:`GaussMarkov.handover`), so it draws exactly
what ``GaussMarkov.at`` returns (tests/test_gps_script.py runs the script under a stock Lua 5.3).

Timing: the sample of grid cell k (dt = 0.2 s, one per simulated GPS fix at 5 Hz) is set from
100 ms before the cell starts (the script runs every 50 ms), so the fix at the cell's start always
reads it, never the one before. Once the mission reaches its end action, or the vehicle is in LAND,
RTL or SMART_RTL, the error is held (mission/cli/disturb.py says why). Every sample set is written
to ``gps_error.csv`` in SITL's working directory (flushed each line), the record of what was flown.

Where it runs: the binary must have scripting (ArduCopter 4.0 on; :func:`has_scripting` looks for
its parameter group in the binary, because a parameter the firmware does not know in a defaults
file stops old SITL from booting) and the Lua API this uses (io, param:set, mission, vehicle; 4.1
on). Where the script does not start, nothing of it runs (it opens its file before anything else),
and the caller drives the error by PARAM_SET as before.
"""
from __future__ import annotations

from pathlib import Path

from .disturbance import GaussMarkov, SplitMix64, metres_per_degree

SCRIPT_NAME = "plan_and_fly_gps_error.lua"
RECORD_NAME = "gps_error.csv"
CSV_HEADER = "t_boot_s,east_m,north_m,up_m"
LEAD_MS = 100  # set each cell's sample this long before the cell starts
POLL_MS = 50
HOLD_MODES = (6, 9, 21)  # RTL, LAND, SMART_RTL
# SCR_VM_I_COUNT: the instructions one call may take; catching up several cells after a slow start
# takes more than the default 10,000.
BOOT_PARAMS = {"SCR_ENABLE": 1.0, "SCR_VM_I_COUNT": 200000.0}

TEMPLATE = """-- plan-and-fly: this run's GPS error, inside the simulator on its own clock (sitl/gps_script.py).
-- seed {seed}; the process continues from the state Python's GaussMarkov handed over at t = 0.
local out = io.open("{record}", "w")
out:write("{header}\\n")
out:flush()
local DT_MS, LEAD_MS, POLL_MS = {dt_ms}, {lead_ms}, {poll_ms}
local PHI, PSI, GAIN = {phi}, {psi}, {gain}
local SIG = {{{sig}}}
local PER_N, PER_E = {per_n}, {per_e}
local LAST_SEQ = {last_seq}
local HOLD = {{{hold}}}
local state = {state}
local u = {{{u}}}
local y = {{{y}}}
local k = 0
local held = false

local function next_u64()
  state = state + {golden}
  local z = state
  z = (z ~ (z >> 30)) * {mix1}
  z = (z ~ (z >> 27)) * {mix2}
  return z ~ (z >> 31)
end

local function uniform()
  return ((next_u64() >> 11) + 1) * 0x1p-53
end

local function gauss()
  local u1 = uniform()
  local u2 = uniform()
  return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)
end

local function step()
  for i = 1, 3 do
    u[i] = PHI * u[i] + SIG[i] * GAIN * gauss()
  end
  for i = 1, 3 do
    y[i] = PSI * y[i] + (1.0 - PSI) * u[i]
  end
end

local function apply(t_ms)
  param:set("SIM_GPS1_GLTCH_X", y[2] / PER_N)
  param:set("SIM_GPS1_GLTCH_Y", y[1] / PER_E)
  param:set("SIM_GPS1_GLTCH_Z", y[3])
  out:write(string.format("%.3f,%.17g,%.17g,%.17g\\n", t_ms / 1000.0, y[1], y[2], y[3]))
  out:flush()
end

local function update()
  if not held and (mission:get_current_nav_index() >= LAST_SEQ or HOLD[vehicle:get_mode()]) then
    held = true
    out:write(string.format("# held from t_boot_s %.3f\\n", millis():tofloat() / 1000.0))
    out:flush()
    gcs:send_text(6, string.format("plan-and-fly: GPS error held from t %.1f s", millis():tofloat() / 1000.0))
  end
  if not held then
    local want = (millis():toint() + LEAD_MS) // DT_MS
    if want > k then
      while k < want do
        step()
        k = k + 1
      end
      apply(k * DT_MS)
    end
  end
  return update, POLL_MS
end

gcs:send_text(6, "plan-and-fly: GPS error script running")
return update, POLL_MS
"""


def _f(x: float) -> str:
    """A float as a Lua literal that reads back as the same double (hexadecimal: exact)."""
    return float(x).hex()


def render(process: GaussMarkov, lat_deg: float, last_seq: int) -> str:
    """The script for this process at this latitude; ``last_seq`` is the mission's end action."""
    h = process.handover()
    per_n, per_e = metres_per_degree(lat_deg)
    return TEMPLATE.format(
        seed=process.seed, record=RECORD_NAME, header=CSV_HEADER, dt_ms=int(round(h["dt"] * 1000)), lead_ms=LEAD_MS,
        poll_ms=POLL_MS, phi=_f(h["phi"]), psi=_f(h["psi"]), gain=_f(h["gain"]), sig=", ".join(map(_f, h["sig_u"])),
        per_n=_f(per_n), per_e=_f(per_e), last_seq=int(last_seq), hold=", ".join(f"[{m}] = true" for m in HOLD_MODES),
        state=f"0x{h['rng']:016x}", u=", ".join(map(_f, h["u"])), y=", ".join(map(_f, h["y"])),
        golden=f"0x{SplitMix64.GOLDEN:016x}", mix1=f"0x{SplitMix64.MIX1:016x}", mix2=f"0x{SplitMix64.MIX2:016x}")


def install(workdir: Path, process: GaussMarkov, lat_deg: float, last_seq: int) -> Path:
    """Write the script where SITL looks for scripts (``scripts/`` in its working directory)."""
    path = Path(workdir) / "scripts" / SCRIPT_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render(process, lat_deg, last_seq), encoding="utf-8")
    return path


def has_scripting(binary: Path | str) -> bool:
    """Whether the firmware has Lua scripting: its parameter group's prefix, "SCR_", is in the binary."""
    try:
        return b"SCR_\x00" in Path(binary).read_bytes()
    except OSError:
        return False


def read_record(workdir: Path) -> list[tuple[float, float, float, float]]:
    """The samples the script set, (t_boot_s, east, north, up); [] where it never started. A last line
    cut short (SITL stopped mid-write) is left out."""
    path = Path(workdir) / RECORD_NAME
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError:
        return []
    rows = []
    for line in lines[1:]:
        parts = line.split(",")
        if len(parts) != 4:
            continue
        try:
            rows.append(tuple(float(p) for p in parts))
        except ValueError:
            continue
    return rows
