"""The project's parameter files, written for the firmware generation a SITL binary is.

copter-mstlbo.parm (and the profiles' files) name today's parameters. Older ArduCopter knows some of
them under other names or not at all, and ArduCopter 3.5 rejects a whole defaults file over one name
it does not know ("invalid param MAV1_POSITION in defaults file": it then never answers). So before a
binary older than the names is started, each file is rewritten for it, every change said in a comment
line of the copy: what each generation calls the same thing, read in the generations' own source
(the 3.5.4, 3.6.12, 4.0.7, 4.1.0 and 4.6 trees):

- MAVn_* (4.7's stream rates) were SRn-1_* before 4.7: dropped (the file sets SR0_* too);
- GPS1_DELAY_MS was GPS_DELAY_MS before 4.6;
- FENCE_ACTION 5 (SmartRTL or Land) exists from 4.1; before, 2 (always land) from 3.6, and before
  3.6 only 1 (RTL or Land);
- 3.6's new LOITER: LOIT_SPEED and LOIT_ACC_MAX were WPNAV_LOIT_SPEED and WPNAV_LOIT_MAXA in 3.5;
  LOIT_ANG_MAX, LOIT_BRK_* and LAND_ALT_LOW have no 3.5 counterpart: dropped (solo.parm's lines);
- the simulator's (a run's disturbance.parm): SIM_GPS1_GLTCH_X/Y/Z (4.7, libraries/SITL/SIM_GPS.cpp's
  per-receiver group, 2024-11-20) were SIM_GPS_GLITCH_X/Y/Z before, the same offsets (degrees of latitude and
  longitude, metres of altitude: sitl_gps.cpp); SIM_WIND_T (the wind's height profile) is 3.6's: 3.5's wind
  is the same at every height, which is what SIM_WIND_T 1 asks, so it is dropped. (Before this, 3.5.4 SITL
  given any --wind or --gps never answered: "invalid param SIM_WIND_T in defaults file"; 3.6 and 4.0 ignored
  the unknown GLTCH names, at boot and in the PARAM_SETs, and flew with no GPS error at all.)

The version comes from the binary itself: its banner ("ArduCopter V4.7.0-dev", "APM:Copter V3.5.4") is
a string constant in it.
"""
from __future__ import annotations

import re
from pathlib import Path

BANNER = re.compile(rb"(?:ArduCopter|APM:Copter) V(\d+)\.(\d+)\.(\d+)")
_CHUNK = 1 << 20


def binary_version(path) -> tuple[int, int, int] | None:
    """The ArduCopter version whose banner a binary holds, or None (not found, unreadable)."""
    try:
        with open(path, "rb") as f:
            tail = b""
            while chunk := f.read(_CHUNK):
                m = BANNER.search(tail + chunk)
                if m:
                    return tuple(int(g) for g in m.groups())
                tail = chunk[-64:]
    except OSError:
        return None
    return None


# The simulator's truth that flown.csv's true_* columns take: SIM_STATE (common.xml) with lat_int/lon_int (degE7).
# SITL sends SIM_STATE from 4.1 (ArduPilot PR 16329, 2021-01), with lat_int/lon_int from 4.5 (PR 25067, 2023-09);
# the 3.5.4, 3.6.12 and 4.0.7 trees send none (a request for it is answered FAILED), so their runs have no truth.
SIM_STATE_DEGE7_SINCE = (4, 5)


def has_truth(version: tuple | None) -> bool:
    """Whether SITL of ``version`` (:func:`binary_version`; None: unknown, taken as new) sends the truth the
    flights record."""
    return version is None or tuple(version[:2]) >= SIM_STATE_DEGE7_SINCE


RENAMED_BEFORE_3_6 = {"LOIT_SPEED": "WPNAV_LOIT_SPEED", "LOIT_ACC_MAX": "WPNAV_LOIT_MAXA"}
NEW_IN_3_6 = {"LOIT_ANG_MAX", "LOIT_BRK_ACCEL", "LOIT_BRK_DELAY", "LOIT_BRK_JERK", "LAND_ALT_LOW"}


def _fence_action(value: str, version) -> str | None:
    if value.strip() != "5" or version >= (4, 1):
        return None
    return "2" if version >= (3, 6) else "1"


