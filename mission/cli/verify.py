"""``plan-and-fly verify``: fly the same plan N times, each under its own seeded disturbance, J at once.

    plan-and-fly verify [--plan FILE | --scenario FILE] --runs N [--jobs J] [--seed S] [--speedup X]
                        [--wind M/S] [--wind-dir DEG] [--turbulence M/S] [--gps none|rtk|standard]
                        [--vehicle quad|solo] [--out DIR] [any planning or flight option]

The plan is made once (or loaded) into OUT/plan/ and passes the safety gate before anything flies.
Each flight is an ordinary single flight, ``plan-and-fly --sitl --plan OUT/plan/plan.json --out
OUT/run-III --instance I --disturbance-seed SEED_i ...``, in its own process: MAVSDK and SITL are
isolated per flight, and a flight that crashes takes nothing else with it. Run i gets disturbance
seed ``derive_seed(S, "run", i)`` (sitl.disturbance); slot j of J flies SITL instance base+j (TCP
5760+10*(base+j)). A SITL that will not start or a flight that fails is recorded as such (its own
run.json says why) and the campaign goes on.

A sweep, ``verify --wind 0,3,6,9`` (or a list for --wind-dir, --turbulence or --gps; one option at a
time, mission.cli.sweep), flies one such campaign per value into OUT/wind-0/, OUT/wind-3/, ..., all
with the one plan in OUT/plan/ and the same seeds, and draws P(entered a safe range) against the
value at OUT/ (mission.analysis.sweep).

Ctrl-C: every Ctrl-C is passed on, once, to every flight in progress, which does what a single
flight does (first: LOITER if airborne; second: SMART_RTL, else LAND); no new flight starts; the
finished runs are kept and the campaign files are written for what was done. Flights run in their
own sessions, so a terminal's Ctrl-C reaches them only through this relay (never twice), and they
get SIGINT too if this process dies (PR_SET_PDEATHSIG). campaign.json is rewritten after every
finished run.

This is a small local pool (the flights are processes, watched from the main thread). The generic
batch layer of issue 9 (mstlbo/study/batch.py: serial, process pool, Ray) came to main after this was
written; it was not used because a flight needs a fixed slot (its SITL instance) per worker, the
Ctrl-C relay to every flight in the air, and a process per flight (MAVSDK's native library), which its
pool of reused workers does not give.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse

import numpy as np

from mstlbo.world.scenario import ScenarioError
from sitl.disturbance import derive_seed

from ..analysis.campaign import (NOT_FAILURES, REFUSED, run_entry, status_text, summarize, telemetry_summary, telemetry_text,
                                 write_campaign)
from ..items import build_mission
from .common import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, UsageError, plan_from_args, run_dir_for, say, write_plan_files
from .rundir import tool_version
from .sweep import split_sweep

POLL_S = 0.2
MAX_JOBS = 16
# A campaign's default speed-up (a single flight's is 5): the fastest at which this project's 2-core machine flew
# 20 disturbed flights two at once with telemetry at the asked rate in vehicle time and the figures of a
# --speedup 5 campaign within their intervals (docs/verification.md, "Speed"). Every campaign checks it again
# from its own flights (campaign.json 'telemetry') and says so where it was not faithful.
CAMPAIGN_SPEEDUP = 40.0
MAX_RAY_JOBS = 1000  # flights at once on a Ray cluster
KILL_AFTER_S = 120.0  # after a run's timeout and SIGINT, SIGTERM if it still has not exited
LOOPBACK = {"127.0.0.1", "localhost", "::1"}


def verify_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="plan-and-fly verify", description="Fly one plan N times under seeded disturbances "
                                f"(SITL, J at once) and judge the campaign; --speedup defaults to {CAMPAIGN_SPEEDUP:g} here. Every other option is plan-and-fly's own "
                                "(planning, --speedup, --wind, --gps, --vehicle, ...). A disturbance option (--wind, "
                                "--wind-dir, --turbulence, --gps) given a comma-separated list, --wind 0,3,6,9, is a "
                                "sweep: one campaign per value "
                                "(OUT/wind-0/, ...) with the same seeds, and the curve of P(entered a safe range) against "
                                "the value in OUT/campaign.png and campaign.json.")
    p.add_argument("--runs", type=int, required=True, metavar="N", help="flights to fly")
    p.add_argument("--jobs", type=int, default=1, metavar="J", help="flights at once, one SITL instance each (default: 1)")
    p.add_argument("--connect", action="append", metavar="URL",
                   help="fly simulators already running on this machine at these URLs (one per job, 127.0.0.1 only; "
                        "needs --yes) instead of starting SITL")
    p.add_argument("--ray", metavar="local|ADDRESS", help="fly each run as a Ray task, with its own SITL on whichever node "
                   "runs it ('local': a Ray instance on this machine; HOST:PORT or auto: a running cluster); --jobs flights "
                   f"at once (up to {MAX_RAY_JOBS}); the run directories come back here")
    p.add_argument("--run-timeout", type=float, default=900.0, metavar="S",
                   help="wall seconds one flight may take before it is interrupted (default: 900)")
    return p


@dataclass
class Slot:
    index: int
    target: str  # SITL instance number or connection URL
    proc: subprocess.Popen | None = None
    run: int | None = None
    started: float = 0.0
    interrupted_at: float | None = None


@dataclass
class Campaign:
    out: Path
    plan_path: Path
    args: object
    vargs: object
    argv: list
    runs: list = field(default_factory=list)
    jobs: int = 1
    interrupts: int = 0
    t0: float = field(default_factory=time.monotonic)
    setting: dict | None = None  # in a sweep: the option and the value this campaign flies


def verify_command(argv: list[str], main_parser) -> int:
    """``main_parser()`` is plan-and-fly's own parser (mission.cli.main), which checks every other option."""
    sweep = split_sweep(argv)  # a disturbance option given a list: one campaign per value
    vargs, rest = verify_parser().parse_known_args(sweep.rest if sweep else argv)
    rest, auto = _pop_auto(rest)
    rest = with_campaign_speedup(rest)
    for flag in ("--sitl", "--udp", "--plan-only"):
        if flag in rest:
            raise UsageError(f"verify: {flag} is not an option of verify (it always flies SITL, or --connect simulators)")
    if not 1 <= vargs.runs <= 10000:
        raise UsageError(f"--runs: {vargs.runs} is out of range (1-10000)")
    mode = ["--connect", vargs.connect[0]] if vargs.connect else ["--sitl"]
    settings = [[*rest, sweep.option, sweep.text(v)] for v in sweep.values] if sweep else [rest]
    all_args = [main_parser().parse_args([*mode, *r]) for r in settings]
    args = all_args[0]
    for a, a_argv in zip(all_args, [sweep.argv(v) for v in sweep.values] if sweep else [argv]):
        a.argv = ["verify", *a_argv]
    if args.plan and args.scenario:
        raise UsageError("--plan and --scenario together: a plan.json carries its own scenario, which would be flown")
    targets = _targets(vargs, args)
    if sweep:
        _check_sweep(sweep, vargs, args)
    from .flight import _check_args

    for a in all_args:  # speeds, the SITL binary, the disturbance options (every swept value): before any planning
        _check_args(a)
    camp = Campaign(run_dir_for(args, "verify"), Path(), args, vargs, argv)
    if sweep:
        if auto:
            raise UsageError(f"--flight-allowance auto with a sweep of {sweep.option}: one search at a time")
        return _fly_sweep(camp, sweep, all_args, targets)
    if auto:
        if args.plan:
            raise UsageError("--flight-allowance auto plans again each round: give --scenario (or nothing), not --plan")
        return _auto_allowance(camp, targets)
    camp.plan_path = _plan(camp)
    return _fly_all(camp, targets)


