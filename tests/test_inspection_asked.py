"""Issue 31's two judgement defects found flying the unseen scenes (/tmp/fly31/RESULTS.md causes 4 and 6), each on a
small scene, fast, with the log's photos handed to the judgement directly (mission.analysis.inspection.read_log_photos
replaced): the faces asked of a structure taller than the band lets the camera photograph (the check on the asked
part, the whole beside it, the planner's planned coverage the same figure, an old plan.json judged the same way and
said), and a near pair's overlap measured on its own grid (the shared coverage grid is coarser than its footprints)."""
import math
import sys

import numpy as np
import pytest

from mission.analysis import inspection as judgement
from mission.analysis.inspection import LogPhoto, judge
from mstlbo.inspection.camera import PRESETS
from mstlbo.inspection.coverage import plan_coverage
from mstlbo.inspection.scan import layer_plan, scan_target, with_band_inset
from mstlbo.inspection.targets import inspection_for
from mstlbo.planning.plan import with_allowance
from mstlbo.world.scenario import scenario_from_dict
from scenario_factory import enu_dict, geo
from test_inspection import scene

ALLOWANCE = 0.5


def _photo_dict(ph, k=0) -> dict:
    return {"waypoint": k + 1, "enu": [float(v) for v in ph.position], "gimbal_pitch_deg": ph.pitch_deg,
            "gimbal_yaw_deg": ph.yaw_deg % 360.0, "target": ph.target, "face": ph.face, "layer": ph.layer,
            "distance_m": ph.distance_m, "expected_gsd_cm_px": ph.gsd_cm}


def _judged(monkeypatch, doc, sc, taken):
    """The judgement of ``doc`` with the log's photos ``taken`` [(ENU, yaw, pitch)], judged where they are (SITL's
    truth there too), their mount's angles measured."""
    photos = [LogPhoto(k, "CAM", float(k), k + 1, np.asarray(c, float), np.asarray(c, float), (0.0, 0.0, yaw), yaw, pitch,
                       0.0, "MNT YawE", "MNT Pitch", None) for k, (c, yaw, pitch) in enumerate(taken)]
    monkeypatch.setattr(judgement, "read_log_photos", lambda *a, **k: (photos, {"message": "CAM", "counts": {"CAM": len(photos)},
                                                                               "mount": "MNT"}))
    return judge(doc, sc, None, "flight.BIN").report


