"""Independent restarts: one budget split over R runs of any optimiser, the best run kept.

Path planning among obstacles is multimodal: a run settles early on one way around each tree and
spends the rest of its budget refining it (docs/paper-notes.md). R shorter runs from independent
seeds find the best way around far more often, at the same total number of evaluations.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .budget import OptimizeResult


def budget_shares(max_fes: int, runs: int) -> list[int]:
    """max_fes split as evenly as integers allow over runs; the shares add up to max_fes."""
    base, extra = divmod(max_fes, runs)
    return [base + (1 if j < extra else 0) for j in range(runs)]


def with_restarts(algorithm, problem, max_fes: int, seed=None, runs: int = 1, progress=None, routes=(),
                  **options) -> OptimizeResult:
    """Run ``algorithm`` ``runs`` times on shares of ``max_fes``; run j is seeded with (seed, j).

    routes: decision vectors (mstlbo.routes.route_seeds); run j < len(routes) starts from random
    via-point paths with routes[j] among them (its population drawn from the generator (seed, j, 1)).
    runs=1 is exactly ``algorithm(problem, max_fes, seed)``. The result is the best run's, with the
    evaluations, iterations and wall time of all runs, and a history (fes, iteration, best so far)
    over the whole budget.
    """
    if runs < 1 or runs > max_fes:
        raise ValueError(f"restarts must be between 1 and max_fes ({max_fes}), got {runs}")
    if runs == 1 and not routes:
        return algorithm(problem, max_fes=max_fes, seed=seed, progress=progress, **options)
    return _combined(_independent_runs(algorithm, problem, max_fes, seed, runs, progress, routes, options), max_fes, seed)


def _independent_runs(algorithm, problem, max_fes, seed, runs, progress, routes, options) -> list[OptimizeResult]:
    """The ``runs`` runs of with_restarts (its callers check ``runs``), each with its history placed."""
    results, used, iterations, best = [], 0, 0, float("inf")
    for j, share in enumerate(budget_shares(max_fes, runs)):
        offset = used
        tick = None if progress is None else (lambda f, m, b, off=offset: progress(off + f, max_fes, min(b, best)))
        opts = options
        if j < len(routes):
            opts = {**options, "init": _seeded_population(algorithm, problem, routes[j], None if seed is None else [seed, j, 1],
                                                           options)}
        r = algorithm(problem, max_fes=share, seed=None if seed is None else [seed, j], progress=tick, **opts)
        results.append(_placed(r, offset, iterations, best))
        best = min(best, r.cost)
        used += r.fes
        iterations += r.iterations
    return results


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
                        **options) -> OptimizeResult:
    """``runs`` short independent runs share ``1 - polish`` of the budget (each finds one way round
    the trees); then the best ``polish_top`` of them are refined, one after another, each by one run
    with an equal part of the remaining ``polish`` share, started from it (its population: that path
    and copies of it moved by ``polish_noise`` x the box, normal). Every evaluation of both stages
    counts against the one ``max_fes``. The best run of either stage is the result.

    polish_options: options for the polish runs only (e.g. a smaller mutation_scale).
    """
    if polish <= 0:
        return with_restarts(algorithm, problem, max_fes, seed, runs, progress, routes, **options)
    if not 0 < polish < 1:
        raise ValueError(f"polish must be in [0, 1), got {polish}")
    polish_fes = int(round(polish * max_fes))
    explore_fes = max_fes - polish_fes
    polish_top = max(1, min(polish_top, runs))
    if runs < 1 or runs > explore_fes or polish_fes < polish_top:
        raise ValueError(f"{runs} runs and a polish share of {polish} do not fit a budget of {max_fes}")
    explored = _independent_runs(algorithm, problem, explore_fes, seed, runs, progress, routes, options)
    done = list(explored)
    popts = {**options, **(polish_options or {})}
    n = _population(algorithm, popts)
    ranked = _ranked(explored)
    best = ranked[0].cost
    offset, iterations = explore_fes, sum(r.iterations for r in explored)
    for k, (start, share) in enumerate(zip(ranked[:polish_top], budget_shares(polish_fes, polish_top))):
        # The first polish keeps the generator (seed, runs) of the single-polish plans before polish_top.
        stream = None if seed is None else ([seed, runs] if k == 0 else [seed, runs, k])
        rng = np.random.default_rng(stream)
        x0 = start.x[None] + rng.normal(0.0, polish_noise, (n, problem.dim)) * (problem.upper - problem.lower)
        x0[0] = start.x  # the path itself, unperturbed: the polish can only improve on it
        tick = None if progress is None else (lambda f, m, b, off=offset, best=best: progress(off + f, max_fes, min(b, best)))
        # A run whose least cost collided (a tree line whose safe ranges overlap: the paper's penalty
        # for the overlap is less than the detour) is polished feasibility first, or it slides back in.
        target = replace(problem, feasibility_first=True) if start.fallback else problem
        r = algorithm(target, max_fes=share, seed=stream, progress=tick, **{**popts, "init": x0})
        done.append(_placed(r, offset, iterations, best))
        best = min(best, r.cost)
        offset += r.fes
        iterations += r.iterations
    result = _combined(done, max_fes, seed)
    return replace(result, initial_cost=min(r.initial_cost for r in explored))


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