def _check_sweep(sweep, vargs, args) -> None:
    """A sweep whose values would all fly the same is refused: the curve would show a difference that is not there."""
    if vargs.connect:
        raise UsageError(f"{sweep.option}: a sweep is for --sitl (verify sets each value in the simulator it starts; "
                         "--connect vehicles fly as they are)")
    if sweep.dest == "wind_dir" and args.wind == 0:
        raise UsageError(f"{sweep.option}: with --wind 0 the wind direction changes nothing; give --wind")


def with_campaign_speedup(rest: list[str]) -> list[str]:
    """The flights' options with --speedup CAMPAIGN_SPEEDUP where the user gave none."""
    if any(a == "--speedup" or a.startswith("--speedup=") for a in rest):
        return rest
    return [*rest, "--speedup", repr(CAMPAIGN_SPEEDUP)]


def _pop_auto(rest: list[str]) -> tuple[list[str], bool]:
    """Take ``--flight-allowance auto`` out of the options (plan-and-fly's own parser wants a number)."""
    out, auto, i = [], False, 0
    while i < len(rest):
        if rest[i] == "--flight-allowance" and i + 1 < len(rest) and rest[i + 1] == "auto":
            auto, i = True, i + 2
            continue
        if rest[i] == "--flight-allowance=auto":
            auto, i = True, i + 1
            continue
        out.append(rest[i])
        i += 1
    return out, auto


