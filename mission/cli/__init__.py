"""The ``plan-and-fly`` command line: on top of mission.vehicle, mission.analysis, mstlbo and sitl."""
import gc
import sys

from . import figure_process

# `plan-and-fly --plan-only` draws plan.png in a second process; forked here, before the imports
# below, it imports matplotlib while this one imports the planner (figure_process.py).
figure_process.prestart(sys.argv)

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
