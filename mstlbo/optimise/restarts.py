"""Independent restarts: one budget split over R runs of any optimiser, the best run kept.

Path planning among obstacles is multimodal: a run settles early on one way around each tree and
spends the rest of its budget refining it (docs/paper-notes.md). R shorter runs from independent
seeds find the best way around far more often, at the same total number of evaluations.

The runs are independent, so with ``workers`` > 1 they run side by side in forked processes (on
Linux, from a process with no other thread): each run draws from its own generator and the results are
put together in the runs' order, so the plan is the same, to the bit, as one after another.
"""
from __future__ import annotations

import sys
import threading
import time
from dataclasses import replace

import numpy as np

from .budget import OptimizeResult
from ..cost.problem import check_path


def budget_shares(max_fes: int, runs: int) -> list[int]:
    """max_fes split as evenly as integers allow over runs; the shares add up to max_fes."""
    base, extra = divmod(max_fes, runs)
    return [base + (1 if j < extra else 0) for j in range(runs)]


def with_restarts(algorithm, problem, max_fes: int, seed=None, runs: int = 1, progress=None, routes=(),
                  workers: int = 1, **options) -> OptimizeResult:
    """Run ``algorithm`` ``runs`` times on shares of ``max_fes``; run j is seeded with (seed, j).

    routes: decision vectors (mstlbo.search.routes.route_seeds); run j < len(routes) starts from random
    via-point paths with routes[j] among them (its population drawn from the generator (seed, j, 1)).
    runs=1 is exactly ``algorithm(problem, max_fes, seed)``. The result is the best run's, with the
    evaluations, iterations and wall time of all runs, and a history (fes, iteration, best so far)
    over the whole budget; its wall time is the time the runs took, side by side or not. workers: runs
    at once (side_by_side).
    """
    if runs < 1 or runs > max_fes:
        raise ValueError(f"restarts must be between 1 and max_fes ({max_fes}), got {runs}")
    if runs == 1 and not routes:
        return algorithm(problem, max_fes=max_fes, seed=seed, progress=progress, **options)
    t0 = time.perf_counter()
    result = _combined(_independent_runs(algorithm, problem, max_fes, seed, runs, progress, routes, options, workers), max_fes, seed)
    return replace(result, wall_time=time.perf_counter() - t0)


# An exploring run from random paths stops once it has spent this share of its budget without evaluating
# one penalty-free path, where a route-seeded run of the plan starts from one (explore_then_polish). On a
# map such runs never find one (every random way crosses buildings) and were half of a town's planning
# time; on the paper's open scenes every run finds one within the first 5 % of its share, so the rule
# never fires there (docs/planning.md, "The default plan"). Its unspent evaluations are not spent.
GIVE_UP_SHARE = 0.5


def _independent_runs(algorithm, problem, max_fes, seed, runs, progress, routes, options, workers=1,
                      give_up: float | None = None, random_runs: bool = True,
                      alongside: Alongside | None = None) -> list[OptimizeResult]:
    """The ``runs`` runs of with_restarts (its callers check ``runs``), each with its history placed;
    ``give_up``: the runs from random paths stop after that share of theirs without a penalty-free path
    (budget.Evaluator); ``random_runs`` False: only the runs started from ``routes`` run (the others' shares
    are not spent); ``alongside``: _placed_runs'."""
    jobs = []
    for j, share in enumerate(budget_shares(max_fes, runs)):
        opts = options
        if j >= len(routes) and not random_runs:
            break
        if j < len(routes):
            opts = {**options, "init": _seeded_population(algorithm, problem, routes[j], None if seed is None else [seed, j, 1],
                                                           options)}
        elif give_up is not None:
            opts = {**options, "give_up": give_up}
        jobs.append((problem, share, None if seed is None else [seed, j], opts))
    return _placed_runs(algorithm, jobs, 0, 0, float("inf"), progress, max_fes, workers, alongside)


class Alongside:
    """fn() computed by a forked worker beside the polish runs, where one core would otherwise wait for
    the slower of them (explore_then_polish; mstlbo.planning.plan's reference optimum, 0.1 s of a town's
    plan); where no worker computed it (the runs one after another), ``value()`` computes it here.
    ``value()`` returns what fn returned, or raises what it raised. ``wait`` False: the polishes' end is not waited
    past for it (where it is not done by then, the worker is ended and computed() is False: a map's plan.json
    scenario, which the plan then encodes where it is written)."""

    def __init__(self, fn, wait: bool = True):
        self.fn = fn
        self.wait = wait
        self._outcome = None

    def run(self):
        try:
            return ("value", self.fn())
        except Exception as exc:  # noqa: BLE001 - handed to value()'s caller, as if fn had run there
            return ("error", exc)

    def computed(self) -> bool:
        """Whether a worker has computed it (value() then only hands it over)."""
        return self._outcome is not None

    def value(self):
        if self._outcome is None:
            self._outcome = self.run()
        kind, value = self._outcome
        if kind == "error":
            raise value
        return value