def _targets(vargs, args) -> list[str]:
    if vargs.connect:
        for url in vargs.connect:
            host = urlparse(url).hostname
            if host not in LOOPBACK:
                raise UsageError(f"--connect {url}: verify flies only simulators on this machine (127.0.0.1)")
        if not args.yes:
            raise UsageError("verify --connect arms and flies each vehicle without asking: give --yes (simulators only)")
        return list(vargs.connect)[: max(1, vargs.jobs)] if vargs.jobs < len(vargs.connect) else list(vargs.connect)
    if vargs.ray:  # each task takes a free SITL instance on its own node
        if not 1 <= vargs.jobs <= MAX_RAY_JOBS:
            raise UsageError(f"--jobs: {vargs.jobs} is out of range (1-{MAX_RAY_JOBS}) with --ray")
        return ["ray"] * vargs.jobs
    if not 1 <= vargs.jobs <= MAX_JOBS:
        raise UsageError(f"--jobs: {vargs.jobs} is out of range (1-{MAX_JOBS})")
    from sitl.process import BASE_PORT, _port_in_use

    instances = [args.instance + j for j in range(vargs.jobs)]
    busy = [i for i in instances if _port_in_use(BASE_PORT + 10 * i)]
    if busy:  # every run on that slot would fail: say so once, before planning
        raise UsageError(f"--instance: TCP port {BASE_PORT + 10 * busy[0]} (SITL instance {busy[0]}) is already in use, "
                         f"probably by another SITL; pick --instance so that instances {instances[0]}-{instances[-1]} are free")
    return [str(i) for i in instances]


def _plan(camp: Campaign) -> Path:
    """Plan once (or copy --plan) into OUT/plan/, and refuse an infeasible plan before anything flies."""
    from mstlbo.world.export import load_plan
    from mstlbo.planning.plan import write_plan_figure

    from ..vehicle.safety import SafetyError, check_plan
    from .common import plan_figure_of

    args = camp.args
    plan_dir = camp.out / "plan"
    if args.plan:
        doc, scenario, path_enu = load_plan(args.plan)
        plan_dir.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(args.plan, plan_dir / "plan.json")
        # The flights copy the campaign's plan.png rather than each drawing it (plan_figure_of).
        write_plan_figure(plan_dir, doc, scenario, figure_source=plan_figure_of(args.plan))
    else:
        planned = plan_from_args(args)
        scenario, doc, result, reference = planned.scenario, planned.document, planned.result, planned.reference
        path_enu = result.path
        write_plan_files(plan_dir, doc, scenario, build_mission(doc["waypoints"], args.speed, args.end), result, reference)
    try:
        check_plan(scenario, path_enu)
    except SafetyError as exc:
        raise UsageError(f"the plan is refused, nothing flies: {exc}") from None
    return plan_dir / "plan.json"


# ---------------------------------------------------------------- --flight-allowance auto

AUTO_MAX_ROUNDS = 5
AUTO_MAX_ALLOWANCE_M = 5.0
AUTO_STEP_M = 0.1  # the allowance grows at least this much a round (and is rounded up to it)


def clearance_loss(entry: dict) -> float | None:
    """How much closer than planned the (true) flight came to any obstacle: max over obstacles of planned
    minus flown clearance, from the run's report.json; None if the run was not analysed."""
    if not entry.get("analysed"):
        return None
    rep = json.loads((Path(entry["run_dir"]) / "report.json").read_text(encoding="utf-8"))
    losses = [o["planned_clearance_m"] - o["flown_clearance_m"] for o in rep["obstacles"]
              if o["planned_clearance_m"] is not None and o["flown_clearance_m"] is not None]
    return max(losses, default=None)


