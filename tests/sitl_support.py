"""Helpers for the SITL tests: who still runs in a directory, and a stand-in SITL program."""
from __future__ import annotations

import os
import socket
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


def free_udp_port() -> int:
    """A UDP port free on this machine now (the tests' vehicles and relays listen on such ports)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("0.0.0.0", 0))
    port = s.getsockname()[1]
    s.close()
    return port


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


def free_instance(candidates=(4, 5, 6, 7)) -> int:
    """The first SITL instance among ``candidates`` whose port nobody holds (another test run or a
    flight may be using one); skips the test if all are taken."""
    import pytest

    from sitl.process import BASE_PORT, _port_in_use

    for i in candidates:
        if not _port_in_use(BASE_PORT + 10 * i):
            return i
    pytest.skip(f"SITL instances {list(candidates)} are all in use on this machine")
