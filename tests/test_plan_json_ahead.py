"""plan.json with its scenario encoded ahead (mstlbo.world.export.encoded_ahead, issue 33: a map's is encoded beside
the plan's polishes): the same bytes as the document encoded whole, and the part encoded where written once it has
changed since."""
import json

from mstlbo.world import export
from mstlbo.world.generate import street_grid_dict
from mstlbo.world.scenario import scenario_from_dict


def _document(scenario):
    return {"format": export.PLAN_FORMAT, "scenario": scenario.to_dict(), "algorithm": "mstlbo", "seed": 1,
            "cost": {"total": 12.5, "length": 12.5}, "waypoints": [{"lat": 47.4, "lon": 8.5, "alt": 5.0}],
            "path_enu": [[0.0, 0.0, 5.0], [1.5, -2.25, 6.0]], "history": [], "known_path": {"level": None}}


def test_the_scenario_encoded_ahead_gives_the_same_bytes(tmp_path):
    scenario = scenario_from_dict({**street_grid_dict(60, 4471), "name": 'a "town", with\nnewlines {}'}, "town-4471")
    assert scenario.polygons and scenario.obstacles
    doc = _document(scenario)
    whole = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    text, compact = export.scenario_json(scenario)
    export.encoded_ahead(doc["scenario"], text, compact)
    export.write_plan(tmp_path / "plan.json", doc)
    assert (tmp_path / "plan.json").read_text() == whole
    assert export.plan_json(doc) == whole and json.loads(whole) == doc
    # Changed since (deep inside): encoded where written, the change in it.
    doc["scenario"]["obstacles"][0]["radius"] = 9.75
    assert export.plan_json(doc) == json.dumps(doc, indent=2, allow_nan=False) + "\n" != whole


# In a fresh interpreter (forking from pytest's process, with its threads, is what restarts.side_by_side avoids).
NOT_WAITED = """
import json, time
from mstlbo.optimise import restarts

def nap(s, v):
    time.sleep(s)
    return v

out = {}
for name, slow in (("slow", 3.0), ("quick", 0.0)):
    beside = restarts.Alongside(lambda: nap(slow, "encoded"), wait=False)
    t = time.perf_counter()
    got = list(restarts._forked_map(restarts._call, [(nap, 0.02, 1), (nap, 0.15, 2), (beside.run,)], 2))
    out[name] = {"got": got, "s": time.perf_counter() - t}
print(json.dumps(out))
"""


def test_an_alongside_not_waited_for_is_taken_only_where_it_is_done():
    """The polishes' worker beside them (restarts.Alongside(wait=False), a map's plan.json scenario): the polishes'
    results are not held back for it; where it is done by then it comes too."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", NOT_WAITED], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["slow"]["got"] == [1, 2] and out["slow"]["s"] < 1.5
    assert out["quick"]["got"] == [1, 2, ["value", "encoded"]]