def next_allowance(current: float, losses: list[float]) -> float:
    """The 95th percentile of the runs' clearance loss, rounded up to AUTO_STEP_M, plus one step (a
    flight that loses exactly the allowance touches the safe range), and at least one step more than now. Why p95: a plan whose tightest obstacle keeps this much clearance beyond its safe range
    keeps 19 of 20 flights like these out of it; the max would chase one outlier gust or GPS excursion
    (and with 20 runs the p95 is already near the max)."""
    need = float(np.percentile(losses, 95)) if losses else current + AUTO_STEP_M
    step = AUTO_STEP_M
    return max(current + step, math.ceil(need / step - 1e-9) * step + step)


def _auto_allowance(camp: Campaign, targets: list[str]) -> int:
    """Plan, fly a campaign, grow the allowance from the measured truth deviation, until no run enters
    a safe range or AUTO_MAX_ROUNDS / AUTO_MAX_ALLOWANCE_M is reached. Every round in OUT/round-K."""
    from mstlbo.world.export import atomic_write

    allowance = float(camp.args.flight_allowance)
    rounds, code = [], EXIT_FAILED
    for k in range(AUTO_MAX_ROUNDS):
        camp.args.flight_allowance = allowance
        sub = Campaign(camp.out / f"round-{k}", Path(), camp.args, camp.vargs, camp.argv)
        say(f"auto allowance, round {k}: planning with a flight allowance of {allowance:.2f} m")
        try:
            sub.plan_path = _plan(sub)
        except (UsageError, ScenarioError) as exc:  # e.g. the allowance grew a safe range over the start
            rounds.append({"round": k, "allowance_m": allowance, "error": str(exc)})
            say(f"auto allowance, round {k}: {exc}; stopping")
            break
        code = _fly_all(sub, targets)
        doc = json.loads((sub.out / "campaign.json").read_text(encoding="utf-8"))
        losses = [v for v in (clearance_loss(e) for e in doc["runs"]) if v is not None]
        s = doc["summary"]
        rounds.append({"round": k, "allowance_m": allowance, "campaign": str(sub.out / "campaign.json"),
                       "runs": s["runs"], "analysed": s["analysed"], "entered": s["entered"], "entered_ci95": s["entered_ci95"],
                       "clearance_loss_p95_m": float(np.percentile(losses, 95)) if losses else None,
                       "clearance_loss_max_m": max(losses, default=None)})
        say(f"auto allowance, round {k}: allowance {allowance:.2f} m: {s['entered']}/{s['analysed']} runs entered a safe "
            f"range; clearance loss p95 {_fmt(rounds[-1]['clearance_loss_p95_m'])} m")
        if sub.interrupts or (s["entered"] == 0 and s["analysed"] == s["runs"]):
            break
        allowance = next_allowance(allowance, losses)
        if allowance > AUTO_MAX_ALLOWANCE_M:
            say(f"auto allowance: the next allowance, {allowance:.2f} m, is above the cap of {AUTO_MAX_ALLOWANCE_M:g} m; "
                "stopping")
            break
    last = rounds[-1] if rounds else {}
    chosen = last.get("allowance_m") if last.get("entered") == 0 else None
    result = {"statistic": "95th percentile over runs of the largest (planned - flown true) clearance to any obstacle",
              "max_rounds": AUTO_MAX_ROUNDS, "max_allowance_m": AUTO_MAX_ALLOWANCE_M, "rounds": rounds,
              "chosen_allowance_m": chosen}
    atomic_write(camp.out / "auto-allowance.json", json.dumps(result, indent=2) + "\n")
    say(f"auto allowance: {'chose ' + format(chosen, '.2f') + ' m' if chosen is not None else 'no allowance kept every run out'}"
        f" after {len(rounds)} round(s); {camp.out / 'auto-allowance.json'}")
    return code if chosen is None or code == EXIT_INTERRUPTED else EXIT_OK


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.2f}"


# ---------------------------------------------------------------- sweeps

DISTURBANCE_KEY = {"wind": "wind_speed", "wind_dir": "wind_dir", "turbulence": "turbulence", "gps": "gps"}


