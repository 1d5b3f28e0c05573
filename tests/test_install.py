"""The README's install builds the planner's kernels (build_backend/aot_backend.py), so a fresh
checkout's first `plan-and-fly --plan-only` plans at once instead of compiling for a minute."""
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

from mstlbo.cost import aot

ROOT = Path(__file__).resolve().parents[1]
BUILDABLE = sys.platform.startswith("linux") and shutil.which(os.environ.get("CC", "cc")) is not None
SKIP = shutil.ignore_patterns(".git", ".venv", "runs", "site", "__pycache__", "*.egg-info", "build", ".pytest_cache")


@pytest.mark.slow
@pytest.mark.skipif(not BUILDABLE, reason="ahead-of-time kernels are built on Linux with a C compiler only")
def test_an_editable_install_builds_the_kernels_and_the_first_plan_does_not_compile(tmp_path):
    checkout = tmp_path / "checkout"
    shutil.copytree(ROOT, checkout, ignore=SKIP)
    venv.create(tmp_path / "venv")  # without its own pip (ensurepip: 3-9 s): this environment's pip installs into it
    bin_dir = tmp_path / "venv" / "bin"
    # The new environment borrows this one's packages (pip, numba, setuptools, ...) instead of downloading them:
    # pip then runs the project's own build backend, as the README's install does, without an index.
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PLAN_AND_FLY_AOT", "NUMBA_CACHE_DIR"))}
    env["PYTHONPATH"] = sysconfig.get_paths()["purelib"]
    install = subprocess.run([str(bin_dir / "python"), "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--no-index",
                              "-e", str(checkout)], env=env, capture_output=True, text=True, timeout=900)
    assert install.returncode == 0, install.stderr[-3000:]
    built = sorted((checkout / "mstlbo" / "cost" / "__pycache__").glob("_mstlbo_kernels_*.json"))
    assert len(built) == 1, install.stderr[-3000:]
    described = json.loads(built[0].read_text())
    assert described["built_by"] == "install"
    assert built[0].with_name(built[0].stem + sysconfig.get_config_var("EXT_SUFFIX")).exists()
    # the reference optimum's map-scale search is in the extension, and (compiled by the build's JIT
    # first) in numba's cache beside its source, for PLAN_AND_FLY_AOT=0
    assert "visibility._search" in described["kernels"]
    assert list((checkout / "mstlbo" / "search" / "__pycache__").glob("visibility._search-*.nbi")), install.stderr[-3000:]

    first = subprocess.run([str(bin_dir / "plan-and-fly"), "--plan-only", "--no-progress", "--out", str(tmp_path / "run")],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr[-3000:]
    assert "compiling" not in first.stderr, first.stderr  # aot.py says so when an import has to build them
    assert (tmp_path / "run" / "plan.json").exists()
    # the very extension the install made served it, and nothing else was built
    assert sorted((checkout / "mstlbo" / "cost" / "__pycache__").glob("_mstlbo_kernels_*.json")) == built


def test_the_install_step_builds_where_an_import_would_look():
    """The backend runs `python -m mstlbo.cost.aot --install`, which builds for aot.fingerprint() into aot.paths():
    the very files mstlbo.cost.kernels loads."""
    doc = (ROOT / "pyproject.toml").read_text()
    assert 'build-backend = "aot_backend"' in doc and 'backend-path = ["build_backend"]' in doc
    assert aot.paths()[0].parent == aot.cache_dir()
