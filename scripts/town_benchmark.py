"""Whole towns as a new user plans them (issue 33), side by side with the built-in scenario in one run.

For each size it generates a street-grid town the project has never seen (mstlbo.world.generate.street_grid_dict,
seeds from --seed on: 55 m blocks, 16 m streets, L-shaped buildings, parks, kerbside trees that may be flown
over), writes it as an OpenStreetMap extract (trees as natural=tree nodes with diameter_crown and height,
buildings as closed ways with building=yes and height), and for two flights, a short one between two
crossings near the middle (--short-blocks apart) and the long one from corner to corner (sizes up to
--long-up-to), runs what a new user runs, each a fresh process: ``plan-and-fly scenario import town.osm
--start --goal`` and then ``plan-and-fly --plan-only --scenario`` on what it wrote. The built-in scenario's
``--plan-only`` runs in the same rounds (--repeats of them, every case once a round, in turn), so its median
and each case's are measured side by side; the ratios are of medians.

Per case it prints and writes (OUT/towns.md, OUT/towns.json): the obstacles, the import's and the plan's
wall time (medians, min-max), the ratio to the built-in's, the plan's length, its gap to the best feasible
path the tool reports (plan.json's optimum.upper_bound, the same as known_path.length where that is shorter)
and to the lower bound, the waypoints, the evaluations, the obstacles searched and planned among (the
corridor, mstlbo.search.corridor), and, up to --peer-up-to obstacles, an independent exact 2D optimum among the
obstacles that cannot be flown over (extremitypathfinder, in its own environment: --peer-python; see
scripts/scale_benchmark.py) beside ours of the same geometry. Not a timed test: the machine's load is
printed with every round. Run:

    python scripts/town_benchmark.py --compare-random-runs 400 [--compare-seed 3340] [--compare-towns 6]
    python scripts/town_benchmark.py --compare-second-polish 400 [--compare-seed 3360] [--compare-towns 6]
    python scripts/town_benchmark.py [--sizes 1000 10000 50000] [--seed 3301] [--repeats 3] [--long-up-to 10000]
        [--short-blocks 4 3] [--peer-python /tmp/ext-venv/bin/python] [--peer-up-to 10000] [--peer-timeout 600]
        [--peer-most 800] [--out DIR]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from mstlbo.world.generate import street_grid_dict  # noqa: E402

CLI = [sys.executable, "-m", "mission.cli"]


def load() -> str:
    a, b, c = os.getloadavg()
    return f"load average {a:.1f}, {b:.1f}, {c:.1f}"


def osm_text(town: dict) -> str:
    """The town as OSM XML: its trees as nodes, its buildings as closed ways (what an extract holds)."""
    out = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="plan-and-fly town_benchmark">']
    ways, nid = [], 0
    for o in town["obstacles"]:
        nid += 1
        tags = [("natural", "tree"), ("diameter_crown", f"{2 * o['radius']:g}")] + (
            [("height", f"{o['height']:g}")] if "height" in o else [])
        out.append(f'  <node id="{nid}" version="1" lat="{o["lat"]!r}" lon="{o["lon"]!r}">'
                   + "".join(f"<tag k={quoteattr(k)} v={quoteattr(v)}/>" for k, v in tags) + "</node>")
    for q in town.get("polygons", []):
        refs = []
        for v in q["outline"]:
            nid += 1
            out.append(f'  <node id="{nid}" version="1" lat="{v["lat"]!r}" lon="{v["lon"]!r}"/>')
            refs.append(nid)
        ways.append((refs + refs[:1], q.get("height")))
    for k, (refs, h) in enumerate(ways, start=1):
        tags = [("building", "yes")] + ([("height", f"{h:g}")] if h is not None else [])
        out.append(f'  <way id="{k}" version="1">' + "".join(f'<nd ref="{r}"/>' for r in refs)
                   + "".join(f"<tag k={quoteattr(a)} v={quoteattr(b)}/>" for a, b in tags) + "</way>")
    out.append("</osm>")
    return "\n".join(out) + "\n"


def target(size: int, flight: str) -> float | None:
    """Issue 33's limit on a case's plan time in built-in `--plan-only` times (wall): corner to corner 5x for about
    1,000 obstacles and 10x for 10,000; a short flight among 10,000 5x; none for the others."""
    if flight == "long":
        return 5.0 if size <= 1000 else 10.0 if size <= 10000 else None
    return 5.0 if size == 10000 else None


def timed(cmd) -> tuple[float, float, subprocess.CompletedProcess]:
    """(wall s, CPU s of the child, the finished process)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), r