def _fly_sweep(camp: Campaign, sweep, settings_args: list, targets: list[str]) -> int:
    """One ordinary campaign per value, in OUT/<option>-<value>/, each flying OUT/plan/plan.json (the
    disturbance does not change the plan) with the same runs and so the same disturbance seeds; the
    curve of P(entered a safe range) against the value at OUT/. A Ctrl-C stops the sweep after the
    campaign in flight (which handles it as any campaign does); the values flown are kept and drawn."""
    from ..analysis.sweep import setting_entry, write_sweep

    camp.plan_path = _plan(camp)
    camp.jobs = len(targets)
    flown, codes = [], []
    stop: list = []
    previous = signal.signal(signal.SIGINT, lambda *_: stop.append(1))  # between campaigns; each puts its own relay
    try:
        for k, (value, args) in enumerate(zip(sweep.values, settings_args)):
            if stop or camp.interrupts:
                break
            sub = Campaign(camp.out / sweep.dirname(value), camp.plan_path, args, camp.vargs, sweep.argv(value),
                           setting={"option": sweep.option, "value": value, "sweep": str(camp.out / "campaign.json")})
            say(f"sweep {sweep.option} {sweep.text(value)} ({k + 1} of {len(sweep.values)}): {sub.out}")
            codes.append(_fly_all(sub, targets))
            camp.interrupts += sub.interrupts
            doc = json.loads((sub.out / "campaign.json").read_text(encoding="utf-8"))
            flown.append(setting_entry(value, sub.out, doc))
            write_sweep(camp.out, _sweep_document(camp, sweep, flown), figure=False)
    finally:
        signal.signal(signal.SIGINT, previous)
    camp.interrupts += len(stop)
    doc = _sweep_document(camp, sweep, flown)
    write_sweep(camp.out, doc)
    say(doc["sweep"]["summary"])
    say(f"wrote {camp.out / 'campaign.json'}, campaign.md, campaign.png (the curve); each value's campaign in "
        f"{camp.out / (sweep.option.lstrip('-') + '-*')}")
    if camp.interrupts:
        return EXIT_INTERRUPTED
    return EXIT_OK if all(c == EXIT_OK for c in codes) else EXIT_FAILED


def _sweep_document(camp: Campaign, sweep, flown: list[dict]) -> dict:
    from ..analysis.sweep import setting_entry, summary_line, threshold

    a = camp.args
    settings = flown + [setting_entry(v, camp.out / sweep.dirname(v), None) for v in sweep.values[len(flown):]]
    disturbance = {"wind_speed": a.wind, "wind_dir": a.wind_dir, "turbulence": a.turbulence, "gps": a.gps}
    disturbance[DISTURBANCE_KEY[sweep.dest]] = list(sweep.values)
    sw = {"option": sweep.option, "unit": sweep.unit, "numeric": sweep.numeric,
          "order": "ascending" if sweep.numeric else "as given", "values": list(sweep.values), "settings": settings,
          "threshold": threshold(settings)}
    sw["summary"] = summary_line(sw)
    return {"format": 1, "kind": "sweep", "tool": "plan-and-fly", "tool_version": tool_version(),
            "command_line": "plan-and-fly " + " ".join(["verify", *camp.argv]),
            "plan": str(camp.plan_path), "out": str(camp.out), "seed": a.seed,
            "seed_rule": "at every value, run i flies disturbance seed sitl.disturbance.derive_seed(seed, 'run', i): "
                         "the values differ in the swept option only",
            "runs_per_value": camp.vargs.runs, "jobs": camp.jobs,
            "targets": camp.vargs.connect or "sitl", "speedup": a.speedup, "vehicle": a.vehicle,
            "disturbance": disturbance, "interrupted": bool(camp.interrupts), "wall_s": round(time.monotonic() - camp.t0, 3),
            "sweep": sw}


# ---------------------------------------------------------------- one flight as a process

