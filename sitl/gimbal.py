"""A simulated gimbal and servo-triggered camera for SITL, for an inspection's photos (issue 31): ArduPilot's servo
gimbal (the default, ``--sitl-gimbal servo``) or the Solo's own MAVLink gimbal simulation (``--sitl-gimbal mavlink``,
SITL's ``--gimbal``; below).

ArduPilot's own SITL setup for a gimbal is Tools/autotest/default_params/copter-gimbal.parm (4.7.0-dev: MNT1_TYPE 1,
a servo mount, on SERVO5-7 as roll, tilt and pan). The file is read from the SITL binary's own source tree when
there is one (the binary at TREE/build/sitl/bin/arducopter), never copied into this repository; the 3.5.4, 3.6.12
and 4.0.7 trees have none, and there (or with no tree) the few parameters are written here from each
generation's own parameter tables:

- the mount: MNT_TYPE 1 (servo) before 4.2, MNT1_TYPE 1 from 4.2 (AP_Mount's parameters were renamed with its
  second instance); SERVO5_FUNCTION 8 (mount roll) and SERVO6_FUNCTION 7 (mount tilt), as copter-gimbal.parm.
  No pan servo: the Solo's gimbal turns no yaw axis, so the vehicle's heading is the camera's (the missions'
  CONDITION_YAW), and Copter's do_mount_control turns the vehicle only for a mount without pan control. The
  pan line of copter-gimbal.parm is left out for that reason.
- its range before 4.2: MNT_ANGMIN_TIL -9000 and MNT_ANGMAX_TIL 2000 (centidegrees; the defaults are +-45,
  which cannot look straight down at a roof), stabilised in roll and tilt (MNT_STAB_ROLL/TILT 1), as 4.2's
  servo mount is with its defaults MNT1_PITCH_MIN -90, MNT1_PITCH_MAX 20.
- the camera: a servo trigger on SERVO8 (SERVO8_FUNCTION 10, camera trigger), CAM_TRIGG_TYPE 0 (servo) before
  4.4, CAM1_TYPE 1 (servo) from 4.4 (AP_Camera's instances). Each photo is then a CAM message in the
  DataFlash log (no feedback pin: Copter's log_picture, AP_Camera's from 4.4).

The mount's angles reach the log as MNT messages from 4.x's AP_Mount (4.7.0-dev: DPitch, Pitch, ...); 3.5.4 to
4.0.7 log no mount message for a servo mount, so there the tilt servo's output (RCOU.C6) is the mount's record:
:func:`tilt_from_pwm` turns it back into the angle it was moved to (SRV_Channels::move_servo's linear map).
"""
from __future__ import annotations

from pathlib import Path

PARM_NAME = "camera-gimbal.parm"
GIMBAL_PARM = Path("Tools/autotest/default_params/copter-gimbal.parm")
TILT_SERVO = 6  # SERVO6: mount tilt (function 7), as copter-gimbal.parm
TRIGGER_SERVO = 8
SERVO_MIN_PWM, SERVO_MAX_PWM = 1100, 1900  # SERVOn_MIN/MAX's defaults, which move_servo maps the angle range onto
TILT_MIN_DEG, TILT_MAX_DEG = -90.0, 20.0
PAN_FUNCTION = 6
GIMBALS = ("servo", "mavlink")  # --sitl-gimbal's choices
# The Solo's MAVLink gimbal simulation: SITL's --gimbal (libraries/SITL/SIM_Gimbal.cpp on 3.5.4, 3.6.12 and 4.0.7,
# SIM_SoloGimbal.cpp on V4.7.0-dev), wired to the vehicle's SERIAL1 by sitl/solo_gimbal.py's relay
MAVLINK_GIMBAL_ARG = "--gimbal"
MAVLINK_GIMBAL_SERIAL = 1  # the SERIALn the relay makes SITL's link to the gimbal (instance 0's SERIAL1 is TCP 5762)
MOUNT_TYPE_SOLO = 2  # AP_Mount's Mount_Type_SoloGimbal (3.5.4-4.0.7), Type::SoloGimbal (V4.7.0-dev)


def source_tree(binary) -> Path | None:
    """The ArduPilot tree a SITL binary was built in (TREE/build/sitl/bin/arducopter), or None."""
    p = Path(binary).absolute()
    tree = p.parents[3] if len(p.parents) > 3 else None
    return tree if tree is not None and (tree / "ArduCopter").is_dir() else None