def cases(sizes, seed: int, long_up_to: int, short_blocks, out: Path) -> list[dict]:
    """Each size's town as OSM XML, and its flights: name, the OSM file, start and goal."""
    found = []
    for k, n in enumerate(sizes):
        town_seed = seed + k
        whole = street_grid_dict(n, town_seed)
        nx, ny = (int(v) for v in whole["description"].split(": ")[1].split(" blocks")[0].split(" x "))
        flights = []
        i0, j0 = max(0, nx // 2 - short_blocks[0] // 2), max(0, ny // 2 - short_blocks[1] // 2)
        flights.append(("short", (i0, j0), (min(nx, i0 + short_blocks[0]), min(ny, j0 + short_blocks[1]))))
        if n <= long_up_to:
            flights.append(("long", (0, 0), (nx, ny)))
        for what, a, b in flights:
            d = street_grid_dict(n, town_seed, start_corner=a, goal_corner=b)
            name = f"town{n}-{town_seed}-{what}"
            osm = out / f"{name}.osm"
            osm.write_text(osm_text(d))
            found.append({"name": name, "size": n, "seed": town_seed, "flight": what, "osm": osm, "blocks": (nx, ny),
                          "start": (d["start"]["lat"], d["start"]["lon"]), "goal": (d["goal"]["lat"], d["goal"]["lon"]),
                          "osm_mb": osm.stat().st_size / 1e6})
    return found


def peer(python: str, scenario_file: Path, timeout: float, most: int) -> dict | None:
    """extremitypathfinder's 2D optimum among the blocking obstacles of the planning scenario (safe ranges grown by
    the default flight allowance), and ours of the same geometry on the whole map (no corridor). The peer is given
    the map cut to the ellipse that a path 1 % longer than ours fits in (mstlbo.search.corridor.cut: exact for any path
    that short; its graph is quadratic in the vertices, and a whole town's did not finish in minutes), where that
    leaves at most ``most`` obstacles (258 took it 75 s)."""
    import math

    from scale_benchmark import blocking_only, peer_optimum

    from mstlbo.search.corridor import cut
    from mstlbo.planning.plan import DEFAULT_FLIGHT_ALLOWANCE, with_allowance
    from mstlbo.world.scenario import load_scenario

    sc = with_allowance(load_scenario(scenario_file), DEFAULT_FLIGHT_ALLOWANCE)
    t = time.perf_counter()
    ours = blocking_only(sc)
    ours_s = time.perf_counter() - t
    if not math.isfinite(ours):
        return {"ours_m": ours, "ours_s": ours_s}
    part = cut(sc, 1.01 * ours + 1.0)
    theirs = peer_optimum(python, part, timeout) if part.n_obstacles <= most else None
    return {"ours_m": ours, "ours_s": ours_s, "peer_obstacles": part.n_obstacles,
            **({} if theirs is None else {"peer_m": theirs["length"], "peer_s": theirs["total_s"]})}


# What --compare-* sets apart: (its title, the two plans' names, each plan's options to optimise()).
COMPARISONS = {
    "random-runs": ("runs from random paths on a map's corridor", ("with runs from random paths", "without"),
                    ({"random_runs": True}, {"random_runs": False})),
    "second-polish": ("the second-best run polished too, on a map's corridor", ("with the second polish", "without"),
                      ({"random_runs": False, "polish_top": 2}, {"random_runs": False})),
}


def compare_plans(size: int, first_seed: int, towns: int, what: str = "random-runs") -> None:
    """The corridor's default plan two ways (COMPARISONS[what]: with and without runs from random paths,
    mstlbo.search.corridor.random_runs; or with and without the second-best run's polish, mstlbo.planning.plan._polish_top),
    on ``towns`` unseen towns of ``size`` obstacles, a corner-to-corner flight and a short one each: the plan's length,
    the evaluations and the seconds (in this process, two workers)."""
    from mstlbo.search import corridor
    from mstlbo.planning import plan as planning
    from mstlbo.planning.plan import optimise, resolve_waypoints, with_allowance
    from mstlbo.world.scenario import scenario_from_dict

    title, names, variants = COMPARISONS[what]
    print(f"{title}, {towns} towns of {size} obstacles from seed {first_seed} ({load()})")
    same = 0
    for seed in range(first_seed, first_seed + towns):
        d0 = street_grid_dict(size, seed)
        nx, ny = (int(v) for v in d0["description"].split(": ")[1].split(" blocks")[0].split(" x "))
        for a, b in (((0, 0), (nx, ny)), ((1, 1), (min(nx, 5), min(ny, 4)))):
            sc = scenario_from_dict({**street_grid_dict(size, seed, start_corner=a, goal_corner=b), "waypoints": "auto"}, "t")
            sc = resolve_waypoints(sc, None, planning.DEFAULT_FLIGHT_ALLOWANCE)
            grown = with_allowance(sc, planning.DEFAULT_FLIGHT_ALLOWANCE)
            lane = corridor.corridor(grown)
            out = []
            for options in variants:
                t = time.perf_counter()
                _, r = optimise(corridor.with_waypoints(lane.planning, grown.n_waypoints), seed=1, restarts=planning.DEFAULT_RESTARTS,
                                workers=2, seeds=lambda p: corridor.seeds(lane, p), stall=planning.MAP_STALL, **options)
                out.append((float(r.terms["length"]), r.fes, time.perf_counter() - t, r.path))
            same += out[0][0] == out[1][0] and bool(np.array_equal(out[0][3], out[1][3]))
            print(f"  seed {seed} {a}->{b}: best known {lane.known.length:.3f} m; {names[0]} "
                  f"{out[0][0]:.3f} m, {out[0][1]} evaluations, {out[0][2]:.2f} s; {names[1]} {out[1][0]:.3f} m, {out[1][1]}, "
                  f"{out[1][2]:.2f} s", flush=True)
    print(f"  the same plan (length and path) {names[0]} and {names[1]}: {same} of {2 * towns}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 50000])
    p.add_argument("--seed", type=int, default=3301, help="the first town's generator seed (the next size's is one more)")
    p.add_argument("--repeats", type=int, default=3, help="rounds: every case (and the built-in) once a round")
    p.add_argument("--long-up-to", type=int, default=10000, help="corner-to-corner flights on towns up to this size")
    p.add_argument("--short-blocks", type=int, nargs=2, default=[4, 3], metavar=("EAST", "NORTH"),
                   help="the short flight's blocks east and north, from a crossing near the middle")
    p.add_argument("--peer-python", help="a Python with extremitypathfinder (and shapely)")
    p.add_argument("--peer-up-to", type=int, default=10000)
    p.add_argument("--peer-timeout", type=float, default=600.0, help="seconds the peer may take per case")
    p.add_argument("--peer-most", type=int, default=800, help="the most obstacles the peer is given (more: not tried)")
    p.add_argument("--out", type=Path, default=Path("runs/towns"))
    p.add_argument("--compare-random-runs", type=int, metavar="SIZE",
                   help="instead: the corridor's plan with and without runs from random paths on towns of SIZE obstacles")
    p.add_argument("--compare-second-polish", type=int, metavar="SIZE",
                   help="instead: the corridor's plan with and without the second-best run's polish on towns of SIZE obstacles")
    p.add_argument("--compare-seed", type=int, default=3340)
    p.add_argument("--compare-towns", type=int, default=6)
    args = p.parse_args()
    if args.compare_random_runs:
        compare_plans(args.compare_random_runs, args.compare_seed, args.compare_towns)
        return 0
    if args.compare_second_polish:
        compare_plans(args.compare_second_polish, args.compare_seed, args.compare_towns, "second-polish")
        return 0
    if args.repeats < 1 or any(n < 1 for n in args.sizes):
        p.error("--repeats and --sizes must be positive")
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), platform.processor())
    head = (f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores ({cpu}), {platform.system()} "
            f"{platform.release()}, Python {platform.python_version()}; {load()}")
    print(head, flush=True)
    todo = cases(args.sizes, args.seed, args.long_up_to, args.short_blocks, out)
    for c in todo:
        print(f"  {c['name']}: {c['blocks'][0]} x {c['blocks'][1]} blocks, {c['osm']} ({c['osm_mb']:.1f} MB)", flush=True)
    times = {"builtin": []}
    imports = {c["name"]: [] for c in todo}
    for c in todo:
        times[c["name"]] = []
    docs, summaries = {}, {}
    for rnd in range(args.repeats):
        print(f"round {rnd + 1} of {args.repeats} ({load()})", flush=True)
        wall, cpu_s, r = timed([*CLI, "--plan-only", "--no-progress", "--out", str(out / "builtin")])
        if r.returncode != 0:
            raise SystemExit(f"the built-in scenario's --plan-only failed: {r.stderr.strip().splitlines()[-1:]}")
        times["builtin"].append((wall, cpu_s))
        print(f"  builtin: {wall:.2f} s wall, {cpu_s:.2f} s CPU", flush=True)
        for c in todo:
            scen = out / f"{c['name']}.json"
            cmd = [*CLI, "scenario", "import", str(c["osm"]), "--start", f"{c['start'][0]!r},{c['start'][1]!r}",
                   "--goal", f"{c['goal'][0]!r},{c['goal'][1]!r}", "--out", str(scen), "--force"]
            wall_i, cpu_i, r = timed(cmd)
            if r.returncode != 0:
                raise SystemExit(f"{c['name']}: scenario import failed: {r.stderr.strip()}")
            imports[c["name"]].append((wall_i, cpu_i))
            wall, cpu_s, r = timed([*CLI, "--plan-only", "--no-progress", "--scenario", str(scen), "--out", str(out / c["name"])])
            if r.returncode not in (0, 1):
                raise SystemExit(f"{c['name']}: --plan-only failed: {r.stderr.strip()}")
            times[c["name"]].append((wall, cpu_s))
            docs[c["name"]] = json.loads((out / c["name"] / "plan.json").read_text())
            summaries[c["name"]] = [line for line in r.stdout.splitlines() if not line.startswith("wrote ")]
            print(f"  {c['name']}: import {wall_i:.2f} s, plan {wall:.2f} s wall, {cpu_s:.2f} s CPU", flush=True)
    base = statistics.median(w for w, _ in times["builtin"])
    base_cpu = statistics.median(u for _, u in times["builtin"])
    tail = load()
    rows = []
    for c in todo:
        doc = docs[c["name"]]
        walls = [w for w, _ in times[c["name"]]]
        opt = doc["optimum"] or {}
        kp = doc.get("known_path") or {}
        row = {"case": c["name"], "size": c["size"], "flight": c["flight"], "seed": c["seed"], "osm_mb": round(c["osm_mb"], 2),
               "obstacles": kp.get("map_obstacles"), "searched": kp.get("searched_obstacles"), "planned": kp.get("planned_obstacles"),
               "import_s": statistics.median(w for w, _ in imports[c["name"]]), "plan_s": statistics.median(walls),
               "plan_min_s": min(walls), "plan_max_s": max(walls), "plan_cpu_s": statistics.median(u for _, u in times[c["name"]]),
               "cpu_ratio": statistics.median(u for _, u in times[c["name"]]) / base_cpu,
               "ratio": statistics.median(walls) / base, "length": doc["cost"]["length"], "feasible": doc["feasible"],
               "best_known": opt.get("upper_bound"), "lower_bound": opt.get("length"), "exact": opt.get("exact"),
               "gap_known_percent": doc.get("gap_upper_percent"), "gap_lower_percent": doc.get("gap_percent"),
               "waypoints": doc["scenario"]["waypoints"], "evaluations": doc["fes_used"], "summary": summaries[c["name"]]}
        if args.peer_python and c["size"] <= args.peer_up_to:
            row.update(peer(args.peer_python, out / f"{c['name']}.json", args.peer_timeout, args.peer_most) or {})
        rows.append(row)
    lines = [f"{head}", "", f"built-in scenario `--plan-only`: median {base:.2f} s wall (runs "
             + ", ".join(f"{w:.2f}" for w, _ in times["builtin"]) + ")", "",
             "| town (seed) | flight | obstacles | OSM (MB) | import (s) | plan (s), median (min-max) | x built-in | plan (m) | "
             "best feasible known (m) | gap to it | lower bound (m) | gap to it | waypoints | evaluations | searched / planned among |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['size']} ({r['seed']}) | {r['flight']} | {r['obstacles']} | {r['osm_mb']:.1f} | {r['import_s']:.2f} | "
                     f"{r['plan_s']:.2f} ({r['plan_min_s']:.2f}-{r['plan_max_s']:.2f}) | {r['ratio']:.1f}x | {r['length']:.2f} | "
                     f"{r['best_known']:.2f} | {r['gap_known_percent']:+.3f}% | {r['lower_bound']:.2f} | {r['gap_lower_percent']:+.3f}% | "
                     f"{r['waypoints']} | {r['evaluations']} | {r['searched']} / {r['planned']} |")
    # Side by side in these rounds: the wall and CPU ratios of medians, against issue 33's targets where it sets one.
    lines += ["", f"CPU time (the command and its children), medians: built-in {base_cpu:.2f} s (runs "
              + ", ".join(f"{u:.2f}" for _, u in times["builtin"]) + f"); load at the start: {head.rsplit('; ', 1)[-1]}, "
              f"at the end: {tail}", ""]
    gaps = [r["gap_known_percent"] for r in rows if r["gap_known_percent"] is not None]
    if gaps:
        lines.append(f"- every plan within 0.1 % of the best feasible path known: largest gap {max(gaps):+.3f}% "
                     f"({'met' if max(gaps) <= 0.1 else 'NOT met'})")
    for r in rows:
        limit = target(r["size"], r["flight"])
        verdict = "" if limit is None else f"; target at most {limit:g}x: {'met' if r['ratio'] <= limit else 'NOT met'}"
        lines.append(f"- {r['size']} {r['flight']}: {r['ratio']:.1f}x the built-in wall ({r['plan_s']:.2f} s), "
                     f"{r['cpu_ratio']:.1f}x its CPU ({r['plan_cpu_s']:.2f} s){verdict}")
    peers = [r for r in rows if "ours_m" in r]
    if peers:
        lines += ["", "| town | flight | 2D optimum among the blocking obstacles: ours (m, s, whole map) | extremitypathfinder "
                  "(m, s; obstacles given) |", "|---|---|---|---|"]
        for r in peers:
            theirs = (f"{r['peer_m']:.2f}, {r['peer_s']:.1f}; {r['peer_obstacles']}" if "peer_m" in r
                      else f"not tried: {r['peer_obstacles']} obstacles" if r.get("peer_obstacles", 0) > args.peer_most
                      else f"no answer within {args.peer_timeout:g} s; {r.get('peer_obstacles')}")
            lines.append(f"| {r['size']} ({r['seed']}) | {r['flight']} | {r['ours_m']:.2f}, {r['ours_s']:.2f} | {theirs} |")
    text = "\n".join(lines) + "\n"
    (out / "towns.md").write_text(text)
    (out / "towns.json").write_text(json.dumps({"head": head, "builtin": times["builtin"], "rows": rows, "times": times,
                                                "imports": imports}, indent=1, default=str) + "\n")
    print(text)
    for r in rows:
        for line in r["summary"]:
            print(f"{r['case']}: {line}")
    print(f"wrote {out / 'towns.md'}, {out / 'towns.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