def flight_argv(camp: Campaign, i: int, seed: int, target: str) -> list[str]:
    a = camp.args
    argv = ["--plan", str(camp.plan_path), "--out", str(run_dir(camp, i)), "--no-progress", "--no-viewer",
            *(["--speed", repr(a.speed)] if a.speed is not None else []), "--end", a.end, "--max-home-distance", repr(a.max_home_distance),
            "--seed", str(a.seed), "--disturbance-seed", str(seed), "--connect-timeout", repr(a.connect_timeout)]
    if camp.vargs.connect:  # simulators: the campaign judges each from its telemetry, its log stays where it is
        return ["--connect", target, "--yes", "--no-log-download", *argv]
    argv += ["--sitl", "--instance", target, "--speedup", repr(a.speedup), "--sitl-binary", str(a.found_sitl_binary),
             "--vehicle", a.vehicle, "--wind", repr(a.wind), "--turbulence", repr(a.turbulence), "--gps", a.gps]
    if a.wind_dir is not None:
        argv += ["--wind-dir", repr(a.wind_dir)]
    return argv


def run_dir(camp: Campaign, i: int) -> Path:
    return camp.out / f"run-{i:03d}"


def run_seed(campaign_seed: int, i: int) -> int:
    return derive_seed(campaign_seed, "run", i)


def _child_preexec():
    """In the flight process, before exec: SIGINT when this campaign process dies (it makes its vehicle safe)."""
    libc = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None
    parent = os.getpid()

    def preexec():
        if libc is not None:
            libc.prctl(1, int(signal.SIGINT), 0, 0, 0)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:
            os._exit(1)
    return preexec


def _start(camp: Campaign, slot: Slot, i: int) -> None:
    seed = run_seed(camp.args.seed, i)
    d = run_dir(camp, i)
    d.mkdir(parents=True, exist_ok=True)
    if camp.vargs.ray:  # the task's node picks the SITL instance (and finds the binary where this path is not there)
        from .ray_flights import RayFlight

        hint = None if camp.vargs.connect else str(camp.args.found_sitl_binary)
        slot.proc = RayFlight(flight_argv(camp, i, seed, "0" if slot.target == "ray" else slot.target), camp.plan_path, d, hint)
    else:
        with open(d / "console.log", "wb") as out:
            slot.proc = subprocess.Popen([sys.executable, "-m", "mission.cli", *flight_argv(camp, i, seed, slot.target)],
                                         stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                         start_new_session=True, preexec_fn=_child_preexec())
    slot.run, slot.started, slot.interrupted_at = i, time.monotonic(), None
    camp.runs.append({"index": i, "seed": seed, "status": "running"})


def _collect(camp: Campaign, slot: Slot) -> dict:
    i, code = slot.run, slot.proc.returncode
    d = run_dir(camp, i)
    status, error = "failed", f"the flight process exited with {code} without a run.json (see {d / 'console.log'})"
    try:
        info = json.loads((d / "run.json").read_text(encoding="utf-8"))
        status, error = info.get("status", "failed"), info.get("error")
    except (OSError, ValueError):
        pass
    if code == EXIT_INTERRUPTED:
        status = "interrupted"
    entry = run_entry(d, i, run_seed(camp.args.seed, i), status, code, error, round(time.monotonic() - slot.started, 3))
    camp.runs[next(k for k, r in enumerate(camp.runs) if r["index"] == i)] = entry
    slot.proc, slot.run = None, None
    return entry


# ---------------------------------------------------------------- the pool

def _fly_all(camp: Campaign, targets: list[str]) -> int:
    from tqdm import tqdm

    if camp.vargs.ray:
        from .ray_flights import init

        init(camp.vargs.ray)
    slots = [Slot(j, t) for j, t in enumerate(targets)]
    camp.jobs = len(slots)
    todo = deque(range(camp.vargs.runs))
    previous = signal.signal(signal.SIGINT, lambda *_: _interrupt(camp, slots))
    bar = tqdm(total=camp.vargs.runs, desc="campaign", unit="run", file=sys.stderr, disable=camp.args.no_progress)
    failures = refused = entered = 0
    try:
        while (todo and not camp.interrupts) or any(s.proc for s in slots):
            for s in slots:
                if s.proc is None and todo and not camp.interrupts:
                    _start(camp, s, todo.popleft())
            time.sleep(POLL_S)
            for s in slots:
                if s.proc is None:
                    continue
                if s.proc.poll() is not None:
                    e = _collect(camp, s)
                    failures += e["status"] not in NOT_FAILURES
                    refused += e["status"] == REFUSED
                    entered += bool(e["entered_safe_range"])
                    bar.update(1)
                    bar.set_postfix(failed=failures, refused=refused, entered=entered)
                    if e["status"] in ("failed", REFUSED):  # said as it happens, not only in campaign.md
                        tqdm.write(f"run {e['index']:03d}: {status_text(e['status'])}: {e['error']}", file=sys.stderr)
                    _write_json(camp)
                else:
                    _watch_timeout(camp, s)
    finally:
        signal.signal(signal.SIGINT, previous)
        bar.close()
    for i in todo:
        camp.runs.append({**run_entry(run_dir(camp, i), i, run_seed(camp.args.seed, i), "not started", None), "run_dir": None})
    doc = _document(camp)
    write_campaign(camp.out, doc)
    _print_summary(camp, doc)
    if camp.interrupts:
        return EXIT_INTERRUPTED
    s = doc["summary"]
    return EXIT_OK if s["passed"] == s["runs"] else EXIT_FAILED


