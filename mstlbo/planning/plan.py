"""Planning as a job, through one door: plan_scenario(scenario, PlanOptions) -> Plan (plan.json's document, the
optimiser's result, the reference optimum), and plan.json and plan.png written from it."""
from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from pathlib import Path

from ..search import corridor
from ..optimise.algorithms import ALGORITHMS
from ..optimise.budget import DEFAULT_MAX_FES, OptimizeResult
from ..world.export import encoded_ahead, plan_document, scenario_json, write_plan
from ..search.optimum import Optimum
from ..search.optimum import optimum as reference_optimum
from ..cost.problem import PathProblem, Weights, check_path
from ..optimise.restarts import Alongside, explore_then_polish
from ..world.scenario import Scenario, ScenarioError, with_safety_margin


class TqdmProgress:
    """An Evaluator progress callback drawing a tqdm bar on stderr."""

    def __init__(self, label: str, total: int, enabled: bool = True):
        from tqdm import tqdm

        # No monitor thread: the runs may fork (restarts.side_by_side), which a live thread forbids.
        tqdm.monitor_interval = 0
        self.bar = tqdm(total=total, desc=label, unit="fe", unit_scale=True, file=sys.stderr,
                        disable=not enabled, leave=False, mininterval=0.2)

    def __call__(self, fes: int, max_fes: int, best: float) -> None:
        self.bar.update(fes - self.bar.n)
        self.bar.set_postfix_str(f"best {best:.2f}", refresh=False)

    def close(self) -> None:
        self.bar.close()


# The default plan (plan-and-fly without --restarts): MS-TLBO, 70% of the budget over 20 short
# independent runs of N = 50 learners (each finds one way round the trees), then the best one
# polished with the other 30% (mstlbo.optimise.restarts.explore_then_polish). Chosen on random scenarios 0-7
# and 200-211 only (scripts/tune_default.py, docs/paper-notes.md); benchmarks default to one run.
DEFAULT_RESTARTS = 20
DEFAULT_POLISH = 0.3
# How many of the best short runs share the polish (each its equal part): with roadmap routes the
# best run after the short stage is not always on the best way round (docs/paper-notes.md).
DEFAULT_POLISH_TOP = 2
# Options of the short runs (restarts > 1 only; a single run keeps the algorithm's own defaults).
RESTART_OPTIONS = {"mstlbo": {"pop_size": 50}}
# The share of those runs that start from a roadmap route (mstlbo.search.routes); the others are all random.
ROUTE_RUNS_SHARE = 0.5


def polish_share(restarts: int, max_fes: int, polish: float | None = None) -> float:
    """The polish share a plan uses: none for a single run (the paper's), DEFAULT_POLISH otherwise,
    and none where the budget is too small to give every exploring run an evaluation."""
    if polish is None:
        polish = DEFAULT_POLISH if restarts > 1 else 0.0
    if polish and (max_fes - int(round(polish * max_fes)) < restarts or int(round(polish * max_fes)) < 1):
        return 0.0
    return polish


def run_strategy(problem: PathProblem, max_fes: int = DEFAULT_MAX_FES, seed=None, algorithm: str = "mstlbo",
                 restarts: int = DEFAULT_RESTARTS, polish: float | None = None, progress=None,
                 routes: bool | None = None, workers: int = 1, alongside=None, seeds=None, stall: int | None = None,
                 random_runs: bool = True, polish_top: int | None = None) -> OptimizeResult:
    """R runs of ``algorithm`` then a polish of the best (polish_share), all within ``max_fes``;
    ``workers`` runs at once (mstlbo.optimise.restarts: the same result); ``alongside``: a restarts.Alongside
    for a worker beside the polish.

    routes: start the first ROUTE_RUNS_SHARE of the runs from the roadmap's diverse routes
    (mstlbo.search.routes); default: with restarts, not for the paper's single run. seeds: the routes' decision
    vectors where the caller has them (a map's corridor: the best feasible path known first), else found here.
    stall: every run stops after that many iterations without a better cost (budget.Evaluator); random_runs
    False: only the runs from routes explore (restarts.explore_then_polish). polish_top: how many of the best runs
    are polished; None: DEFAULT_POLISH_TOP where runs start from routes and from random paths, else 1 (_polish_top)."""
    share = polish_share(restarts, max_fes, polish)
    options = RESTART_OPTIONS.get(algorithm, {}) if restarts > 1 else {}
    if stall is not None:
        options = {**options, "stall": stall}
    wanted = max(1, int(restarts * ROUTE_RUNS_SHARE))
    if not (routes if routes is not None else restarts > 1):
        seeds = ()
    elif seeds is not None:
        seeds = list(seeds)[:wanted]
    else:
        from ..search.routes import route_seeds

        seeds = route_seeds(problem, wanted)
    return explore_then_polish(ALGORITHMS[algorithm], problem, max_fes, seed, restarts, share, progress=progress,
                               routes=seeds, polish_top=_polish_top(polish_top, seeds, random_runs), workers=workers, alongside=alongside,
                               random_runs=random_runs or not seeds, **options)


