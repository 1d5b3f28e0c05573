"""An inspection in the rerun viewer (issue 31 item 5): the photos' frustums and the coverage painted on the structure,
during the flight with ``--live`` and in recording.rrd after it (mission/analysis/inspectionview.py).

Live, against the real parts: the CLI flying a planned scan with the loopback test vehicle (tests/fakevehicle.py,
which sends CAMERA_FEEDBACK at each DO_DIGICAM_CONTROL as ArduPilot does, its clock 10x the wall) and rerun's own
``rerun --port P --save FILE`` as the viewer (tests/rerun_sink.py), its file's size noted while the vehicle is armed
and what it held then read after the flight. After the flight, from a run directory with a synthetic DataFlash log
(tests/test_inspection_judgement.py's hall and its photos' CAM records).
"""
from __future__ import annotations

import contextlib
import json
import tempfile
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from fakevehicle import FakeVehicle
from mission.analysis.inspectionview import COVERED, UNSEEN, Painter, classes_of
from mission.cli import main
from mission_plans import HOME
from rerun_sink import RRD_FILE_HEADER, rerun_sink, url, whole_messages
from scenario_factory import enu_dict, geo
from sitl_support import free_port
from test_inspection_judgement import flown_run, hall  # noqa: F401  (hall: the fixture; its photos' CAM records)

TIME_SCALE = 10.0
BOX = [(20.0, -2.0), (24.0, -2.0), (24.0, 2.0), (20.0, 2.0)]  # a 4 x 4 x 5 m hut, a tree beside the way to it


@pytest.fixture(scope="module")
def hut(tmp_path_factory):
    """The hut's scan planned (generic camera, 0.2 cm/px, 70/60 %: 8 photos on two layers): (scenario, plan.json)."""
    from mstlbo.inspection.targets import inspection_for
    from mstlbo.inspection.tour import plan_inspection
    from mstlbo.planning.plan import PlanOptions
    from mstlbo.world.scenario import scenario_from_dict

    d = enu_dict(start=(0, 0, 5), goal=(45, 0, 5), obstacles=[(12, 6, 1)], box=((-10, -30), (50, 30)), band=(1.0, 20.0),
                 margin=1.0)
    d["polygons"] = [{"name": "hut", "outline": [geo(e, n) for e, n in BOX], "height": 5.0}]
    sc, insp = inspection_for(scenario_from_dict(d, "test"), {"targets": [{"polygon": "hut"}], "camera": "generic",
                                                              "gsd_cm": 0.2, "overlap": {"front": 70, "side": 60}})
    doc = plan_inspection(sc, insp, PlanOptions(max_fes=3000, restarts=2, workers=1, seed=7)).document
    assert doc["feasible"] and len(doc["inspection"]["photos"]) >= 6
    path = tmp_path_factory.mktemp("hut") / "plan.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    return sc, path


def fly(vehicle, plan, out, *extra):
    code = main(["--connect", vehicle.url, "--plan", str(plan), "--out", str(out), "--no-progress", "--yes", *extra])
    return code, json.loads((out / "run.json").read_text())


@contextlib.contextmanager
def armed_sizes(vehicle, sink_file):
    """The sink file's size every 0.1 s while the vehicle is armed (a stat only: nothing decoded during the flight)."""
    sizes, stop = [], threading.Event()

    def poll():
        while not stop.is_set():
            if vehicle.armed and sink_file.exists():
                sizes.append(sink_file.stat().st_size)
            time.sleep(0.1)

    t = threading.Thread(target=poll, daemon=True)
    t.start()
    try:
        yield sizes
    finally:
        stop.set()
        t.join(10)


def chunks(path: Path, upto: int | None = None) -> list:
    """The rerun chunks of what ``path`` held when it was ``upto`` bytes long (cut at its last whole message)."""
    from rerun.chunk import RrdReader

    data = path.read_bytes()[:upto]
    data = data[:whole_messages(data)]
    if len(data) <= RRD_FILE_HEADER:
        return []
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer": the sink was still writing
        copy = Path(tmp) / "so-far.rrd"
        copy.write_bytes(data)
        try:
            return list(RrdReader(copy).stream())
        except ValueError:
            return []