def _interrupt(camp: Campaign, slots: list[Slot]) -> None:
    camp.interrupts += 1
    what = "making every airborne vehicle safe (LOITER)" if camp.interrupts == 1 else "SMART_RTL (else LAND) for every vehicle"
    print(f"\ninterrupted: no new flights; {what}; Ctrl-C again for SMART_RTL", file=sys.stderr, flush=True)
    for s in slots:
        if s.proc is not None and s.proc.poll() is None:
            try:
                s.proc.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass


def _watch_timeout(camp: Campaign, s: Slot) -> None:
    now = time.monotonic()
    if s.interrupted_at is None and now - s.started > camp.vargs.run_timeout:
        s.interrupted_at = now
        s.proc.send_signal(signal.SIGINT)  # as a Ctrl-C: the flight makes its vehicle safe and writes its records
    elif s.interrupted_at is not None and now - s.interrupted_at > KILL_AFTER_S:
        s.proc.terminate()


def _document(camp: Campaign) -> dict:
    a = camp.args
    done = [r for r in camp.runs if "analysed" in r]
    return {
        "format": 1, "tool": "plan-and-fly", "tool_version": tool_version(),
        "command_line": "plan-and-fly " + " ".join(["verify", *camp.argv]),
        "plan": str(camp.plan_path), "out": str(camp.out), "seed": a.seed,
        "seed_rule": "run i flies disturbance seed sitl.disturbance.derive_seed(seed, 'run', i)",
        "jobs": camp.jobs, "targets": camp.vargs.connect or "sitl",
        "speedup": a.speedup, "vehicle": a.vehicle,
        "disturbance": {"wind_speed": a.wind, "wind_dir": a.wind_dir, "turbulence": a.turbulence, "gps": a.gps},
        "interrupted": bool(camp.interrupts), "wall_s": round(time.monotonic() - camp.t0, 3),
        "runs": sorted(done, key=lambda r: r["index"]),
        "summary": summarize(done, camp.vargs.runs),
        "telemetry": telemetry_summary(done, a.speedup),
        **({"sweep_setting": camp.setting} if camp.setting else {}),
    }


def _write_json(camp: Campaign) -> None:
    from mstlbo.world.export import write_json

    write_json(camp.out / "campaign.json", _document(camp))


def _print_summary(camp: Campaign, doc: dict) -> None:
    s = doc["summary"]
    ci = s["entered_ci95"]
    ct = s["distributions"]["cross_track_p95"]
    say(f"campaign: {s['completed']}/{s['runs']} completed, {s['failed']} failed, {s['refused']} {status_text(REFUSED)}, "
        f"{s['interrupted']} interrupted; "
        f"entered a safe range {s['entered']}/{s['analysed']}"
        + ("" if ci is None else f" (95% CI {ci[0]:.2f}-{ci[1]:.2f})")
        + ("" if ct is None else f"; cross-track p95 median {ct['median']:.2f} m, max over runs "
                                 f"{s['distributions']['cross_track_max']['max']:.2f} m")
        + f" ({', '.join(s['measured_on']) or 'nothing measured'}); {doc['wall_s']:.0f} s wall")
    say(telemetry_text(doc.get("telemetry")))
    say(f"wrote {camp.out / 'campaign.json'}, campaign.md, campaign.png, campaign.rrd")