def _placed_runs(algorithm, jobs, offset: int, iterations: int, best: float, progress, max_fes: int, workers: int,
                 alongside: Alongside | None = None):
    """The runs ``jobs`` ((problem, max_fes, seed, options) each) one after another, each placed after
    the ones before it in the budget (from ``offset`` evaluations and ``iterations`` iterations, the
    best so far ``best``); ``workers`` of them at once where side_by_side can (the same results), and
    then ``alongside`` too, by the first worker free (where no worker has computed it yet)."""
    results = []
    forked = side_by_side(workers, len(jobs))

    def placed(r):
        nonlocal offset, iterations, best
        results.append(_placed(r, offset, iterations, best))
        best = min(best, r.cost)
        offset += r.fes
        iterations += r.iterations
        if progress is not None and forked:  # a forked run ticks nothing here: its end does
            progress(offset, max_fes, best)

    def run(problem, share, seed, opts, tick=None):
        return algorithm(problem, max_fes=share, seed=seed, progress=tick, **opts)

    if forked:
        beside = alongside is not None and not alongside.computed()
        tasks = [(run, *job) for job in jobs] + ([(alongside.run,)] if beside else [])
        for k, r in enumerate(_forked_map(_call, tasks, workers)):
            if k < len(jobs):
                placed(r)
            else:
                alongside._outcome = r
        return results
    for job in jobs:
        off = offset
        tick = None if progress is None else (lambda f, m, b, off=off, top=best: progress(off + f, max_fes, min(b, top)))
        placed(run(*job, tick))
    return results


def _call(fn, *args):
    return fn(*args)


def side_by_side(workers: int, runs: int) -> bool:
    """Whether ``runs`` runs go to ``workers`` forked processes: more than one of each, Linux's fork, and no
    other thread in this process (a thread holding a lock when the process forks leaves it held in the
    child for ever; tqdm's monitor thread is idle but counts, so the bar's is switched off, TqdmProgress)."""
    return workers > 1 and runs > 1 and sys.platform.startswith("linux") and threading.active_count() == 1


_FORKED = None  # (function, jobs) for the forked workers: inherited through fork, never pickled


def _forked_task(i: int):
    fn, jobs = _FORKED
    return fn(*jobs[i])


def _forked_map(fn, jobs: list, workers: int):
    """fn(*job) for each job, in order, computed by ``workers`` forked processes (results pickled back); the last one
    only where it is done by the time the others are, if it is an Alongside's that is not waited for."""
    import multiprocessing

    global _FORKED
    _FORKED = (fn, jobs)
    last = getattr(jobs[-1][0], "__self__", None) if jobs else None
    optional = isinstance(last, Alongside) and not last.wait
    try:
        sys.stdout.flush()
        sys.stderr.flush()  # a forked process would write what is buffered a second time
        with multiprocessing.get_context("fork").Pool(min(workers, len(jobs))) as pool:
            results = pool.imap(_forked_task, range(len(jobs)))
            for _ in range(len(jobs) - optional):
                yield next(results)
            if optional:
                try:
                    yield results.next(timeout=0)
                except multiprocessing.TimeoutError:
                    pass  # not done: ended with the pool
    finally:
        _FORKED = None


def _placed(r: OptimizeResult, offset: int, iterations: int, best: float) -> OptimizeResult:
    """``r`` with its history moved to where it ran in the whole budget (after ``offset`` evaluations
    and ``iterations`` iterations), its best-so-far starting from ``best``."""
    return replace(r, history=[(offset + f, iterations + it, min(best, c)) for f, it, c in r.history])


def _ranked(results):
    """Best first; a feasible run beats a cheaper infeasible one."""
    return sorted(results, key=lambda r: (not r.feasible, r.cost))


def _combined(results: list[OptimizeResult], max_fes: int, seed) -> OptimizeResult:
    """The best of consecutive runs, carrying all their evaluations, iterations, time and history."""
    top = _ranked(results)[0]
    history = [h for r in results for h in r.history]
    # As for one run (budget.finish): the least cost found is below the plan's, through a safe range.
    # A run whose colliding least cost was dearer than the plan does not count.
    least = min((c for _, _, c in history), default=top.cost)
    return replace(top, fes=sum(r.fes for r in results), max_fes=max_fes, iterations=sum(r.iterations for r in results),
                   seed=seed, history=history, wall_time=sum(r.wall_time for r in results),
                   initial_cost=min(r.initial_cost for r in results),
                   fallback=top.fallback or least < top.cost - 1e-9 * max(1.0, abs(top.cost)))


