"""The default plan's runs side by side in forked processes (mstlbo.optimise.restarts, --workers): the same plan, to
the bit, as one run after another; and where forking is not safe, one after another."""
import json
import subprocess
import sys
import textwrap
import threading

import pytest

CLI = [sys.executable, "-m", "mission.cli"]

# Run in a fresh interpreter: a pytest worker has threads of its own, and with any thread alive the runs
# are not forked (restarts.side_by_side), so the comparison would compare one after another with itself.
SAME = textwrap.dedent("""
    import json, sys
    import numpy as np
    from mstlbo.optimise import restarts
    from mstlbo.world.generate import street_grid_scenario
    from mstlbo.planning.plan import optimise
    from mstlbo.world.scenario import load_scenario

    forks = []
    real = restarts._forked_map
    restarts._forked_map = lambda fn, jobs, workers: forks.append(len(jobs)) or real(fn, jobs, workers)
    out = {}
    for name, sc in (("built-in", load_scenario(None)), ("town", street_grid_scenario(100, 2))):
        one = optimise(sc, seed=4, max_fes=12000, restarts=8, routes=True, workers=1)[1]
        two = optimise(sc, seed=4, max_fes=12000, restarts=8, routes=True, workers=2)[1]
        out[name] = {"x": bool(np.array_equal(one.x, two.x)), "cost": [one.cost, two.cost],
                     "history": one.history == two.history, "fes": [one.fes, two.fes],
                     "iterations": [one.iterations, two.iterations], "fallback": [one.fallback, two.fallback]}
    out["forks"] = forks
    print(json.dumps(out))
""")


def test_runs_side_by_side_give_the_plan_of_one_after_another():
    done = subprocess.run([sys.executable, "-c", SAME], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["forks"] == [8, 2, 8, 2]  # each scene: the 8 exploring runs, then the 2 polishes, forked
    for name in ("built-in", "town"):
        r = out[name]
        assert r["x"] and r["history"], name
        for key in ("cost", "fes", "iterations", "fallback"):
            assert r[key][0] == r[key][1], (name, key)
        assert r["fes"][0] == 12000


def test_no_fork_while_another_thread_lives():
    """A thread holding a lock when the process forks would leave it held in the child for ever."""
    from mstlbo.optimise import restarts

    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert not restarts.side_by_side(2, 20)
    finally:
        stop.set()
        t.join()
    assert not restarts.side_by_side(1, 20) and not restarts.side_by_side(2, 1)


def test_cli_workers_one_and_default_write_the_same_plan(tmp_path):
    docs = []
    for k, extra in enumerate((["--workers", "1"], [])):
        out = tmp_path / f"w{k}"
        r = subprocess.run([*CLI, "--plan-only", "--no-progress", "--max-fes", "20000", "--seed", "2", "--out", str(out),
                            *extra], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        doc = json.loads((out / "plan.json").read_text())
        doc.pop("wall_time_s")
        docs.append(doc)
    assert docs[0] == docs[1]


@pytest.mark.parametrize("value", ["-1", "two"])
def test_cli_refuses_a_bad_workers_count_in_one_line(tmp_path, value):
    r = subprocess.run([*CLI, "--plan-only", "--workers", value, "--out", str(tmp_path / "x")], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert "--workers" in r.stderr and len(r.stderr.strip().splitlines()) <= 3
    assert not (tmp_path / "x").exists()


# The reference optimum computed by a worker beside the polish runs (restarts.Alongside) is the one
# computed here, after them; an Alongside's exception comes back as itself. (A scene below a map's size:
# a map's reference is its corridor's, computed before the runs, mstlbo.search.corridor.)
ALONGSIDE = textwrap.dedent("""
    import json
    import numpy as np
    from mstlbo.optimise import restarts
    from mstlbo.world.generate import random_mixed_scenario_dict
    from mstlbo.planning.plan import PlanOptions, plan_scenario
    from mstlbo.world.scenario import scenario_from_dict
    from mstlbo.optimise.algorithms import ALGORITHMS

    forks = []
    real = restarts._forked_map
    restarts._forked_map = lambda fn, jobs, workers: forks.append(len(jobs)) or real(fn, jobs, workers)
    sc = scenario_from_dict(random_mixed_scenario_dict(0), "mixed")
    refs = [plan_scenario(sc, PlanOptions(seed=3, max_fes=8000, restarts=6, allowance=0.5, workers=w)).reference for w in (1, 2)]
    same = all(np.array_equal(getattr(refs[0], f), getattr(refs[1], f)) for f in ("length", "exact", "path", "upper", "upper_path"))

    def no_way():
        raise ValueError("no collision-free path: the test's")

    failing = restarts.Alongside(no_way)
    problem = __import__("mstlbo.cost.problem", fromlist=["PathProblem"]).PathProblem(sc)
    restarts.explore_then_polish(ALGORITHMS["mstlbo"], problem, 4000, 1, runs=4, polish=0.3, polish_top=2, workers=2,
                                 alongside=failing)
    computed_there = failing._outcome is not None
    try:
        failing.value()
        raised = None
    except ValueError as exc:
        raised = str(exc)
    print(json.dumps({"forks": forks, "same": bool(same), "there": computed_there, "raised": raised}))
""")


def test_the_reference_computed_beside_the_polish_is_the_one_computed_after_it():
    done = subprocess.run([sys.executable, "-c", ALONGSIDE], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["forks"] == [6, 3, 4, 3]  # the 2 polishes and the reference beside them; then the failing one
    assert out["same"] and out["there"]
    assert out["raised"] == "no collision-free path: the test's"


# In a fresh interpreter, as above: an Alongside not waited for (a map's plan.json scenario), offered to the exploring
# runs' workers, where a single polish runs alone; the plan the same as without it.
OFFERED_EARLY = """
import json
import numpy as np
from mstlbo.optimise import restarts
from mstlbo.optimise.algorithms import ALGORITHMS
from mstlbo.cost.problem import PathProblem
from mstlbo.world.generate import random_mixed_scenario_dict
from mstlbo.world.scenario import scenario_from_dict

forks = []
real = restarts._forked_map
restarts._forked_map = lambda fn, jobs, workers: forks.append(len(jobs)) or real(fn, jobs, workers)
problem = PathProblem(scenario_from_dict(random_mixed_scenario_dict(5), "mixed"))
out = {}
for name in ("beside", "none"):
    beside = restarts.Alongside(lambda: "encoded", wait=False) if name == "beside" else None
    r = restarts.explore_then_polish(ALGORITHMS["mstlbo"], problem, 3000, 7, runs=3, polish=0.3, polish_top=1, workers=2,
                                     alongside=beside)
    out[name] = {"x": r.x.tolist(), "cost": r.cost, "fes": r.fes, "forks": forks[:],
                 "computed": beside is not None and beside.computed() and beside.value() == "encoded"}
    forks.clear()
print(json.dumps(out))
"""


def test_an_alongside_not_waited_for_is_offered_to_the_exploring_runs_too():
    """Where the polish is a single run (a map's corridor: restarts._placed_runs forks nothing for it), an Alongside not
    waited for goes to the exploring runs' first free worker: computed beside them, and the same plan as without it."""
    done = subprocess.run([sys.executable, "-c", OFFERED_EARLY], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["beside"]["forks"] == [4] and out["none"]["forks"] == [3]  # 3 exploring runs (and it); the polish alone
    assert out["beside"]["computed"]
    assert out["beside"]["x"] == out["none"]["x"] and out["beside"]["cost"] == out["none"]["cost"]
    assert out["beside"]["fes"] == out["none"]["fes"]
