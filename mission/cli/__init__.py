"""The ``plan-and-fly`` command line: on top of mission.vehicle, mission.analysis, mstlbo and sitl."""
import gc

# The command line's imports (numpy, numba, pyproj, ...) allocate hundreds of thousands of objects and
# no garbage worth collecting; with the cyclic collector paused while they run, they take about a
# fifth less CPU time (docs/profile.md). It is switched back on (if it was on) as soon as they are done.
_collecting = gc.isenabled()
gc.disable()
try:
    from .main import main
finally:
    if _collecting:
        gc.enable()

__all__ = ["main"]
