"""plan.png drawn by a second process, started before the plan and ready when the plan is.

Why: importing matplotlib (0.3-0.5 s) and drawing plan.png (0.25 s) were half of `plan-and-fly
--plan-only`'s time (docs/profile.md), and neither needs the plan until the drawing itself. With a
second core, a process forked at the start imports matplotlib while this one plans, then draws
while this one writes the other files.

The command line forks it first thing (``prestart``, from mission/cli/__init__.py), before its own
imports, so that the two processes import side by side; called from Python, ``plan_only`` forks it.
Only on Linux (fork) with two or more cores; elsewhere, and whenever the second process fails for
any reason but the disk's, plan.png is drawn here, as before. A disk error comes back as the
OSError it was, so the command reports it as it always has. The second process never outlives the
command: it reads its one job from a pipe and exits at the pipe's end, whether a job came or not.
"""
from __future__ import annotations

import atexit
import gc
import os
import pickle
import select
import signal
import sys

# How long to wait for the drawing before drawing here instead (a few seconds is normal).
ANSWER_TIMEOUT_S = 60.0
_prestarted = None  # the command line's FigureProcess, until plan_only takes it


def _worth() -> bool:
    return sys.platform.startswith("linux") and len(os.sched_getaffinity(0)) > 1


def prestart(argv: list[str]) -> None:
    """Fork plan.png's process now, where the command line is `plan-and-fly --plan-only ...`; it is
    ended at exit if the command never gets to the figure (a usage error, say)."""
    global _prestarted
    if _prestarted is None and "--plan-only" in argv[1:] and _worth():
        _prestarted = FigureProcess()
        atexit.register(_end_unclaimed)


def _end_unclaimed() -> None:
    global _prestarted
    if _prestarted is not None:
        os.kill(_prestarted.pid, signal.SIGTERM)
        _prestarted.close()
        _prestarted = None


class FigureProcess:
    """``draw(path, scenario, document, optimum_path)`` hands plan.png to the second process;
    ``finish()`` waits for it. Use as a context manager (``start()``), which ends the process."""

    def __init__(self):
        self._job = None
        sys.stdout.flush()
        sys.stderr.flush()  # a forked process would write what is buffered a second time
        job_r, self._job_w = os.pipe()
        self._answer_r, answer_w = os.pipe()
        self.pid = os.fork()
        if self.pid == 0:
            os.close(self._job_w)
            os.close(self._answer_r)
            _serve(job_r, answer_w)  # never returns
        os.close(job_r)
        os.close(answer_w)

    @classmethod
    def start(cls) -> "FigureProcess | _Here":
        """The command line's FigureProcess, or a new one where it pays (Linux, two cores or more),
        else one that draws here."""
        global _prestarted
        if _prestarted is not None:
            figure, _prestarted = _prestarted, None
            return figure
        return cls() if _worth() else _Here()

    def draw(self, path, scenario, document, optimum_path=None) -> None:
        self._job = (path, scenario, document, optimum_path)
        try:
            with os.fdopen(self._job_w, "wb") as job:
                pickle.dump(self._job, job, protocol=pickle.HIGHEST_PROTOCOL)
        except OSError:  # the process is gone: finish() draws here
            pass
        self._job_w = None

    def finish(self) -> None:
        """Wait for plan.png; raise the OSError the second process met writing it; draw it here if
        the process failed in any other way (its error, if it is ours, then shows here as usual)."""
        if self._job is None:
            return
        answer = self._answer()
        if answer and answer[0] == "ok":
            return
        if answer and answer[0] == "oserror":
            raise OSError(answer[1], answer[2], answer[3])
        from mstlbo.figures import plan_figure

        plan_figure(*self._job)

    def _answer(self):
        ready, _, _ = select.select([self._answer_r], [], [], ANSWER_TIMEOUT_S)
        if not ready:  # stuck: end it, and draw here
            os.kill(self.pid, signal.SIGKILL)
            return None
        data = _read_all(self._answer_r)
        try:
            return pickle.loads(data) if data else None
        except (pickle.UnpicklingError, EOFError):
            return None

    def close(self) -> None:
        if self._job_w is not None:  # no job came (the plan failed): the pipe's end tells it to go
            os.close(self._job_w)
            self._job_w = None
        if self._answer_r is not None:
            os.close(self._answer_r)
            self._answer_r = None
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is not None and self._job is not None:
            os.kill(self.pid, signal.SIGTERM)  # this command failed: its figure is not wanted
        self.close()
        return False


class _Here:
    """The same interface, drawing in this process."""

    def draw(self, path, scenario, document, optimum_path=None) -> None:
        from mstlbo.figures import plan_figure

        plan_figure(path, scenario, document, optimum_path)

    def finish(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _read_all(fd: int) -> bytes:
    """Everything written to the pipe until its write end closes."""
    chunks = []
    while chunk := os.read(fd, 1 << 16):
        chunks.append(chunk)
    return b"".join(chunks)


def _serve(job_r: int, answer_w: int) -> None:
    """The second process: import matplotlib, wait for the job, draw, answer, exit."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # Ctrl-C ends it at once; the command reports it
    gc.disable()  # a short job making no cycles worth collecting (as mission.cli's own imports)
    answer = None
    try:
        from mstlbo.figures import plan_figure, warm_up

        if not select.select([job_r], [], [], 0)[0]:
            warm_up()  # the job is not here yet: load the fonts meanwhile
        job = _read_all(job_r)
        if job:
            plan_figure(*pickle.loads(job))
            answer = ("ok",)
    except OSError as exc:
        answer = ("oserror", exc.errno, exc.strerror, exc.filename)
    except BaseException as exc:  # noqa: BLE001 - the command draws here instead, where its error shows
        answer = ("error", repr(exc))
    try:
        if answer is not None:
            os.write(answer_w, pickle.dumps(answer))
    finally:
        os._exit(0)  # not sys.exit: the command's own exit handlers and buffers are not this process's
