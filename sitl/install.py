"""``plan-and-fly sitl install|find``: get ArduPilot's prebuilt SITL copter, or say where one is.

Installing is an explicit opt-in (nothing is downloaded behind the user's back). The download goes
to a hidden temporary file next to the destination and is renamed into place only once it is
whole, matches ``--sha256`` when given and looks like an executable for this machine, so a failed
or interrupted download never leaves a half-written binary that ``find_binary`` would pick up.
"""
from __future__ import annotations

import argparse
import hashlib
import http.client
import json
import os
import platform
import re
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

from .binary import BINARY_NAME, SitlNotFound, cache_dir, find_binary

# ArduPilot's published build of the current stable Copter for SITL on x86-64 Linux (statically
# linked, board SITL_x86_64_linux_gnu). "stable" moves with each release; pass --url to pin one,
# e.g. .../Copter/stable-4.6.3/SITL_x86_64_linux_gnu/arducopter, and --sha256 to check it.
DEFAULT_URL = "https://firmware.ardupilot.org/Copter/stable/SITL_x86_64_linux_gnu/arducopter"
DEFAULT_TIMEOUT = 30.0  # seconds without progress on the socket
MAX_TOTAL_SECONDS = 900.0  # a whole download slower than this is treated as stalled
CHUNK = 64 * 1024
ELF_MACHINES = {"x86_64": 62, "amd64": 62, "aarch64": 183, "arm64": 183}  # platform.machine() -> e_machine


class InstallError(Exception):
    """A download or check failed; the message is one line."""


def _progress(received: int, total: int | None, stream) -> None:
    if not stream.isatty():
        return
    done = f"{received / 2**20:.1f}" + (f"/{total / 2**20:.1f}" if total else "")
    stream.write(f"\rdownloading ArduCopter SITL: {done} MiB")
    stream.flush()


def _download(url: str, fileobj, timeout: float, stream) -> tuple[str, int]:
    """Write the body at ``url`` into ``fileobj``; return its sha256 hex digest and size."""
    digest, received, started, shown = hashlib.sha256(), 0, time.monotonic(), 0.0
    request = urllib.request.Request(url, headers={"User-Agent": "plan-and-fly-sitl-install"})
    try:
        with urllib.request.urlopen(request, timeout=timeout) as response:
            length = response.headers.get("Content-Length")
            total = int(length) if length and length.isdigit() else None
            while chunk := response.read(CHUNK):
                fileobj.write(chunk)
                digest.update(chunk)
                received += len(chunk)
                if time.monotonic() - started > MAX_TOTAL_SECONDS:
                    raise InstallError(f"download of {url} took more than {MAX_TOTAL_SECONDS:.0f} s")
                if time.monotonic() - shown > 0.2:
                    _progress(received, total, stream)
                    shown = time.monotonic()
    except urllib.error.HTTPError as exc:
        raise InstallError(f"download of {url} failed: HTTP {exc.code} {exc.reason}") from None
    except http.client.IncompleteRead:
        raise InstallError(f"download of {url} is truncated: the server closed it after {received} bytes") from None
    except (urllib.error.URLError, http.client.HTTPException, OSError) as exc:
        reason = getattr(exc, "reason", exc)
        raise InstallError(f"download of {url} failed: {reason}") from None
    finally:
        if stream.isatty() and received:
            stream.write("\n")
    if total is not None and received != total:
        raise InstallError(f"download of {url} is truncated: got {received} of {total} bytes")
    return digest.hexdigest(), received


def check_elf(path: Path, label: str | None = None) -> None:
    """Raise :class:`InstallError` unless ``path`` starts like a 64-bit ELF executable for this machine."""
    label = label or str(path)
    with open(path, "rb") as f:
        head = f.read(20)
    if len(head) < 20 or head[:4] != b"\x7fELF":
        raise InstallError(f"{label}: not an ELF executable (first bytes {head[:8]!r}); wrong URL?")
    if head[4] != 2:
        raise InstallError(f"{label}: a 32-bit ELF file; expected a 64-bit SITL binary")
    little = head[5] == 1
    e_type = int.from_bytes(head[16:18], "little" if little else "big")
    e_machine = int.from_bytes(head[18:20], "little" if little else "big")
    if e_type not in (2, 3):  # ET_EXEC, ET_DYN (position-independent executables)
        raise InstallError(f"{label}: an ELF file but not an executable (e_type {e_type})")
    wanted = ELF_MACHINES.get(platform.machine().lower())
    if wanted is not None and e_machine != wanted:
        raise InstallError(f"{label}: built for ELF machine {e_machine}, this machine is {platform.machine()}")