def _polish_top(asked: int | None, seeds, random_runs: bool) -> int:
    """How many of the best short runs are polished (explore_then_polish's polish_top): ``asked`` where given; else
    DEFAULT_POLISH_TOP where the runs start from routes and from random paths, and 1 where they start only from
    routes (a map's corridor, from the best feasible path known: mstlbo.search.corridor.random_runs) or from none.
    There the second run is on another way round, which the reference's exact search has tried, like the runs from
    random paths that are not started; its polish, feasibility first where its least cost collided, kept lowering
    its penalties and never stalled: 22,500 of the 25,710 evaluations and some 2 s of a corner-to-corner flight
    across 10,000 obstacles, ending at a cost of 6,424 against the best run's 3,952 (issue 33; the comparison on
    unseen towns: docs/benchmarks.md)."""
    if asked is not None:
        return asked
    return DEFAULT_POLISH_TOP if seeds and random_runs else 1


def optimise(scenario: Scenario, algorithm: str = "mstlbo", seed: int = 1, max_fes: int = DEFAULT_MAX_FES,
             collision: str = "segment", weights: Weights | None = None, progress: bool = False,
             restarts: int = 1, polish: float | None = None, routes: bool | None = None,
             workers: int = 1, alongside=None, seeds=None, stall: int | None = None,
             random_runs: bool = True, polish_top: int | None = None) -> tuple[PathProblem, OptimizeResult]:
    """``seeds``: a callable problem -> the routes' decision vectors (run_strategy), or None; stall,
    random_runs, polish_top: run_strategy's."""
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r}; choose from {', '.join(ALGORITHMS)}")
    problem = PathProblem(scenario, collision=collision, weights=weights or Weights())
    bar = TqdmProgress(f"{algorithm} seed {seed}", max_fes, enabled=progress)
    try:
        result = run_strategy(problem, max_fes, seed, algorithm, restarts, polish, progress=bar, routes=routes, workers=workers,
                              alongside=alongside, seeds=None if seeds is None else seeds(problem), stall=stall,
                              random_runs=random_runs, polish_top=polish_top)
    finally:
        bar.close()
    return problem, result


# On a map's corridor (mstlbo.search.corridor) the default plan's runs start from the best feasible path known, and
# each stops once its best cost has not improved for this many iterations (budget.STALL_TOLERANCE): on the
# street-grid towns no run ever improved on that path, and 150,000 evaluations of a 100-waypoint path across
# 10,000 obstacles are half a minute of CPU (docs/planning.md, "Maps at their real size").
MAP_STALL = 20

DEFAULT_FLIGHT_ALLOWANCE = 0.5  # metres; see with_allowance


def with_allowance(scenario: Scenario, allowance: float) -> Scenario:
    """The scenario the planner works on: every safe range grown by ``allowance`` metres.

    A plan that is optimal lies exactly on its safe circles, and an autopilot rounds corners and
    wobbles by centimetres to decimetres (ArduCopter SITL cut 5 cm into a 1 m margin), so a plan on
    the margin is flown inside it. Planning with margin + allowance keeps the flight outside the
    margin the scenario asks for, which is what the analysis then measures.
    """
    if allowance < 0:
        raise ValueError(f"the flight allowance must be >= 0, got {allowance}")
    if allowance == 0:
        return scenario
    try:
        return with_safety_margin(scenario, scenario.safety_margin + allowance)
    except ScenarioError as exc:
        raise ScenarioError(exc.source, exc.field, f"{exc.why} once the flight allowance of {allowance:g} m is added to "
                            "the safety margin (--flight-allowance)") from None