def photos_drawn(chs, cleared: dict | None = None) -> dict[int, np.ndarray]:
    """Photo N -> its frustum's camera position (the first point of its first line), from the temporal chunks;
    ``cleared``: filled with photo N -> the flight_time its frustum was cleared at."""
    out = {}
    for ch in chs:
        if not ch.entity_path.startswith("/world/inspection/photos/") or ch.is_static:
            continue
        k, b = int(ch.entity_path.rsplit("/", 1)[1]), ch.to_record_batch()
        for i in range(b.num_rows):
            if "LineStrips3D:strips" in b.schema.names and b.column("LineStrips3D:strips")[i].is_valid:
                out[k] = np.asarray(b.column("LineStrips3D:strips")[i].as_py()[0][0], float)
            elif cleared is not None:
                cleared[k] = b.column("flight_time").cast("int64").to_numpy()[i] / 1e9
    return out


def coverage_rows(chs) -> list[tuple[float, np.ndarray]]:
    """(flight_time s, class per sample point) of every coverage row, in time order."""
    rows = []
    for ch in chs:
        if ch.entity_path == "/world/inspection/coverage" and not ch.is_static:
            b = ch.to_record_batch()
            t = b.column("flight_time").cast("int64").to_numpy() / 1e9
            ids = b.column("Points3D:class_ids")
            rows += [(float(t[i]), np.asarray(ids[i].as_py(), int)) for i in range(b.num_rows)]
    return sorted(rows, key=lambda r: r[0])


def test_the_photos_and_the_painted_coverage_reach_the_viewer_while_the_vehicle_flies(tmp_path, hut):
    sc, plan = hut
    doc = json.loads(plan.read_text())
    planned = doc["inspection"]["photos"]
    with FakeVehicle(home=HOME, time_scale=TIME_SCALE) as v:
        code, base = fly(v, plan, tmp_path / "base", "--no-viewer")
    assert code == 0 and v.photos == len(planned), (base.get("error"), v.photos)
    sink_file, port = tmp_path / "sink.rrd", free_port()
    with rerun_sink(port, sink_file), FakeVehicle(home=HOME, time_scale=TIME_SCALE) as v, armed_sizes(v, sink_file) as sizes:
        code, run = fly(v, plan, tmp_path / "run", "--live", url(port))
    assert code == 0 and v.photos == len(planned), (run.get("error"), v.photos)
    live = run["live"]
    # Every photo drawn and painted. (Positions, not photos, may be dropped as the stream opens on a loaded machine:
    # rerun's import took 3 s there, more than this 10x vehicle's traffic the queue holds; a photo is never dropped.)
    assert live["error"] is None and live["photos"] == len(planned) and live["coverage_left"] == 0, live
    # The flight is not delayed by the photos' work: its loop takes no longer than the same flight without a viewer
    # (loosely, as tests/test_live.py: 1.5x + 1 s), and follows it to its end.
    assert run["flight"]["wall_s"] <= 1.5 * base["flight"]["wall_s"] + 1.0, (run["flight"]["wall_s"], base["flight"]["wall_s"])
    assert run["flight"]["done"] and run["status"] == "ok"

    # While the vehicle was still armed the viewer held all the photos but perhaps the last, each frustum at its
    # planned photo's position (this vehicle flies to it exactly), and the coverage painted at several times, growing.
    assert sizes, "the vehicle was never seen armed"
    held = chunks(sink_file, sizes[-1])
    drawn = photos_drawn(held)
    assert len(drawn) >= len(planned) - 1, (len(drawn), len(planned))
    for k, c in drawn.items():
        assert np.linalg.norm(c - np.asarray(planned[k]["enu"], float)) < 0.05, (k, c, planned[k]["enu"])
    rows = coverage_rows(held)
    assert rows[0][0] == 0.0 and np.all(rows[0][1] == UNSEEN)  # the surface, unseen, before the first photo
    covered = [int(np.count_nonzero(c == COVERED)) for _, c in rows]
    assert len({n for n in covered if n > 0}) >= 3 and covered == sorted(covered), covered
    # A photo's painting is drawn at its time: the coverage's times are the photos' (flight_time of the last position).
    assert all(t > 0 for t, _ in rows[1:])

    # At the end the painted coverage is the plan's own photos' (mstlbo.inspection.surface, as the judgement paints it).
    final = coverage_rows(chunks(sink_file))[-1][1]
    painter = Painter.for_plan(doc, sc)
    for q in planned:
        painter.paint(q["enu"], q["gimbal_yaw_deg"], q["gimbal_pitch_deg"])
    expected = painter.classes()
    assert len(final) == len(expected) and np.mean(final == expected) > 0.995, np.mean(final == expected)
    assert np.mean(expected == COVERED) > 0.5  # and that is a painted structure, not an empty one