def explore_then_polish(algorithm, problem, max_fes: int, seed=None, runs: int = 10, polish: float = 0.3,
                        polish_noise: float = 0.005, progress=None, polish_options=None, routes=(), polish_top: int = 1,
                        workers: int = 1, alongside: Alongside | None = None, random_runs: bool = True,
                        **options) -> OptimizeResult:
    """``runs`` short independent runs share ``1 - polish`` of the budget (each finds one way round
    the trees); then the best ``polish_top`` of them are refined, one after another, each by one run
    with an equal part of the remaining ``polish`` share, started from it (its population: that path
    and copies of it moved by ``polish_noise`` x the box, normal). Every evaluation of both stages
    counts against the one ``max_fes``. The best run of either stage is the result.

    polish_options: options for the polish runs only (e.g. a smaller mutation_scale). workers: runs at
    once, in each stage (with_restarts). alongside: an Alongside that a forked worker computes beside
    the polish runs (where they are forked; else its value() computes it when asked). random_runs False:
    of the exploring runs only those started from ``routes`` run (a map's, from its best known path:
    mstlbo.search.corridor.random_runs); their shares are those of ``runs`` runs all the same.
    """
    if polish <= 0:
        return with_restarts(algorithm, problem, max_fes, seed, runs, progress, routes, workers, **options)
    if not 0 < polish < 1:
        raise ValueError(f"polish must be in [0, 1), got {polish}")
    polish_fes = int(round(polish * max_fes))
    explore_fes = max_fes - polish_fes
    polish_top = max(1, min(polish_top, runs))
    if runs < 1 or runs > explore_fes or polish_fes < polish_top:
        raise ValueError(f"{runs} runs and a polish share of {polish} do not fit a budget of {max_fes}")
    t0 = time.perf_counter()
    # Where a route starts a run from a collision-free path, the runs from random paths that evaluate no
    # penalty-free one in GIVE_UP_SHARE of theirs stop: they could only matter by beating a run that has one.
    # (Without runs from random paths, as on a map with a feasible path known, nothing is checked: none would stop.)
    give_up = GIVE_UP_SHARE if random_runs and any(check_path(problem.scenario, problem.paths(r[None])[0]).feasible
                                                   for r in routes) else None
    if not random_runs and not routes:
        raise ValueError("random_runs=False needs routes to start from")
    # An Alongside not waited for is offered to the exploring runs' first free worker too (a map's: its two runs, from
    # the best known path and from the way round what cannot be flown over, end a second or more apart corner to
    # corner, where its single polish runs alone, with nothing beside it); the polishes take it where it is not done.
    early = alongside if alongside is not None and not alongside.wait else None
    explored = _independent_runs(algorithm, problem, explore_fes, seed, runs, progress, routes, options, workers, give_up,
                                 random_runs, early)
    popts = {**options, **(polish_options or {})}
    n = _population(algorithm, popts)
    ranked = _ranked(explored)
    jobs = []
    for k, (start, share) in enumerate(zip(ranked[:polish_top], budget_shares(polish_fes, polish_top))):
        # The first polish keeps the generator (seed, runs) of the single-polish plans before polish_top.
        stream = None if seed is None else ([seed, runs] if k == 0 else [seed, runs, k])
        rng = np.random.default_rng(stream)
        x0 = start.x[None] + rng.normal(0.0, polish_noise, (n, problem.dim)) * (problem.upper - problem.lower)
        x0[0] = start.x  # the path itself, unperturbed: the polish can only improve on it
        # A run whose least cost collided (a tree line whose safe ranges overlap: the paper's penalty
        # for the overlap is less than the detour) is polished feasibility first, or it slides back in.
        target = problem.feasibility_first_twin() if start.fallback else problem
        jobs.append((target, share, stream, {**popts, "init": x0}))
    # The polishes placed after what the exploring runs spent (their share where none stopped early).
    polished = _placed_runs(algorithm, jobs, sum(r.fes for r in explored), sum(r.iterations for r in explored), ranked[0].cost,
                            progress, max_fes, workers, alongside)
    result = _combined(explored + polished, max_fes, seed)
    return replace(result, initial_cost=min(r.initial_cost for r in explored), wall_time=time.perf_counter() - t0)


def _seeded_population(algorithm, problem, route: np.ndarray, seed, options) -> np.ndarray:
    """A run's initial population: random via-point paths, the route as its first member."""
    from .algorithms.common import via_paths

    x = via_paths(np.random.default_rng(seed), problem, _population(algorithm, options))
    x[0] = route
    return x


def _population(algorithm, options) -> int:
    """The population (or archive) size a run of ``algorithm`` with ``options`` has."""
    return options.get("pop_size", options.get("archive", _population_size(algorithm)))


def _population_size(algorithm) -> int:
    """The default population (or archive) size of an optimiser function, from its signature."""
    import inspect

    params = inspect.signature(algorithm).parameters
    for name in ("pop_size", "archive"):
        if name in params:
            return int(params[name].default)
    raise ValueError(f"cannot tell the population size of {algorithm.__name__}")