@dataclass(frozen=True)
class PlanOptions:
    """How to plan: the command line's planning options, with its defaults (the default plan).

    waypoints: interior waypoints, N (1-100), "auto" (one per turn of the way round, counted on the scenario
    as planned, safe ranges grown by the allowance), or None: as the scenario says. allowance: metres added
    to every safe range for the plan (with_allowance). routes: start runs from roadmap routes (default: with
    restarts). workers: runs planned at once (>= 1; the same plan whatever the count). polish: run_strategy's."""
    algorithm: str = "mstlbo"
    seed: int = 1
    max_fes: int = DEFAULT_MAX_FES
    collision: str = "segment"
    allowance: float = DEFAULT_FLIGHT_ALLOWANCE
    restarts: int = DEFAULT_RESTARTS
    polish: float | None = None
    routes: bool | None = None
    workers: int = 1
    waypoints: int | str | None = None
    progress: bool = False

    def check(self) -> None:
        """Raise PlanOptionError for the first option that cannot be planned with; the waypoints are
        checked where they are resolved (resolve_waypoints)."""
        if self.algorithm not in ALGORITHMS:
            raise PlanOptionError("algorithm", f"must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}")
        if self.max_fes < 1:
            raise PlanOptionError("max_fes", f"must be >= 1, got {self.max_fes}")
        if self.allowance < 0:
            raise PlanOptionError("allowance", f"must be >= 0, got {self.allowance}")
        if not 1 <= self.restarts <= self.max_fes:
            raise PlanOptionError("restarts", f"must be between 1 and max_fes, got {self.restarts}")
        if self.workers < 1:
            raise PlanOptionError("workers", f"must be >= 1, got {self.workers}")


class PlanOptionError(ValueError):
    """An option of PlanOptions that cannot be planned with: ``option`` (its field name) and ``why`` (which
    may name other fields), for a caller to say in its own terms (the command line: its flags)."""

    def __init__(self, option: str, why: str):
        super().__init__(f"{option}: {why}")
        self.option, self.why = option, why


@dataclass(frozen=True)
class Plan:
    """A plan, as plan_scenario made it.

    scenario: as given, its waypoint count resolved (what plan.json holds and the mission is built
    from); document: plan.json's document; result: the optimiser's; reference: the exact optimum the plan
    was measured against, on the scenario with the allowance (None: no collision-free path exists)."""
    scenario: Scenario
    document: dict
    result: OptimizeResult
    reference: Optimum | None


def resolve_waypoints(scenario: Scenario, value=None, allowance: float = 0.0) -> Scenario:
    """The scenario with ``value`` interior waypoints (PlanOptions.waypoints; mstlbo.search.routes.with_waypoints),
    "auto" counted on the scenario with its safe ranges grown by ``allowance``. Raises PlanOptionError("waypoints")."""
    from ..search.routes import with_waypoints

    try:
        grown = with_allowance(scenario, allowance) if allowance and (value == "auto" or scenario.auto_waypoints) else None
    except (ScenarioError, ValueError):  # the allowance itself is refused where the plan is made, in one line
        grown = None
    try:
        return with_waypoints(scenario, value, grown)
    except ValueError as exc:
        raise PlanOptionError("waypoints", str(exc)) from None


