"""firmware.py's table of what was flown: the banners the real builds printed are read as the versions flown,
each flown generation passes the age check, and 3DR's stock banner is refused in one line."""
from mission.vehicle.firmware import FLOWN, from_text, refusal


def test_the_banners_flown_are_read_as_their_versions():
    versions = {f.generation: from_text(f.banner) for f in FLOWN}
    assert {g: (v.major, v.minor, v.patch) for g, v in versions.items() if not v.stock} == {
        "today": (4, 7, 0), "OpenSolo 4": (4, 0, 7), "ArduCopter 3.6": (3, 6, 12), "OpenSolo 3": (3, 5, 4)}
    for f in FLOWN:
        line = refusal(versions[f.generation])
        assert (line is not None) == f.sitl.startswith("not flown"), f
    stock = refusal(versions["3DR stock"])
    assert "solo-1.5.3" in stock and "\n" not in stock and "OpenSolo 3" in stock
