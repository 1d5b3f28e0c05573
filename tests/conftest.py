"""Shared fixtures.

``sitl_binary``: the ArduCopter SITL binary (``--sitl-binary`` given to pytest, else what
``sitl.find_binary`` finds: $ARDUCOPTER_SITL, PATH, the cache); tests that use it skip, saying
how to get one, when there is none.

SITL instances and ports, the rule: no test names a fixed SITL instance or a port it binds, listens on or sends
to. It claims them for its own length from tests/sitl_support.py: ``free_instance()`` / ``free_instances(n)``
(n consecutive, for ``verify --jobs n``), ``free_port()`` (a UDP relay's or vehicle's port, a rerun sink) and
``hold_port(P)`` for a port the code under test fixes (``--udp solo``'s 14550: waits, bounded, while another
test holds it). A claim is a lock file in $TMPDIR/plan-and-fly-sitl (sitl.slots) taken only while the instance's
TCP ports (5760+10*I, +2, +3) or the port are free, so no two tests in any two xdist workers, nor two test runs,
nor ``verify --ray``'s flights, hold the same one at once, and what binds without a lock is stepped around.
Claims are released as the test that made them ends (its setup, a module fixture's included:
``pytest_runtest_protocol`` below). Tests claim instances 20-63 and ports 20000-29999 (outside the ephemeral
range a bind to port 0 draws from). Ports a test asks the system for and keeps bound (``bind(("127.0.0.1",
0))``, as tests/fakevehicle.py does) need no claim.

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


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    yield
    from sitl_support import release_claims

    release_claims()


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