def test_a_mast_taller_than_the_band_is_judged_on_its_asked_faces_with_the_whole_beside(monkeypatch):
    """A 30 m mast, the band 2-20 m (held 2.5-19.5 m), a 6 m tree beside it: the camera photographs its side up to
    layer_plan's top (25.7 m) and no higher; that part is asked (the plan says so in one line and records it), the
    coverage check is on it, the whole mast's share is given beside it and the part above is listed as not asked. The
    planner's planned coverage of the asked part is the judgement's as-planned figure (one code path); a plan.json
    without the recorded heights is judged the same, and says so. On the old code the check judged the whole mast
    (about 85 %: it could never pass) and the planner's 'reachable' part was another definition."""
    sc = scene(obstacles=[(20.0, 0.0, 0.5, 30.0), (20.0, -7.0, 1.0, 6.0)], goal=(40, 0, 5), band=(2.0, 20.0))
    sc, insp = inspection_for(sc, {"targets": [{"obstacle": 0}], "camera": "gopro-hero4", "gsd_cm": 0.35})
    planning = with_allowance(sc, ALLOWANCE)
    held = with_band_inset(planning, ALLOWANCE)
    scan = scan_target(insp.targets[0], insp.spacing, planning, inset=ALLOWANCE)
    top = layer_plan(30.0, insp.spacing, held.z_min, held.z_max)[3]
    assert 20.0 < top < 29.0
    described = insp.to_dict()
    described["targets"][0]["faces_asked_m"] = [0.0, top]  # as mstlbo.inspection.tour records it
    doc = {"flight_allowance_m": ALLOWANCE,
           "inspection": {**described, "photos": [_photo_dict(p, k) for k, p in enumerate(scan.photos)]}}
    r = _judged(monkeypatch, doc, sc, [(p.position, p.yaw_deg, p.pitch_deg) for p in scan.photos])
    cov = r["coverage"]
    assert cov["overall_share"] >= 0.95 and next(c for c in r["checks"] if c["name"] == "inspection_coverage")["passed"]
    assert cov["asked"][0]["faces_asked_m"] == [0.0, top]
    line = [n for n in scan.notes if "faces asked" in n]
    assert len(line) == 1 and f"faces asked up to {top:.1f} m of 30.0 m (the band's top 20 m); raise the band's ceiling" in line[0]
    assert cov["whole"]["covered_share"] < 0.9 < cov["overall_share"]
    assert cov["whole"]["area_m2"] == pytest.approx(2 * math.pi * 0.5 * 30.0, rel=0.02)
    assert cov["area_m2"] == pytest.approx(2 * math.pi * 0.5 * top, abs=2 * math.pi * 0.5 * 0.5)  # the tree shrinks nothing
    (u,) = cov["unasked"]
    assert u["height_m"] == [[round(top, 2), 30.0]] and u["face"] == "side"
    assert all(b["height_m"][1] <= top + 0.5 for b in cov["unphotographed"])
    # the planner's planned coverage: the same asked samples, the same share
    from mstlbo.inspection.coverage import asked_share
    (face,) = plan_coverage(doc, sc, planning)
    assert asked_share([face]) == pytest.approx(cov["as_planned_share"], abs=1e-9)
    assert face.asked < face.samples and face.reachable <= face.asked
    # an old plan.json (no faces_asked_m): worked out the same way, and said
    del doc["inspection"]["targets"][0]["faces_asked_m"]
    old = _judged(monkeypatch, doc, sc, [(p.position, p.yaw_deg, p.pitch_deg) for p in scan.photos])
    assert old["coverage"]["overall_share"] == pytest.approx(cov["overall_share"], abs=1e-12)
    assert old["coverage"]["asked"][0]["faces_asked_m"][1] == pytest.approx(top, abs=1e-9)
    assert any("records no asked heights" in n for n in old["notes"])


def _near_pair(monkeypatch, along: float):
    """Two photos 2 m from a wall (footprints 2.7 x 2.0 m), planned 30 % of a footprint apart (70 % front overlap),
    the plan's standoff 10 m (the shared grid 0.5 m: five columns across such a footprint), the second taken
    ``along`` further along the wall: (the judgement, the planned spacing, the footprint's width, doc, scenario)."""
    cam = PRESETS["generic"]
    d = enu_dict(start=(0, 0, 5), goal=(40, -20, 5), obstacles=[], box=((-10, -30), (50, 20)), band=(1.0, 20.0), margin=1.0)
    d["polygons"] = [{"name": "wall", "outline": [geo(e, n) for e, n in [(5, 5), (35, 5), (35, 6), (5, 6)]], "height": 10.0}]
    sc = scenario_from_dict(d, "test")
    w10, h10 = cam.footprint(10.0)
    insp = {"camera": cam.to_dict(), "standoff_m": 10.0, "gsd_cm_px": cam.gsd_cm(10.0), "overlap_front_percent": 70.0,
            "overlap_side_percent": 60.0, "footprint_m": {"width": w10, "height": h10},
            "targets": [{"name": "wall", "kind": "prism", "height_m": 10.0, "roof": False,
                         "obstacle": {"kind": "polygon", "index": 0}, "footprint_enu": [[5, 5], [35, 5], [35, 6], [5, 6]],
                         "faces_asked_m": [0.0, 10.0]}]}
    near = 2.0
    w = cam.footprint(near)[0]
    s = 0.3 * w
    planned = [(14.25, 5.0 - near, 5.0), (14.25 + s, 5.0 - near, 5.0)]
    insp["photos"] = [{"waypoint": k + 1, "enu": list(c), "gimbal_pitch_deg": 0.0, "gimbal_yaw_deg": 0.0, "target": "wall",
                       "face": "face 0", "layer": 0, "distance_m": near, "expected_gsd_cm_px": cam.gsd_cm(near)}
                      for k, c in enumerate(planned)]
    doc = {"flight_allowance_m": ALLOWANCE, "inspection": insp}
    taken = [(planned[0], 0.0, 0.0), ((planned[1][0] + along, planned[1][1], planned[1][2]), 0.0, 0.0)]
    return _judged(monkeypatch, doc, sc, taken), s, w, doc, sc