def test_the_recording_paints_the_coverage_photo_by_photo_and_ends_with_the_judged_one(tmp_path, hall):
    """recording.rrd after the flight (a run directory as a SITL flight leaves it, photo 3 never taken): the coverage
    all unseen at 0, painted again at each photo's time, only ever growing, its last the judgement's own (what
    report.json's coverage says); one frustum per photo taken, at its position."""
    from mission.analysis.recording import write_recording
    from mission.cli.analyze import analyze_and_report

    sc, doc = hall[:2]
    run = flown_run(tmp_path, hall)
    a = analyze_and_report(run)
    j = a.inspection
    assert len(j.photos) == len(doc["inspection"]["photos"]) - 1
    write_recording(run, a)
    chs = chunks(run / "recording.rrd")
    cov = coverage_rows(chs)
    times = [0.0] + [x["t_s"] + j.time_shift_s for x in j.report["photos"]["list"]]
    assert np.allclose([t for t, _ in cov], times, atol=1e-6), ([t for t, _ in cov], times)
    assert np.all(cov[0][1] == UNSEEN)
    for (_, before), (_, after) in zip(cov, cov[1:]):
        assert np.all(after >= before)  # a point once seen (or covered) stays so: the finest GSD so far
    assert sum(1 for (_, b), (_, c) in zip(cov, cov[1:]) if np.any(c > b)) >= len(j.photos) - 2  # and photos add to it
    assert np.array_equal(cov[-1][1], classes_of(j.best_gsd, j.asked_gsd))
    # The painting before the last is the judgement's geometry replayed: one photo short of the judged coverage.
    painter = Painter.for_plan(doc, sc, faces=j.faces)
    for d in j.photos[:-1]:
        painter.paint(d["position"], d["yaw"], d["pitch"], d["roll"])
    assert np.array_equal(cov[-2][1], painter.classes())
    cleared = {}
    drawn = photos_drawn(chs, cleared)
    assert sorted(drawn) == list(range(len(j.photos)))
    # each frustum shows until the next photo's time (then only the painting keeps what it saw)
    assert cleared and np.allclose([cleared[k] for k in range(len(j.photos) - 1)], times[2:], atol=1e-6), cleared
    for k, d in enumerate(j.photos):
        assert np.allclose(drawn[k], d["position"], atol=1e-4)


def feedback(sc, enu, yaw, n, flags=0):
    """A CAMERA_FEEDBACK as the link hands it on (pymavlink's and MAVSDK's field names)."""
    lat, lon, _ = sc.frame.to_geodetic(enu[0], enu[1], enu[2])
    return {"time_usec": 1000 * n, "img_idx": n, "completed_captures": n, "lat": int(round(float(lat) * 1e7)),
            "lng": int(round(float(lon) * 1e7)), "alt_rel": float(enu[2]), "yaw": yaw, "flags": flags}