def _write_provenance(dest: Path, url: str, sha256: str) -> None:
    """A note of where the cached binary came from (the binary itself says only its version)."""
    note = {"url": url, "sha256": sha256, "size": dest.stat().st_size,
            "installed_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    tmp = dest.with_name(f".{dest.name}.json.tmp")
    tmp.write_text(json.dumps(note, indent=2) + "\n")
    os.replace(tmp, dest.with_name(dest.name + ".json"))


def install(url: str = DEFAULT_URL, sha256: str | None = None, directory: Path | None = None,
            force: bool = False, timeout: float = DEFAULT_TIMEOUT, stream=None) -> Path:
    """Download the SITL binary into ``directory`` (default: the cache); return its path."""
    stream = stream or sys.stderr
    directory = Path(directory) if directory else cache_dir()
    dest = directory / BINARY_NAME
    if dest.exists() and not force:
        print(f"{dest} already exists; use --force to download it again", file=stream)
        return dest
    directory.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=directory, prefix=f".{BINARY_NAME}-", suffix=".part")
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as f:
            got, size = _download(url, f, timeout, stream)
            f.flush()
            os.fsync(f.fileno())
        if sha256 and got != sha256.lower():
            raise InstallError(f"download of {url} has sha256 {got}, expected {sha256.lower()}")
        check_elf(tmp, url)
        os.chmod(tmp, 0o755)
        os.replace(tmp, dest)
    finally:
        tmp.unlink(missing_ok=True)  # gone already after a successful rename
    _write_provenance(dest, url, got)
    print(f"installed {dest}: {size} bytes from {url}, sha256 {got}", file=stream)
    return dest


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="plan-and-fly sitl", description="Get or locate the ArduCopter SITL binary.")
    sub = p.add_subparsers(dest="action", required=True, metavar="install|find")
    inst = sub.add_parser("install", help="download ArduPilot's prebuilt x86_64 Linux SITL copter into the cache")
    inst.add_argument("--url", default=DEFAULT_URL, help=f"where to download it from (default: {DEFAULT_URL})")
    inst.add_argument("--sha256", metavar="HEX", help="refuse the download unless its SHA-256 is this")
    inst.add_argument("--cache-dir", metavar="DIR", help=f"install into DIR (default: {cache_dir()})")
    inst.add_argument("--force", action="store_true", help="download again even if the binary is there")
    inst.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT, metavar="S",
                      help=f"give up when the server sends nothing for S seconds (default: {DEFAULT_TIMEOUT:g})")
    find = sub.add_parser("find", help="print the SITL binary that would be used")
    find.add_argument("--sitl-binary", metavar="PATH", help="check this binary instead of searching")
    return p


def _install_command(args) -> int:
    if args.sha256 is not None and not re.fullmatch(r"[0-9a-fA-F]{64}", args.sha256):
        print(f"plan-and-fly: sitl install: --sha256 must be 64 hex digits, got {args.sha256!r}", file=sys.stderr)
        return 2
    if not (args.timeout > 0):
        print(f"plan-and-fly: sitl install: --timeout must be > 0 seconds, got {args.timeout}", file=sys.stderr)
        return 2
    if args.cache_dir and Path(args.cache_dir).exists() and not Path(args.cache_dir).is_dir():
        print(f"plan-and-fly: sitl install: --cache-dir {args.cache_dir}: not a directory", file=sys.stderr)
        return 2
    try:
        dest = install(args.url, args.sha256, Path(args.cache_dir) if args.cache_dir else None,
                       args.force, args.timeout)
    except (InstallError, OSError) as exc:
        print(f"plan-and-fly: sitl install: {exc}", file=sys.stderr)
        return 1
    print(dest)
    return 0


def sitl_command(argv: list[str]) -> int:
    """``plan-and-fly sitl install [...]`` / ``plan-and-fly sitl find [...]``; returns the exit code."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # argparse has printed its usage line
        return int(exc.code or 0)
    if args.action == "install":
        return _install_command(args)
    try:
        print(find_binary(args.sitl_binary))
    except SitlNotFound as exc:
        print(f"plan-and-fly: {exc}", file=sys.stderr)
        return 2
    return 0