def plan_scenario(scenario: Scenario, options: PlanOptions = PlanOptions()) -> Plan:
    """The one door into planning: the options checked, the waypoint count resolved, every safe range
    grown by the flight allowance, the optimiser run (restarts, some started from roadmap routes, then a
    polish), the plan measured against the exact optimum and judged feasible or not; on a map (150 circles or
    more, with restarts) the optimum first, searched in the flight's corridor, and the runs started from the
    best feasible path it knows. Raises PlanOptionError for an option it cannot plan with, ScenarioError for
    a scenario the allowance makes impossible.

    The optimiser, the verdict and the reference all use the scenario with its safe ranges grown by the
    allowance; plan.json keeps the scenario as given, and the allowance."""
    options.check()
    scenario = resolve_waypoints(scenario, options.waypoints, options.allowance)
    o = options
    planning = with_allowance(scenario, o.allowance)
    seeded = o.routes if o.routes is not None else o.restarts > 1
    if seeded and corridor.applies(planning):
        # A map: searched and planned in the corridor the flight needs, the runs started from the best
        # feasible path known (mstlbo.search.corridor, mstlbo.search.known); the verdict on the whole map.
        lane = corridor.corridor(planning)
        # Where the runs can start from the best known path, the map cut to the ellipse of its length; else the whole.
        follows = corridor.follows(lane, planning.n_waypoints)
        # plan.json's scenario (a town's 2.3 MB of indented JSON, 0.1-0.2 s) encoded by the first worker free beside the
        # exploring runs or the polishes, where they run side by side (corner to corner across a town one exploring run
        # outlasts the other by a second or more; its single polish runs alone), and taken only where it is done when
        # they are (a short flight's runs end about together).
        encoded = Alongside(lambda: scenario_json(scenario), wait=False)
        problem, result = optimise(corridor.with_waypoints(lane.planning if follows else planning, planning.n_waypoints),
                                   o.algorithm, o.seed, o.max_fes, o.collision, progress=o.progress, restarts=o.restarts,
                                   polish=o.polish, routes=o.routes, workers=o.workers, seeds=lambda p: corridor.seeds(lane, p),
                                   stall=MAP_STALL, random_runs=corridor.random_runs(lane, planning.n_waypoints),
                                   alongside=encoded)
        feas = check_path(planning, result.path)
        result = replace(result, feasible=feas.feasible, min_clearance=feas.min_clearance)
        opt = lane.optimum
    else:
        lane = encoded = None
        # The reference optimum (it does not depend on the plan) is computed by a worker beside the polish
        # runs, where they run side by side (the slower polish leaves a core waiting); else here, after.
        reference = Alongside(lambda: reference_optimum(planning))
        problem, result = optimise(planning, o.algorithm, o.seed, o.max_fes, o.collision, progress=o.progress,
                                   restarts=o.restarts, polish=o.polish, routes=o.routes, workers=o.workers,
                                   alongside=reference)
        try:
            opt = reference.value()
        except ValueError:
            opt = None  # no collision-free path exists at all; the plan will say feasible: false
    doc = plan_document(scenario, result, opt, o.collision, problem.weights)
    if encoded is not None and encoded.computed():  # (else it was not computed beside: write_plan encodes it)
        try:
            encoded_ahead(doc["scenario"], *encoded.value())
        except Exception:  # noqa: BLE001 - encoded where written, as before
            pass
    if lane is not None:
        doc["known_path"] = corridor.describe(lane, problem, result, MAP_STALL)
    doc["flight_allowance_m"] = o.allowance
    doc["restarts"] = o.restarts
    doc["polish"] = polish_share(o.restarts, o.max_fes, o.polish)
    doc["routes"] = (o.restarts > 1) if o.routes is None else bool(o.routes)
    return Plan(scenario, doc, result, opt)


def write_outputs(out_dir: str | Path, document: dict, scenario: Scenario, result: OptimizeResult | None = None,
                  reference=None, draw=None, figure_source: Path | None = None) -> list[Path]:
    """plan.json and plan.png in out_dir (write_plan_figure); returns the paths written. (The mission files,
    which need MAVLink's mission items, are the mission layer's: mission.cli.common.write_plan_files.)"""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_plan(out / "plan.json", document)
    return [out / "plan.json", write_plan_figure(out, document, scenario, reference, draw, figure_source)]


def write_plan_figure(out_dir: str | Path, document: dict, scenario: Scenario, reference=None, draw=None,
                      figure_source: Path | None = None) -> Path:
    """plan.png in out_dir. ``reference``: the plan's reference Optimum where the caller has it
    (Plan.reference), else computed here. ``draw``: what draws it (default figures.plan_figure, here
    and now). ``figure_source``: this very plan's plan.png, already drawn, copied instead (a campaign's
    flights fly one plan: each drew it again, most of a second of CPU a flight)."""
    import shutil

    out = Path(out_dir) / "plan.png"
    # A source that is the file itself (a run directory's own plan flown again) is drawn again, in place.
    if figure_source is not None and Path(figure_source).resolve() != out.resolve():
        shutil.copyfile(figure_source, out)
        return out
    if draw is None:
        from .figures import plan_figure as draw
    if reference is None:
        try:
            reference = reference_optimum(with_allowance(scenario, document.get("flight_allowance_m", 0.0)))
        except ValueError:
            reference = None
    draw(out, scenario, document, None if reference is None else reference.path)
    return out