GLITCH = re.compile(r"SIM_GPS1_GLTCH_([XYZ])")


def param_name(name: str, version: tuple | None) -> str:
    """The name ``version`` (None: unknown, taken as today's) knows a simulator parameter by, where one was
    renamed (SIM_GPS1_GLTCH_*, set at boot and by PARAM_SET while flying); other names as they are."""
    m = GLITCH.fullmatch(name)
    if m and version is not None and tuple(version[:2]) < (4, 7):
        return f"SIM_GPS_GLITCH_{m.group(1)}"
    return name


def adapt_line(line: str, version: tuple) -> tuple[str | None, str | None]:
    """(the line for ``version`` or None to drop it, what changed or None)."""
    fields = line.split("#", 1)[0].split()
    if len(fields) < 2:
        return line, None
    name, value = fields[0], fields[1]
    if re.fullmatch(r"MAV\d+_\w+", name) and version < (4, 7):
        return None, f"{name} dropped: named SR{int(name[3:name.index('_')]) - 1}_{name[name.index('_') + 1:]} before 4.7"
    if (old := param_name(name, version)) != name:
        return f"{old} {value}  # adapted: {name} from 4.7", f"{name} written {old} (its name before 4.7)"
    if name == "BRD_SD_MISSION" and version < (4, 1):  # 3.5 and 3.6 refuse a defaults file with a name they lack
        return None, "BRD_SD_MISSION dropped: new in 4.1 (the mission kept in a file)"
    if name == "SIM_WIND_T" and version < (3, 6):
        return None, "SIM_WIND_T dropped: new in 3.6 (3.5's wind is the same at every height)"
    if name == "GPS1_DELAY_MS" and version < (4, 6):
        return f"GPS_DELAY_MS {value}  # adapted: GPS1_DELAY_MS from 4.6", "GPS1_DELAY_MS written GPS_DELAY_MS (its name before 4.6)"
    if version < (3, 6) and name in RENAMED_BEFORE_3_6:
        old = RENAMED_BEFORE_3_6[name]
        return f"{old} {value}  # adapted: {name} from 3.6", f"{name} written {old} (its name before 3.6)"
    if version < (3, 6) and name in NEW_IN_3_6:
        return None, f"{name} dropped: new in 3.6"
    if name == "FENCE_ACTION":
        new = _fence_action(value, version)
        if new is not None:
            return (f"FENCE_ACTION {new}  # adapted: 5 is 4.1's",
                    f"FENCE_ACTION 5 (SmartRTL or Land, 4.1 on) written {new} ({'always land' if new == '2' else 'RTL or Land'})")
    return line, None


def adapt_text(text: str, version: tuple) -> tuple[str, list[str]]:
    lines, changes = [], []
    for line in text.splitlines():
        new, change = adapt_line(line, version)
        if change:
            changes.append(change)
        if new is not None:
            lines.append(new)
    return "\n".join(lines) + "\n", changes


# The simulated barometer's air and board (issue 31: 4.0.7 photos 3.6 % low in height). 3.6.12's and 4.0.7's SITL make
# the pressure from the standard atmosphere (AP_Baro_SITL.cpp: AP_Baro::SimpleAtmosphere, 15 C at sea level, 6.5 K/km)
# but the sensor's temperature from the board's warming alone (temperature_adjustment: SIM_TEMP_START 25 towards
# SIM_TEMP_FLIGHT 35, SIM_TEMP_TCONST 30 s). The autopilot turns pressure into height with the ground temperature
# (AP_Baro::get_altitude_difference: 153.8462 * T_ground * (1 - (p/p0)^0.190259), exact for an air column of that
# temperature), which is GND_TEMP, else MIN(sensor temperature, 35) taken at the boot calibration (25.53 C in the
# 4.0.7 logs), so every height came out (273.15 + 25.53) / 288.15 = 1.036 times the truth. GND_TEMP cannot be given
# at boot: AP_Baro::init() sets it back to 0 ("ensure that there isn't a previous ground temperature saved"). So the
# simulated board is kept at the simulated air's temperature, a simulator parameter no real vehicle has. From ArduPilot
# PR 18349 (2021-08) the board reads the air plus SIM_TEMP_BRD_OFF and SIM_TEMP_FLIGHT is gone; 4.7.0-dev converts
# with the 1976 standard atmosphere's table in SITL (AP_BARO_1976_STANDARD_ATMOSPHERE_ENABLED), no temperature.
# 4.1 (not read) is taken as 4.0, being before that PR; where it lacks SIM_TEMP_FLIGHT the line is ignored.
# 3.5's simulated sensor reads 30 C at sea level, fixed (AP_Baro_HIL.cpp setHIL): ground_temperature_param.
BOARD_AT_AIR_TEMPERATURE = ((3, 6), (4, 2))
AIR_PARM = "air-temperature.parm"
GROUND_TEMPERATURE_SET_BEFORE = (3, 6)


