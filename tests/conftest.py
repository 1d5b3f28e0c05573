"""Shared fixtures.

``sitl_binary``: the ArduCopter SITL binary (``--sitl-binary`` given to pytest, else what
``sitl.find_binary`` finds: $ARDUCOPTER_SITL, PATH, the cache); tests that use it skip, saying
how to get one, when there is none. SITL instances: tests/test_sitl_* use 2..7, mission tests 0..1, tests/test_logs_sitl.py 8..9,
campaign tests 12..13.

The firmware matrix: with ``ARDUCOPTER_SITL_MATRIX=PATH:PATH:...`` (or pytest's ``--sitl-matrix``), every
test in a module marked ``sitl_matrix`` (the mission and SoloLink flights) runs once per binary listed,
one after another, its id the version in the binary's banner ("3.6.12"); an entry that is not an
executable file skips its tests, naming the path and why. Without it they run once, on ``sitl_binary``.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

MATRIX_VAR = "ARDUCOPTER_SITL_MATRIX"


def pytest_addoption(parser):
    parser.addoption("--sitl-binary", default=None, help="ArduCopter SITL binary for the tests marked 'sitl'")
    parser.addoption("--sitl-matrix", default=None,
                     help=f"':'-separated SITL binaries the 'sitl_matrix' tests run on, each in turn (or ${MATRIX_VAR})")


def pytest_configure(config):
    config.addinivalue_line("markers", "sitl_matrix: runs once per binary of $ARDUCOPTER_SITL_MATRIX (--sitl-matrix)")


def matrix_entries(config) -> list[str]:
    text = config.getoption("--sitl-matrix") or os.environ.get(MATRIX_VAR, "")
    return [e for e in text.split(":") if e.strip()]


def matrix_label(entry: str) -> str:
    from sitl.generations import binary_version

    version = binary_version(entry)
    return ".".join(map(str, version)) if version else str(Path(entry)).strip("/").replace("/", "_")


def pytest_generate_tests(metafunc):
    if "sitl_binary" not in metafunc.fixturenames or metafunc.definition.get_closest_marker("sitl_matrix") is None:
        return
    entries = matrix_entries(metafunc.config)
    if not entries:
        return
    labels, seen = [], {}
    for e in entries:
        label = matrix_label(e)
        seen[label] = seen.get(label, 0) + 1
        labels.append(label if seen[label] == 1 else f"{label}-{seen[label]}")
    metafunc.parametrize("sitl_binary", entries, indirect=True, ids=labels, scope="session")


@pytest.fixture(scope="session")
def sitl_binary(request):
    from sitl import SitlNotFound, find_binary

    entry = getattr(request, "param", None)
    try:
        if entry is not None:
            return find_binary(entry)
        return find_binary(request.config.getoption("--sitl-binary"))
    except SitlNotFound as exc:
        where = f"the {MATRIX_VAR} entry {entry}" if entry is not None else "ArduCopter SITL"
        pytest.skip(f"needs {where}: {exc}")


@pytest.fixture
def fake_vehicle():
    """A started tests/fakevehicle.FakeVehicle at the mission tests' home, 10x vehicle clock; stopped after."""
    from fakevehicle import FakeVehicle
    from mission_plans import HOME

    vehicle = FakeVehicle(home=HOME, time_scale=10.0).start()
    yield vehicle
    vehicle.stop()
    assert not vehicle.errors, vehicle.errors
