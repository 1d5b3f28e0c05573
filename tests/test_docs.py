"""The front door: `plan-and-fly --help` names every subcommand, each has its own --help, the
command-line reference is generated from the parsers at build time, and the site builds strictly."""
import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mission.cli.main import SUBCOMMANDS
from mission.cli.reference import markdown, parsers

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "mission.cli"]


def run(*args):
    return subprocess.run([*CLI, *args], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_the_main_help_lists_every_subcommand_with_one_line():
    out = run("--help")
    assert out.returncode == 0, out.stderr
    for name, line in SUBCOMMANDS.items():
        assert any(row.split()[:1] == [name] and line in row for row in out.stdout.splitlines()), (name, out.stdout)


@pytest.mark.parametrize("command", ["verify", "analyze", "view", "scenario", "scenario import", "sitl", "sitl install", "sitl find"])
def test_every_subcommand_has_its_own_help(command):
    out = run(*command.split(), "--help")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage: plan-and-fly " + command.split()[0]), out.stdout


def test_the_reference_holds_every_option_of_every_parser():
    text = markdown()
    assert {command.split()[1] for command, _ in parsers() if " " in command} == set(SUBCOMMANDS)
    for command, parser in parsers():
        assert f"## `{command}`" in text
        for action in parser._actions:
            for option in action.option_strings:
                if option not in ("-h", "--help") and action.help != "==SUPPRESS==":
                    assert f"`{option}" in text, (command, option)


def test_the_reference_page_is_only_the_marker_never_a_copy():
    """docs/cli.md holds prose and the marker the build replaces: a hand-made copy would drift."""
    spec = importlib.util.spec_from_file_location("mkdocs_hooks", ROOT / "scripts" / "mkdocs_hooks.py")
    hook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hook)
    page = (ROOT / "docs" / "cli.md").read_text()
    assert page.count(hook.MARKER) == 1
    assert "## `plan-and-fly" not in page and "| option |" not in page


@pytest.mark.skipif(shutil.which("mkdocs", path=os.path.dirname(sys.executable)) is None,
                    reason="mkdocs is not installed here (pip install -e '.[docs]')")
def test_the_site_builds_strictly_with_the_generated_reference(tmp_path):
    mkdocs = shutil.which("mkdocs", path=os.path.dirname(sys.executable))
    out = subprocess.run([mkdocs, "build", "--strict", "--site-dir", str(tmp_path)], cwd=ROOT, capture_output=True, text=True,
                         timeout=300, env=dict(os.environ, NO_MKDOCS_2_WARNING="1"))
    assert out.returncode == 0, out.stderr[-3000:]
    html = (tmp_path / "cli" / "index.html").read_text()
    for option in ("--plan-only", "--flight-allowance", "--runs", "--log", "--tree-radius", "--sha256"):
        assert f"<code>{option}" in html, option