def test_a_near_pair_s_overlap_is_measured_on_its_own_grid_not_the_coarse_shared_one(monkeypatch):
    """The second photo taken 0.06 m further along, as flown in SITL. The pair's overlap is 1 - s / w on its own
    grid: 70 % planned, 67.8 % flown, and the check passes; on the old shared grid it read 80 % planned and 60 %
    flown (one column of five) and failed against the 65 % it then needed (three-targets on V4.7.0-dev, photos 65/66)."""
    r, s, w, doc, sc = _near_pair(monkeypatch, 0.06)
    pair = r["overlap"]["front"]["least"]
    assert pair["planned"] == [0, 1]
    assert pair["as_planned"] == pytest.approx(0.7, abs=0.015)
    assert pair["share"] == pytest.approx(1 - (s + 0.06) / w, abs=0.015)
    assert next(c for c in r["checks"] if c["name"] == "inspection_front_overlap")["passed"]
    # the planner's measure of the planned pair is the judgement's as_planned: the same points, the same code
    from mstlbo.inspection.coverage import plan_overlaps
    (mine,) = plan_overlaps(doc, sc)
    assert mine["planned"] == [0, 1] and mine["overlap"] == pytest.approx(pair["as_planned"], abs=1e-12)


@pytest.mark.parametrize("along, passes", [(0.3, True), (0.8, False)])
def test_a_pair_may_lose_what_one_photo_off_by_the_flight_allowance_costs_it(monkeypatch, along, passes):
    """0.3 m further along (within the planner's 0.5 m allowance) costs this small-footprint pair 11 points, more than
    the 5 points a pair may lose where the allowance costs it less: it passes, needing 70 % less what one photo 0.5 m
    off costs (18.5 points: 51.5 %); 0.8 m (a position the 1 m check still passes) leaves 40 % and fails. On the code
    before, 0.3 m failed against 65 % (4.0.7 SITL, OSM scene: a pair beside a tree, 68.2 % planned, 62.2 % flown)."""
    r, s, w, _, _ = _near_pair(monkeypatch, along)
    pair = r["overlap"]["front"]["least"]
    assert pair["share"] == pytest.approx(1 - (s + along) / w, abs=0.015)
    assert pair["flight_allowance_loss"] == pytest.approx(0.5 / w, abs=0.015)
    assert pair["required"] == pytest.approx(0.7 - 0.5 / w, abs=0.02)
    assert next(c for c in r["checks"] if c["name"] == "inspection_front_overlap")["passed"] is passes
    assert next(c for c in r["checks"] if c["name"] == "inspection_position")["passed"]


def _wall_scan(monkeypatch, along: float):
    """A 30 m wall, two layers of four photos 5 m from it (generic camera: footprints 6.86 x 5.06 m), 30 % of a
    footprint apart along a layer (70 % front overlap) and 2 m between the layers (60 % side), flown along the first
    layer and back along the second, with a fill photo (scan._fill_unseen's kind: nearer, turned, of the same face
    and nearest layer) put into the flight between the first layer's second and third photos, 13 m along the wall
    from them; the third photo taken ``along`` further along. (judgement, doc, scenario, planned spacing, width)."""
    cam = PRESETS["generic"]
    d = enu_dict(start=(0, 0, 5), goal=(40, -20, 5), obstacles=[], box=((-10, -30), (50, 20)), band=(1.0, 20.0), margin=1.0)
    d["polygons"] = [{"name": "wall", "outline": [geo(e, n) for e, n in [(5, 5), (35, 5), (35, 6), (5, 6)]], "height": 10.0}]
    sc = scenario_from_dict(d, "test")
    d0 = 5.0
    w, h = cam.footprint(d0)
    s = 0.3 * w
    insp = {"camera": cam.to_dict(), "standoff_m": d0, "gsd_cm_px": cam.gsd_cm(d0), "overlap_front_percent": 70.0,
            "overlap_side_percent": 60.0, "footprint_m": {"width": w, "height": h},
            "targets": [{"name": "wall", "kind": "prism", "height_m": 10.0, "roof": False,
                         "obstacle": {"kind": "polygon", "index": 0}, "footprint_enu": [[5, 5], [35, 5], [35, 6], [5, 6]],
                         "faces_asked_m": [0.0, 10.0]}]}
    layer0 = [((9.0 + k * s, 5.0 - d0, 3.0), 0.0, 0.0, 0, d0) for k in range(4)]
    layer1 = [((9.0 + k * s, 5.0 - d0, 5.0), 0.0, 0.0, 1, d0) for k in range(4)][::-1]
    fill = ((27.0, 5.0 - 3.0, 4.0), 30.0, 0.0, 0, 3.0)
    flight = [*layer0[:2], fill, *layer0[2:], *layer1]
    insp["photos"] = [{"waypoint": k + 1, "enu": list(c), "gimbal_pitch_deg": pitch, "gimbal_yaw_deg": yaw, "target": "wall",
                       "face": "face 0", "layer": layer, "distance_m": dist, "expected_gsd_cm_px": cam.gsd_cm(dist)}
                      for k, (c, yaw, pitch, layer, dist) in enumerate(flight)]
    doc = {"flight_allowance_m": ALLOWANCE, "inspection": insp}
    taken = [((c[0] + (along if k == 3 else 0.0), c[1], c[2]), yaw, pitch) for k, (c, yaw, pitch, _, _) in enumerate(flight)]
    return _judged(monkeypatch, doc, sc, taken), doc, sc, s, w


