"""Exporters: plan.json (the project's plan contract), and the atomic file writer every exporter uses.

Every file is written to a temporary name beside its target and renamed into place, so a failure
never leaves a half-written file.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .scenario import Scenario, ScenarioError, scenario_from_dict

PLAN_FORMAT = 1
_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write(path: str | Path, data: str | bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "wb" if isinstance(data, bytes) else "w"
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        with os.fdopen(fd, mode) as fh:
            fh.write(data)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; the result is an ordinary file
        os.replace(tmp, path)
    except BaseException as exc:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):  # named for the file asked for, not the temporary one the user never saw
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise


def json_safe(value):
    """JSON-safe: non-finite floats become None, tuples lists, paths strings (every file we write is strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def write_json(path: str | Path, document) -> None:
    """``document`` as indented strict JSON, written atomically."""
    atomic_write(path, json.dumps(json_safe(document), indent=2, allow_nan=False) + "\n")


def path_to_geodetic(scenario: Scenario, path_enu) -> list[dict]:
    """(M, 3) ENU path -> [{'lat', 'lon', 'alt'}] with alt in metres above the start's ground."""
    p = np.asarray(path_enu, float)
    lat, lon, alt = scenario.frame.to_geodetic(p[:, 0], p[:, 1], p[:, 2])
    return [{"lat": float(a), "lon": float(o), "alt": float(h)} for a, o, h in zip(lat, lon, alt)]


def plan_document(scenario: Scenario, result, optimum=None, collision: str = "segment", weights=None) -> dict:
    """The plan.json object for an optimiser result (see docs/planning.md, "Planning")."""
    path = np.asarray(result.path, float)
    opt_len = None if optimum is None else optimum.length
    gap = None if opt_len is None else 100.0 * (result.terms["length"] - opt_len) / opt_len
    # Where the optimum is a lower bound, the shortest feasible 3D path the reference found: the true
    # optimum lies between the two, so the plan's gap to it lies between gap_percent and this one.
    upper = None if optimum is None else getattr(optimum, "upper", None)
    gap_upper = None if upper is None else 100.0 * (result.terms["length"] - upper) / upper
    return {
        "format": PLAN_FORMAT,
        "scenario": scenario.to_dict(),
        "algorithm": result.algorithm,
        "seed": result.seed,
        "max_fes": result.max_fes,
        "fes_used": result.fes,
        "iterations": result.iterations,
        "wall_time_s": result.wall_time,
        "collision_model": collision,
        "weights": None if weights is None else {"length": weights.length, "collision": weights.collision, "altitude": weights.altitude},
        "cost": {"total": result.cost, **{k: float(v) for k, v in result.terms.items()}},
        "feasible": result.feasible,
        # null: no obstacle to clear (an open field), the least clearance of no obstacles being infinite.
        "min_clearance_m": result.min_clearance if math.isfinite(result.min_clearance) else None,
        "optimum": None if optimum is None else {"length": optimum.length, "exact": optimum.exact, "upper_bound": upper},
        "gap_percent": gap,
        "gap_upper_percent": gap_upper,
        "waypoints": path_to_geodetic(scenario, path),
        "path_enu": path.round(6).tolist(),
        "history": [[int(f), float(c)] for f, _, c in result.history],
        # The optimiser's least cost J cut through a safe range (overlapping ones: the paper's penalty is
        # less than the detour), so the plan is the least-cost collision-free path it evaluated
        # (mstlbo.optimise.budget.Evaluator); the history then goes below the plan's cost.
        "least_cost_collides": bool(getattr(result, "fallback", False)),
    }


def write_plan(path: str | Path, document: dict) -> None:
    atomic_write(path, plan_json(document))


def plan_json(document: dict) -> str:
    """``document`` as plan.json holds it: ``json.dumps(document, indent=2)`` and a newline. Where its ``scenario`` part
    was encoded ahead (encoded_ahead) and its compact JSON is still the one that text was made with, that text is
    spliced in at its indentation (the same bytes: the pure-Python indented encoder took 0.1-0.2 s for a town's 2.3 MB
    scenario, on the command's way to its files), else the part is encoded here."""
    part = document.get("scenario") if isinstance(document, dict) else None
    got = _AHEAD.get(id(part))
    if got is not None and got[0] is part and json.dumps(part, allow_nan=False) == got[2]:
        head = json.dumps({**document, "scenario": _MARK}, indent=2, allow_nan=False)
        mark = json.dumps(_MARK)
        if head.count(mark) == 1:  # (JSON strings hold no raw newline: every line of the part moves in by 2)
            return head.replace(mark, got[1].replace("\n", "\n  ")) + "\n"
    return json.dumps(document, indent=2, allow_nan=False) + "\n"


# Parts of plan documents encoded ahead: id -> (the part, its indented JSON at the top level, its compact JSON), the last
# few (mstlbo.planning.plan: a map's scenario, encoded by a process beside the plan's polishes).
_AHEAD: dict = {}
_AHEAD_KEEP = 2
_MARK = "\x00plan-and-fly: the scenario\x00"


def scenario_json(scenario: Scenario) -> tuple[str, str]:
    """plan.json's ``scenario`` part (Scenario.to_dict) as encoded_ahead takes it: its indented JSON, as json.dumps
    writes it at the top level, and its compact JSON (what plan_json compares)."""
    part = scenario.to_dict()
    return json.dumps(part, indent=2, allow_nan=False), json.dumps(part, allow_nan=False)


def encoded_ahead(part: dict, text: str, compact: str) -> None:
    """``part`` (a plan document's ``scenario``) was encoded ahead as ``text`` (indented) and ``compact``
    (scenario_json): plan_json splices the text in while the part's compact JSON is ``compact``."""
    _AHEAD[id(part)] = (part, text, compact)  # (the part kept: its id is not reused while it is here)
    while len(_AHEAD) > _AHEAD_KEEP:
        _AHEAD.pop(next(iter(_AHEAD)))


def load_plan(path: str | Path) -> tuple[dict, Scenario, np.ndarray]:
    """Read plan.json: (the document, its scenario, the (M, 3) ENU path from its waypoints).

    Raises ScenarioError naming the file and field for anything unusable.
    """
    source = str(path)
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError(source, "file", exc.strerror or str(exc)) from None
    except json.JSONDecodeError as exc:
        raise ScenarioError(source, "json", f"not valid JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(doc, dict):
        raise ScenarioError(source, "json", "the top level must be a JSON object")
    if "scenario" not in doc:
        raise ScenarioError(source, "scenario", "missing")
    try:
        scenario = scenario_from_dict(doc["scenario"], source)
    except ScenarioError as exc:
        raise ScenarioError(source, f"scenario.{exc.field}", exc.why) from None
    wps = doc.get("waypoints")
    if not isinstance(wps, list) or len(wps) < 2:
        raise ScenarioError(source, "waypoints", "must be a list of at least two {lat, lon, alt} points")
    pts = []
    for i, w in enumerate(wps):
        try:
            pts.append([float(w[k]) for k in ("lat", "lon", "alt")])
            if not all(math.isfinite(v) for v in pts[-1]):
                raise ValueError
        except (TypeError, KeyError, ValueError):
            raise ScenarioError(source, f"waypoints[{i}]", "must be an object with finite lat, lon and alt") from None
    pts = np.array(pts)
    e, n, u = scenario.frame.to_enu(pts[:, 0], pts[:, 1], pts[:, 2])
    return doc, scenario, np.column_stack([e, n, u])