def test_each_reported_photo_is_matched_to_its_planned_one_for_the_pitch(hut):
    """A waypoint's photos (one point, several headings) are told apart by the heading CAMERA_FEEDBACK reports, in
    the plan's order, past a photo whose feedback was lost; the same feedback twice is one photo; one far from every
    planned photo is an extra, drawn level; a video frame (flags 1) is no photo."""
    from mission.analysis.inspectionview import LivePhotos

    sc, plan = hut
    doc = json.loads(plan.read_text())
    a = [14.0, 0.0, 3.0]
    doc["inspection"]["photos"] = [
        {**doc["inspection"]["photos"][0], "enu": a, "gimbal_yaw_deg": 0.0, "gimbal_pitch_deg": -10.0},
        {**doc["inspection"]["photos"][0], "enu": a, "gimbal_yaw_deg": 90.0, "gimbal_pitch_deg": -30.0},
        {**doc["inspection"]["photos"][0], "enu": [14.0, 0.0, 3.4], "gimbal_yaw_deg": 0.0, "gimbal_pitch_deg": -20.0}]
    live = LivePhotos(doc, sc)
    got = live.photo(feedback(sc, a, 91.5, 1))  # photo 0's feedback lost: this is photo 1 (its heading)
    assert (got["k"], got["planned"], got["pitch"]) == (0, 1, -30.0), got
    got = live.photo(feedback(sc, [14.0, 0.0, 3.4], 359.0, 2))  # the next in order, not photo 0 at the same heading
    assert (got["k"], got["planned"], got["pitch"]) == (1, 2, -20.0), got
    assert live.photo(feedback(sc, [14.0, 0.0, 3.4], 359.0, 2)) is None  # the same feedback again
    got = live.photo(feedback(sc, a, 2.0, 3))  # out of order: the one left near it
    assert got["planned"] == 0 and got["pitch"] == -10.0
    far = live.photo(feedback(sc, [14.0, 0.0, 15.0], 0.0, 4))
    assert far["planned"] is None and far["pitch"] == 0.0 and "extra" in far["label"] and live.extra == 1
    assert live.photo(feedback(sc, a, 0.0, 5, flags=1)) is None
    assert live.count == 4


def test_a_photo_that_finds_the_queue_full_is_kept_and_drawn_after_what_came_before(hut):
    """The flight's side: offer() into a full queue drops a position but keeps a photo (never waiting); the stream's
    thread draws it once the positions queued before it are logged."""
    from mission.analysis.live import FlightClock, LiveStream

    sc, plan = hut
    doc = json.loads(plan.read_text())
    stream = LiveStream(doc, sc, doc["path_enu"], FlightClock(lambda: None, lambda: None, str, 1, 5), url(9885),
                        queue_size=2)
    pos = {"time_boot_ms": 1, "lat": 0, "lon": 0, "relative_alt": 0, "vx": 0, "vy": 0, "vz": 0, "_rx": 1.0}
    assert stream.offer("GLOBAL_POSITION_INT", pos) and stream.offer("GLOBAL_POSITION_INT", {**pos, "_rx": 2.0})
    q = doc["inspection"]["photos"][0]
    photo = {**feedback(sc, q["enu"], q["gimbal_yaw_deg"], 1), "_rx": 3.0}
    assert not stream.offer("GLOBAL_POSITION_INT", {**pos, "_rx": 2.5})  # full: a position is dropped
    assert stream.offer("CAMERA_FEEDBACK", photo)  # a photo is not
    assert stream.stats.dropped == 1 and len(stream._late) == 1


def test_a_mavlink1_vehicle_s_photos_reach_the_viewer_through_pymavlink(tmp_path, hut):
    """The other link (pymavlink, MAVLink 1 as the Solo's SoloLink sends it) hears CAMERA_FEEDBACK too: every photo
    drawn and painted, the frustums in the viewer's file."""
    sc, plan = hut
    planned = json.loads(plan.read_text())["inspection"]["photos"]
    sink_file, port = tmp_path / "sink.rrd", free_port()
    with rerun_sink(port, sink_file), FakeVehicle(home=HOME, time_scale=TIME_SCALE, mavlink1=True) as v:
        code, run = fly(v, plan, tmp_path / "run", "--mavlink", "1", "--live", url(port))
    assert code == 0 and v.photos == len(planned), (run.get("error"), v.photos)
    assert run["live"]["photos"] == len(planned) and run["live"]["coverage_left"] == 0, run["live"]
    assert sorted(photos_drawn(chunks(sink_file))) == list(range(len(planned)))