@pytest.mark.parametrize("along, passes", [(0.0, True), (0.9, False)])
def test_a_photo_put_into_a_layer_out_of_order_leaves_the_layer_s_own_pairs_judged(monkeypatch, along, passes):
    """The neighbours come from where the photos' frames fall on the face (surface.neighbour_pairs), not from the
    planned order: the layer's second and third photos (1 and 3, the fill photo 2 flown between them) are a front
    pair, each photo's side pair is the one above it, and the fill photo, whose frame neighbours none of them, is in
    no pair. Their third photo taken 0.9 m further along (within the 1 m position check) leaves 1 - (s + 0.9) / w =
    57 % against the 62.7 % they need: the front check fails naming photos 1 and 3. On the code before, consecutive
    planned photos were the pairs: 1/2 and 2/3 (planned 0 %, needing nothing) were judged, 1/3 never, and it passed
    (three targets on V4.7.0-dev: the fill's pair 5.7 % against 0.5 %). The planner's measure (coverage.plan_overlaps)
    takes the same pairs, and the pairs are the same whatever order the photos are planned in."""
    from mstlbo.inspection.camera import camera_from
    from mstlbo.inspection.coverage import plan_overlaps
    from mstlbo.inspection.surface import neighbour_pairs

    r, doc, sc, s, w = _wall_scan(monkeypatch, along)
    front = r["overlap"]["front"]["list"]
    assert sorted(tuple(p["planned"]) for p in front) == sorted([(0, 1), (1, 3), (3, 4), (8, 7), (7, 6), (6, 5)])
    side = sorted(tuple(p["planned"]) for p in r["overlap"]["side"]["list"])
    assert side == [(0, 8), (1, 7), (3, 6), (4, 5)]
    assert all(2 not in p["planned"] for p in front + r["overlap"]["side"]["list"])
    pair = next(p for p in front if p["planned"] == [1, 3])
    assert pair["as_planned"] == pytest.approx(0.7, abs=0.015)
    assert pair["share"] == pytest.approx(1 - (s + along) / w, abs=0.015)
    c = next(c for c in r["checks"] if c["name"] == "inspection_front_overlap")
    assert c["passed"] is passes
    if not passes:
        assert "photos 1 and 3" in c["what"]
        assert next(c for c in r["checks"] if c["name"] == "inspection_position")["passed"]
    # the planner's measure: the same pairs and the same planned overlap
    mine = {(p["kind"], *p["planned"]): p["overlap"] for p in plan_overlaps(doc, sc)}
    judged = {(kind, *p["planned"]): p["as_planned"] for kind in ("front", "side") for p in r["overlap"][kind]["list"]}
    assert mine.keys() == judged.keys() and all(mine[k] == pytest.approx(judged[k], abs=1e-12) for k in mine)
    # whatever order the mission takes them in
    photos = doc["inspection"]["photos"]
    cam = camera_from(doc["inspection"]["camera"], "plan.json", "camera")
    order = list(np.random.default_rng(31).permutation(len(photos)))
    shuffled = neighbour_pairs([photos[k] for k in order], doc["inspection"]["targets"], cam, 20.0)
    assert sorted((kind, int(order[i]), int(order[k])) for kind, i, k in shuffled) == \
        sorted(neighbour_pairs(photos, doc["inspection"]["targets"], cam, 20.0))