def air_temperature_c(alt_amsl_m: float) -> float:
    """The standard atmosphere's temperature (C) at ``alt_amsl_m``, as AP_Baro::SimpleAtmosphere gives it."""
    h = alt_amsl_m / 1000.0 * 6369.0 / (alt_amsl_m / 1000.0 + 6369.0)  # geopotential km, its REARTH
    return 288.15 - 6.5 * h - 273.15


def air_params(version: tuple | None, home_alt_m: float) -> str | None:
    """The parameter file that keeps the simulated board at the simulated air's temperature at the home, for a
    generation whose barometer needs it (above), else None."""
    if version is None or not BOARD_AT_AIR_TEMPERATURE[0] <= tuple(version[:2]) < BOARD_AT_AIR_TEMPERATURE[1]:
        return None
    t = f"{air_temperature_c(home_alt_m):.2f}"
    return ("# plan-and-fly: the simulated board at the simulated air's temperature (sitl/generations.py): else\n"
            "# the baro converts with 25.5 C in a 15 C standard atmosphere, heights 3.6 % high (docs/sitl.md)\n"
            f"SIM_TEMP_START {t}\nSIM_TEMP_FLIGHT {t}\n")


def ground_temperature_param(version: tuple | None, home_alt_m: float) -> tuple[str, float] | None:
    """("GND_TEMP", the simulated air's temperature at the home) for SITL of a generation before 3.6, whose simulated
    barometer reads 30 C at sea level whatever the board (AP_Baro_HIL.cpp setHIL: 303.16 * theta - 273.16; no
    SIM_TEMP_*), so heights come out 303.15 / 288.15 = 1.052 times the truth: set by PARAM_SET once the vehicle has
    booted (AP_Baro::init() has put it back to 0 by then), in SITL only. None for every other generation."""
    if version is None or tuple(version[:2]) >= GROUND_TEMPERATURE_SET_BEFORE:
        return None
    return "GND_TEMP", round(air_temperature_c(home_alt_m), 2)


def plan_params(files, version: tuple | None, workdir: Path, home_alt_m: float = 0.0) -> tuple[list[tuple[Path, str | None]], list[str]]:
    """The files SITL is to load, as (path, text to write there or None): each one that needs a change
    for ``version`` becomes a copy in ``workdir`` named for the version; the others stay as they are; and
    where the generation needs it, :func:`air_params` for a home ``home_alt_m`` AMSL. Also every change, for
    run.json. Nothing is written here (see :func:`write_params`)."""
    if version is None:
        return [(Path(p), None) for p in files], []
    out, changes = [], []
    tag = ".".join(str(v) for v in version)
    for path in files:
        new, changed = adapt_text(Path(path).read_text(), version)
        if not changed:
            out.append((Path(path), None))
            continue
        out.append((Path(workdir) / f"{Path(path).stem}.for-{tag}.parm", f"# plan-and-fly: {Path(path).name} for {tag}\n" + new))
        changes += [f"{Path(path).name}: {c}" for c in changed]
    if out and (air := air_params(version, home_alt_m)) is not None:
        out.append((Path(workdir) / AIR_PARM, air))
        changes.append(f"{AIR_PARM}: SIM_TEMP_START and SIM_TEMP_FLIGHT at the air's {air_temperature_c(home_alt_m):.2f} C")
    return out, changes


def write_params(plan) -> None:
    for path, text in plan:
        if text is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
