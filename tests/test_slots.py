"""SITL instances and ports claimed for a test or a flight (sitl.slots; the rule: tests/conftest.py), so that two
xdist workers, two test runs or ``verify --ray``'s flights never take the same one at once."""
from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

import sitl.slots
from sitl.slots import claim_instances, claim_port
from sitl_support import TEST_INSTANCES, free_instance, free_instances, free_port

TESTS = Path(__file__).resolve().parent
SHARED_LOCKS = sitl.slots.LOCK_DIR  # where the rest of the suite claims (this file's own claims go elsewhere)
# A worker of its own: claims as a test does, says what it got, holds it until its stdin closes.
WORKER = """
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
import sitl.slots
sitl.slots.LOCK_DIR = Path(sys.argv[2])
from sitl_support import {call}
print({call}(), flush=True)
sys.stdin.readline()
"""


@pytest.fixture(scope="module")
def lock_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("locks")


@pytest.fixture(autouse=True)
def private_locks(lock_dir, monkeypatch):
    """This file's claims in a directory of its own, so that the rest of the suite, claiming beside it, cannot
    change what it sees (and it takes nothing from them)."""
    monkeypatch.setattr(sitl.slots, "LOCK_DIR", lock_dir)


def held_by_another_worker(call: str, lock_dir: Path) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-c", WORKER.format(call=call), str(TESTS), str(lock_dir)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    return proc, proc.stdout.readline().strip()


def done(proc: subprocess.Popen) -> None:
    proc.communicate("\n", timeout=30)


def test_an_instance_another_worker_holds_is_not_handed_out(lock_dir):
    """Before: free_instance() only asked whether the port was bound, so two workers asking before either
    started SITL got the same instance ("TCP port 5770 (SITL instance 1) is already in use")."""
    proc, theirs = held_by_another_worker("free_instance", lock_dir)
    try:
        assert theirs.isdigit(), theirs
        assert free_instance() != int(theirs)
        assert claim_instances(1, [int(theirs)]) is None  # theirs until their test ends
    finally:
        done(proc)


def test_a_port_another_worker_holds_is_not_handed_out(lock_dir):
    proc, theirs = held_by_another_worker("free_port", lock_dir)
    try:
        assert theirs.isdigit(), theirs
        assert free_port() != int(theirs) and claim_port([int(theirs)]) is None
    finally:
        done(proc)


def test_a_dead_holders_claim_is_gone(lock_dir):
    proc, theirs = held_by_another_worker("free_instance", lock_dir)
    proc.kill()
    proc.communicate(timeout=30)
    with claim_instances(1, [int(theirs)]) as claim:  # the kernel dropped its lock with it
        assert claim.values == [int(theirs)]


def test_a_block_is_consecutive_unclaimed_and_free(tmp_path):
    with claim_instances(6, TEST_INSTANCES, lock_dir=SHARED_LOCKS) as ours:  # no other test starts SITL on these
        i = ours.values[0]
        with claim_instances(1, [i + 1], lock_dir=tmp_path) as held:
            assert held.values == [i + 1]
            with claim_instances(2, range(i, i + 3), lock_dir=tmp_path) as block:
                assert block.values == [i + 2, i + 3]  # no block of two may hold i + 1
            with socket.socket() as s:  # something that takes no lock has SERIAL1 of i + 3 (TCP 5762 + 10 * I)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind(("127.0.0.1", 5760 + 10 * (i + 3) + 2))
                s.listen(1)
                with claim_instances(2, range(i + 2, i + 5), lock_dir=tmp_path) as block:
                    assert block.values == [i + 4, i + 5]
        with claim_instances(2, [i], lock_dir=tmp_path) as block:
            assert block.values == [i, i + 1]  # released
    assert claim_instances(1, [64], lock_dir=tmp_path) is None  # beyond the instances a machine runs


def test_a_port_bound_without_a_claim_is_not_handed_out(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp, socket.socket() as tcp:
        udp.bind(("127.0.0.1", 0))
        tcp.bind(("127.0.0.1", 0))
        tcp.listen(1)
        for s in (udp, tcp):
            assert claim_port([s.getsockname()[1]], lock_dir=tmp_path) is None
    assert claim_port([], lock_dir=tmp_path) is None


CLAIMED: list[int] = []


def test_a_claim_lasts_as_long_as_its_test():
    a, (b, c) = free_instance(), free_instances(2)
    assert len({a, b, c}) == 3 and c == b + 1 and {a, b, c} <= set(TEST_INSTANCES)
    assert claim_instances(1, [a]) is None
    CLAIMED.append(a)


def test_and_is_released_when_it_ends():
    """The next test (tests/conftest.py's pytest_runtest_protocol released the claim)."""
    if not CLAIMED:
        pytest.skip("runs after test_a_claim_lasts_as_long_as_its_test")
    with claim_instances(1, CLAIMED) as claim:
        assert claim.values == CLAIMED
