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