def params_text(version: tuple | None, binary=None, gimbal: str = "servo") -> tuple[str, str]:
    """(the parameter file's text for ``version`` (None: today's names), where its mount lines came from)."""
    v = (99, 0) if version is None else tuple(version[:2])
    if gimbal == "mavlink":
        return _mavlink_text(v), "plan-and-fly's own (the Solo's MAVLink gimbal, SITL --gimbal)"
    if gimbal != "servo":
        raise ValueError(f"gimbal must be one of {', '.join(GIMBALS)}, got {gimbal!r}")
    tree = source_tree(binary) if binary is not None else None
    lines = ["# plan-and-fly: a servo gimbal and servo camera trigger for an inspection (sitl/gimbal.py)"]
    found = tree / GIMBAL_PARM if tree is not None else None
    if found is not None and found.is_file() and v >= (4, 2):
        source = str(found)
        # The path goes to run.json, not here: ArduPilot reads a defaults file in 100-byte lines
        lines.append(f"# mount lines from the binary's tree: {GIMBAL_PARM}")
        for raw in found.read_text().splitlines():
            fields = raw.split("#", 1)[0].split()
            if len(fields) < 2:
                continue
            if fields[0].startswith("SERVO") and fields[0].endswith("_FUNCTION") and fields[1] == str(PAN_FUNCTION):
                lines.append(f"# left out: {fields[0]} {fields[1]} (mount pan): the Solo's gimbal has no yaw axis")
                continue
            lines.append(f"{fields[0]} {fields[1]}")
    else:
        source = "plan-and-fly's own (no copter-gimbal.parm in the binary's tree)" if v >= (4, 2) else \
            "plan-and-fly's own (AP_Mount's pre-4.2 names)"
        lines.append("# mount: a servo gimbal on SERVO5 (roll) and SERVO6 (tilt), as copter-gimbal.parm (4.7.0-dev)")
        prefix = "MNT1" if v >= (4, 2) else "MNT"
        lines += [f"{prefix}_TYPE 1", "SERVO5_FUNCTION 8", f"SERVO{TILT_SERVO}_FUNCTION 7"]
    if v < (4, 2):
        lines += ["# the tilt range (centidegrees): down to the roof, as 4.2's MNT1_PITCH_MIN/MAX defaults",
                  f"MNT_ANGMIN_TIL {int(TILT_MIN_DEG * 100)}", f"MNT_ANGMAX_TIL {int(TILT_MAX_DEG * 100)}",
                  "MNT_STAB_TILT 1", "MNT_STAB_ROLL 1"]
    return "\n".join(lines + _camera_lines(v)) + "\n", source


def _camera_lines(v: tuple) -> list[str]:
    return [f"# camera: a servo trigger on SERVO{TRIGGER_SERVO} (function 10)", f"SERVO{TRIGGER_SERVO}_FUNCTION 10",
            "CAM1_TYPE 1" if v >= (4, 4) else "CAM_TRIGG_TYPE 0"]


def _mavlink_text(v: tuple) -> str:
    """The Solo's MAVLink gimbal: AP_Mount's SoloGimbal backend (type 2 on every generation read: 3.5.4, 3.6.12 and
    4.0.7's Mount_Type_SoloGimbal, V4.7.0-dev's Type::SoloGimbal, compiled into SITL there by AP_HAL/board/sitl.h's
    HAL_SOLO_GIMBAL_ENABLED 1), talking MAVLink on SERIAL1 (which sitl/solo_gimbal.py's relay wires to the simulated
    gimbal; SERIAL1_PROTOCOL's default is MAVLink already, set here so that no other file's value takes the port). Its
    joint limits are the simulator's own (SIM_Gimbal: elevation -135 to +45 degrees), wider than the plans' -90 to
    +20. The camera is the servo trigger as with the servo gimbal: the simulated gimbal has no camera (V4.7's
    AP_Camera_SoloGimbal drives a GoPro over the gimbal's MAVLink, which SIM_SoloGimbal does not answer)."""
    prefix = "MNT1" if v >= (4, 2) else "MNT"
    lines = ["# plan-and-fly: the Solo's MAVLink gimbal (SITL --gimbal) and a servo camera trigger (sitl/gimbal.py)",
             f"# mount: AP_Mount's SoloGimbal backend, its MAVLink on SERIAL{MAVLINK_GIMBAL_SERIAL} (the relay to SITL's --gimbal)",
             f"{prefix}_TYPE {MOUNT_TYPE_SOLO}", f"SERIAL{MAVLINK_GIMBAL_SERIAL}_PROTOCOL 1"]
    return "\n".join(lines + _camera_lines(v)) + "\n"


def write_params(workdir: Path, version: tuple | None, binary=None, gimbal: str = "servo") -> tuple[Path, str]:
    """RUN/sitl/camera-gimbal.parm for this generation and gimbal; (its path, where its mount lines came from)."""
    text, source = params_text(version, binary, gimbal)
    path = Path(workdir) / PARM_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path, source


def tilt_from_pwm(pwm: float, angle_min_deg: float = TILT_MIN_DEG, angle_max_deg: float = TILT_MAX_DEG,
                  servo_min: float = SERVO_MIN_PWM, servo_max: float = SERVO_MAX_PWM) -> float:
    """The mount's body-frame tilt (degrees) that a tilt servo's PWM stands for: SRV_Channels::move_servo maps
    [angle_min, angle_max] linearly onto [SERVOn_MIN, SERVOn_MAX]."""
    return angle_min_deg + (pwm - servo_min) / (servo_max - servo_min) * (angle_max_deg - angle_min_deg)