def test_a_tall_thin_face_s_along_labels_in_inspection_png_stay_apart(monkeypatch):
    """inspection.png draws each face unrolled; a mast's side drawn to scale (the forest mast's 53.2 m, 4.5 m round,
    flown on V4.7.0-dev: its inspection.png) was a panel 15 px wide whose along-axis tick labels ran into one
    another ('0.20.5'), and so did a narrow wall's (the three-target tank's 1.4 x 9.9 m faces: '0.00.51.0'). A face is
    drawn at most MAX_FACE_RATIO times as high as wide, its along axis stretched and its label saying so, and a
    narrow one gets its ends as its only along ticks: every face's tick labels drawn apart from the next."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from mission.analysis.inspectionreport import MAX_FACE_RATIO, inspection_judged_figure
    from test_inspection import polygon

    chimney = polygon("chimney", [(30.0, -0.7), (31.4, -0.7), (31.4, 0.7), (30.0, 0.7)], 9.9)
    sc = scene([chimney], obstacles=[(20.0, 0.0, 0.721, 53.2)], goal=(45, 0, 5), box=((-10, -25), (50, 25)),
               band=(2.0, 40.0))
    sc, insp = inspection_for(sc, {"targets": [{"obstacle": 0}, {"polygon": "chimney"}], "camera": "gopro-hero4",
                                   "gsd_cm": 0.5})
    planning = with_allowance(sc, ALLOWANCE)
    scans = [scan_target(t, insp.spacing, planning, inset=ALLOWANCE) for t in insp.targets]
    shots = [p for scan in scans for p in scan.photos]
    doc = {"flight_allowance_m": ALLOWANCE, "inspection": {**insp.to_dict(),
                                                          "photos": [_photo_dict(p, k) for k, p in enumerate(shots)]}}
    photos = [LogPhoto(k, "CAM", float(k), k + 1, np.asarray(p.position, float), np.asarray(p.position, float),
                       (0.0, 0.0, p.yaw_deg), p.yaw_deg, p.pitch_deg, 0.0, "MNT YawE", "MNT Pitch", None)
              for k, p in enumerate(shots)]
    monkeypatch.setattr(judgement, "read_log_photos", lambda *a, **k: (photos, {"message": "CAM", "counts": {"CAM": len(photos)},
                                                                               "mount": "MNT"}))
    canvas = FigureCanvasAgg(inspection_judged_figure(judge(doc, sc, None, "flight.BIN")))
    canvas.draw()
    renderer, fig = canvas.get_renderer(), canvas.figure
    panels = [a for a in fig.axes if a.get_ylabel() == "up (m)"]
    assert len(panels) == 5  # the mast's side and the chimney's four walls
    for ax in panels:
        labels = [t for t in ax.get_xticklabels() if t.get_visible() and t.get_text()
                  and ax.get_xlim()[0] - 1e-9 <= t.get_position()[0] <= ax.get_xlim()[1] + 1e-9]
        boxes = sorted((t.get_window_extent(renderer) for t in labels), key=lambda b: b.x0)
        assert len(boxes) >= 2, ax.get_title()
        # a space's width at least (2 px at 100 dpi, 7 pt) between one label and the next
        assert all(a.x1 + 2 <= b.x0 for a, b in zip(boxes, boxes[1:])), (ax.get_title(), [(t.get_text(), b.x0, b.x1)
                                                                                          for t, b in zip(labels, boxes)])
        box = ax.get_window_extent(renderer)
        assert box.height <= MAX_FACE_RATIO * box.width * 1.01, ax.get_title()
    (mast,) = [a for a in panels if " side: " in a.get_title()]
    assert "drawn x" in mast.get_xlabel() and "wide" in mast.get_xlabel()

if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))
