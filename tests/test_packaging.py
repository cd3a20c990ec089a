"""The wheel a user installs: one import package, and nothing written into the installation.

The wheel is built from this checkout and installed into a folder of its own (``pip
install --target``), which goes first on ``PYTHONPATH``, so the installed copy is the one
that runs, not this checkout.
"""
import hashlib
import os
from pathlib import Path
import subprocess
import sys
import zipfile

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.slow


def _contents(folder):
    """Relative path -> sha256 of every file under ``folder``, compiled bytecode left out."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and "__pycache__" not in p.parts}


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(wheel path, folder the wheel is installed in)."""
    wheels = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                    "--wheel-dir", str(wheels), str(ROOT)], check=True, cwd=wheels)
    wheel, = wheels.glob("servo_cosim-*.whl")
    target = tmp_path_factory.mktemp("site")
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-compile",
                    "--target", str(target), str(wheel)], check=True)
    return wheel, target


def test_the_wheel_has_one_top_level_package(installed):
    wheel, _ = installed
    with zipfile.ZipFile(wheel) as archive:
        tops = {name.split("/")[0] for name in archive.namelist()}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"servo_cosim"}
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
    # the data and C sources a run needs travel with it
    for needed in ("servo_cosim/scenarios/bundled/paper.toml", "servo_cosim/scenarios/bundled/paper_ref.csv",
                   "servo_cosim/fmu_src/native/fmi2_layer.c", "servo_cosim/scenarios/engine/native/stepping.c"):
        assert needed in names


def test_an_installed_copy_runs_from_an_empty_folder_and_writes_only_there(installed, tmp_path):
    _, target = installed
    before = _contents(target)
    env = dict(os.environ, PYTHONPATH=str(target))
    version = subprocess.run([sys.executable, "-m", "servo_cosim.scenarios.cli.main", "--version"], env=env,
                             cwd=tmp_path, capture_output=True, text=True)
    assert version.returncode == 0, version.stderr
    where = subprocess.run([sys.executable, "-c", "import servo_cosim; print(servo_cosim.__file__)"], env=env,
                           cwd=tmp_path, capture_output=True, text=True, check=True).stdout.strip()
    assert Path(where).parent == target / "servo_cosim"
    run = subprocess.run([sys.executable, "-m", "servo_cosim.scenarios.cli.main", "run", "step", "--stop-time", "0.2",
                          "--no-plots"], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    assert (tmp_path / "dist" / "FrictionJoint.fmu").is_file()  # the documented default folder
    assert (tmp_path / "results" / "step" / "summary.json").is_file()
    assert _contents(target) == before  # nothing written into the installation
