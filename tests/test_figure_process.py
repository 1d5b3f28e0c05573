"""plan.png drawn by a second process while the plan is computed (mission/cli/figure_process.py):
the same bytes as drawn here, the disk's errors as the command's own, any other failure drawn here,
and no process left behind."""
import os
import signal
import subprocess
import sys

import pytest

from mission.cli.figure_process import FigureProcess
from mstlbo.figures import plan_figure
from mstlbo.planning import plan
from mstlbo.scenario import load_scenario

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the second process is forked: Linux only")


@pytest.fixture(scope="module")
def planned():
    scenario = load_scenario(None)
    doc, _ = plan(scenario, seed=2, max_fes=3000, restarts=2)
    return scenario, doc


def no_children_left():
    try:
        os.waitpid(-1, os.WNOHANG)
    except ChildProcessError:
        return True
    return False


def test_the_figure_drawn_aside_is_the_one_drawn_here(tmp_path, planned):
    scenario, doc = planned
    with FigureProcess() as figure:
        figure.draw(tmp_path / "aside.png", scenario, doc)
        figure.finish()
    plan_figure(tmp_path / "here.png", scenario, doc)
    assert (tmp_path / "aside.png").read_bytes() == (tmp_path / "here.png").read_bytes()
    assert no_children_left()


def test_a_disk_error_in_the_second_process_is_the_commands_one_line(tmp_path):
    (tmp_path / "plan.png").mkdir()  # plan.png cannot be written: the second process meets the error
    r = subprocess.run([sys.executable, "-m", "mission.cli", "--plan-only", "--no-progress", "--max-fes", "2000",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == f"plan-and-fly: --out: cannot write {tmp_path / 'plan.png'}: Is a directory"
    assert (tmp_path / "plan.png").is_dir() and not list((tmp_path / "plan.png").iterdir())
    assert not list(tmp_path.glob(".plan.png.*"))  # nor a temporary file left beside it


def test_any_other_failure_of_the_second_process_draws_here(tmp_path, planned):
    scenario, doc = planned
    with FigureProcess() as figure:
        os.kill(figure.pid, signal.SIGKILL)
        figure.draw(tmp_path / "plan.png", scenario, doc)
        figure.finish()
    assert (tmp_path / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    broken = {k: v for k, v in doc.items() if k != "path_enu"}
    with FigureProcess() as figure:  # the second process fails drawing it; here, the same error shows
        figure.draw(tmp_path / "broken.png", scenario, broken)
        with pytest.raises(KeyError, match="path_enu"):
            figure.finish()
    assert not (tmp_path / "broken.png").exists()
    assert no_children_left()


def test_a_command_that_fails_before_the_figure_leaves_no_process(tmp_path):
    from mission.cli import main

    assert main(["--plan-only", "--no-progress", "--restarts", "0", "--out", str(tmp_path)]) == 2
    assert no_children_left()
    assert not tmp_path.exists() or not list(tmp_path.iterdir())


def test_the_command_draws_plan_png_in_the_process_it_forked_first(tmp_path):
    """As a command (`plan-and-fly --plan-only`), mission.cli's import forks plan.png's process: the
    planner itself never imports matplotlib, and plan.png is there when the command ends."""
    code = ("import sys; sys.argv = ['plan-and-fly', '--plan-only', '--no-progress', '--max-fes', '3000', '--out', sys.argv[1]]; "
            "import mission.cli; from mission.cli import figure_process as fp; forked = fp._prestarted is not None; "
            "rc = mission.cli.main(); print(rc, forked, 'matplotlib' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.stdout.split()[-3:] == ["0", "True", "False"], r.stdout + r.stderr
    assert (tmp_path / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
