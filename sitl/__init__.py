"""ArduCopter SITL as a managed process: find the binary, start it at a home, stop it, leave nothing.

API (what the MAVLink layer in ``mission/`` uses):

``find_binary(explicit=None) -> Path``
    The absolute path of the SITL binary: ``explicit`` (``--sitl-binary``), else ``$ARDUCOPTER_SITL``,
    else ``arducopter`` on PATH, else the cache ``$XDG_CACHE_HOME/plan-and-fly/sitl/arducopter``.
    A named path that is missing or not executable raises :class:`SitlBinaryUnusable` naming it;
    nothing found raises :class:`SitlNotFound` (the former is a subclass of the latter). Both
    ``str()`` to one line meant for the user (the CLI prints it and exits 2).

``SitlProcess(binary, home, instance=0, speedup=5.0, workdir=..., model="+", params=None, wipe=True,
*, start_timeout=30.0, extra_args=())``
    ``home`` = (lat, lon, alt AMSL m, heading deg); ``workdir`` is required (eeprom.bin, logs/ and
    sitl.log go there; SITL runs with it as cwd); ``params`` = list of .parm files passed as
    ``--defaults`` (default ``[default_params()]``), each first written for the binary's generation where
    it names parameters that generation calls otherwise or lacks (:mod:`sitl.generations`: a copy in
    ``workdir``; ``firmware_version`` and ``param_changes`` say what); ``wipe`` passes ``--wipe`` (start
    from defaults).
    ``start()`` / ``await start_async()`` return once TCP ``port`` listens (SITL's "SERIAL0 on TCP
    port N" line; nothing connects to it), raising :class:`SitlError` with the output tail if SITL
    exits early, the port is taken or ``start_timeout`` passes. The vehicle boots only when a
    client connects to ``url``: connect, then wait for readiness over MAVLink.
    ``stop(timeout=5)``: SIGTERM the process group, SIGKILL after ``timeout``; idempotent.
    ``with SitlProcess(...) as sitl:`` and ``async with SitlProcess(...) as sitl:`` stop it on any
    exit. Properties: ``port`` (5760+10*instance), ``url`` ("tcpout://127.0.0.1:PORT"),
    ``workdir``, ``stdout_path``, ``command``, ``pid``, ``returncode``, ``running``; methods
    ``log_files()`` (workdir/logs/*.BIN, newest last), ``output_tail()`` (last lines, one line).
    Start it from the thread that owns it (main thread or the event loop's): the child gets
    SIGKILL when that thread dies (PR_SET_PDEATHSIG).

``default_params() -> Path``
    The project's shipped copter-mstlbo.parm.

``parse_version(lines) / version_from_log(path) / version_from_autopilot_version(sw, custom)``
    The firmware's "ArduCopter V4.7.0-dev (2598e9d4)" string from STATUSTEXT texts, from a SITL
    output file, or from AUTOPILOT_VERSION's flight_sw_version/flight_custom_version. Current SITL
    does not print it to its output and sends the banner text only when asked: send
    MAV_CMD_DO_SEND_BANNER (42428) and read the STATUSTEXT that follows (it arrives before the ACK).
"""
from .binary import ENV_VAR, SitlBinaryUnusable, SitlNotFound, cache_dir, find_binary
from .process import SitlError, SitlProcess, default_params
from .version import parse_version, version_from_autopilot_version, version_from_log

__all__ = ["ENV_VAR", "SitlBinaryUnusable", "SitlError", "SitlNotFound", "SitlProcess", "cache_dir",
           "default_params", "find_binary", "parse_version", "version_from_autopilot_version",
           "version_from_log"]
