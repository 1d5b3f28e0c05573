"""Helpers for the SITL tests: SITL instances and ports claimed for a test (the rule: tests/conftest.py), who
still runs in a directory, bounded waits, and a stand-in SITL program."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def cli_process(args):
    """A command (plan-and-fly) as a subprocess, stdout and stderr merged as text; killed and reaped if
    it is still running when the block ends, whatever the test did."""
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def processes_in(directory: Path) -> list[int]:
    """Pids whose working directory is ``directory`` or whose command line mentions it."""
    directory = Path(directory).resolve()
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cwd = Path(os.readlink(entry / "cwd"))
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = next(ln for ln in (entry / "status").read_text().splitlines() if ln.startswith("State:"))
        except (OSError, StopIteration):
            continue
        if "Z" in state.split()[1]:  # a zombie has exited; its parent has not reaped it yet
            continue
        if cwd == directory or str(directory) in cmdline:
            found.append(int(entry.name))
    return found


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie counts as gone)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    state = next(ln for ln in status.splitlines() if ln.startswith("State:"))
    return "Z" not in state.split()[1]


def wait_gone(pids, timeout: float) -> list[int]:
    """Wait until none of ``pids`` runs; return those still running at the timeout."""
    deadline = time.monotonic() + timeout
    while True:
        left = [p for p in pids if alive(p)]
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.05)


FAKE_SITL = '''#!{python}
"""Stands in for arducopter: listens on 5760+10*I like SITL, with a grandchild, until killed."""
import json, os, socket, subprocess, sys, time
args = sys.argv[1:]
instance = int(args[args.index("--instance") + 1])
mode = os.environ.get("FAKE_SITL_MODE", "ok")
json.dump({{"argv": args, "cwd": os.getcwd()}}, open("fake-args.json", "w"))
print("Starting sketch 'ArduCopter'", flush=True)
if mode == "exit":
    print("bind failed on port %d - Address already in use" % (5760 + 10 * instance), file=sys.stderr, flush=True)
    sys.exit(3)
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("0.0.0.0", 5760 + 10 * instance))
s.listen(5)
child = subprocess.Popen(["sleep", "300"])
open("grandchild.pid", "w").write(str(child.pid))
if mode != "silent":
    print("SERIAL0 on TCP port %d" % (5760 + 10 * instance), file=sys.stderr, flush=True)
    print("Waiting for connection ....", flush=True)
while True:
    time.sleep(1)
'''


def make_fake_sitl(directory: Path) -> Path:
    path = Path(directory) / "fake-arducopter"
    path.write_text(FAKE_SITL.format(python=sys.executable))
    path.chmod(0o755)
    return path


OWNER = """\
import sys, time
from sitl import SitlProcess
s = SitlProcess(sys.argv[1], (12.18, 109.16, 0, 0), instance=int(sys.argv[3]), workdir=sys.argv[2]).start()
print(s.pid, flush=True)
time.sleep(120)
"""


def start_owner_and_kill_it(binary, workdir, instance) -> int:
    """Run a Python process that starts SITL, SIGKILL that process, return the SITL pid."""
    owner = subprocess.Popen([sys.executable, "-c", OWNER, str(binary), str(workdir), str(instance)],
                             stdout=subprocess.PIPE, text=True)
    try:
        pid = int(owner.stdout.readline())
        assert alive(pid)
    finally:
        owner.kill()
        owner.wait(10)
    return pid


# Where tests claim from (sitl.slots): instances above those a flight run by hand defaults to (``--sitl``: 0,
# ``verify --jobs J``: 0..J-1), ports below the kernel's ephemeral range (32768-60999 on Linux; a bind to port 0
# never lands there) and above Ray's worker ports (10002-19999).
TEST_INSTANCES = range(20, 64)
TEST_PORTS = range(20000, 30000)
_HELD: list = []  # sitl.slots.Claim: released when the test that claimed them ends (release_claims)


def _hold(claim, what: str):
    import pytest

    if claim is None:
        pytest.skip(f"{what}: all taken on this machine (claimed by other tests or flights, or bound)")
    _HELD.append(claim)
    return claim.values


def free_instances(count: int, prefer=()) -> list[int]:
    """``count`` consecutive SITL instances (``verify --instance I --jobs count`` flies I..I+count-1) claimed
    for this test: no other test, in any worker or test run, nor ``verify --ray``'s flight, gets them until it
    ends, and their ports are free now. Tried from ``prefer`` first, then TEST_INSTANCES; skips the test where
    none is left."""
    from sitl.slots import claim_instances

    starts = [*prefer, *(i for i in TEST_INSTANCES if i not in prefer)]
    return _hold(claim_instances(count, starts), f"{count} consecutive SITL instances of {TEST_INSTANCES}")


def free_instance(prefer=()) -> int:
    """One SITL instance claimed for this test (:func:`free_instances`)."""
    return free_instances(1, prefer)[0]


def free_port() -> int:
    """A port claimed for this test, free for TCP and UDP now (a vehicle's or relay's UDP port, a rerun sink)."""
    from sitl.slots import claim_port

    return _hold(claim_port(TEST_PORTS), f"ports {TEST_PORTS.start}-{TEST_PORTS.stop - 1}")[0]


free_udp_port = free_port  # the name the UDP tests know it by


def hold_port(port: int, wait_s: float = 120.0) -> int:
    """A fixed port (``--udp solo``'s 14550) claimed for this test: waits, bounded, while another test holds it
    or something else has it bound, and skips the test after ``wait_s``."""
    import pytest

    from sitl.slots import claim_port

    deadline = time.monotonic() + wait_s
    while (claim := claim_port([port])) is None:
        if time.monotonic() > deadline:
            pytest.skip(f"port {port} was held by another test or in use on this machine for {wait_s:g} s")
        time.sleep(0.5)
    return _hold(claim, f"port {port}")[0]


def release_claims() -> None:
    """Release what this test claimed (tests/conftest.py calls it as each test ends)."""
    while _HELD:
        _HELD.pop().release()


def wait_until(predicate, timeout: float, what: str, poll: float = 0.05):
    """Wait until ``predicate()`` is true (and return it); fail, saying ``what``, after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not (result := predicate()):
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout:g} s")
        time.sleep(poll)
    return result
