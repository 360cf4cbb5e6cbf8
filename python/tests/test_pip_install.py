"""`pip install <repository>` builds rmi_gym through maturin (pyproject.toml's backend) into a
fresh virtual environment, where it imports and registers its environments.

Heavy (a release build of the Rust extension and its dependencies from PyPI), so it runs only
with RMI_TEST_PIP_INSTALL=1: `RMI_TEST_PIP_INSTALL=1 bash scripts/python_tests.sh -k pip_install`.
"""

import os
import pathlib
import subprocess
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(
    os.environ.get("RMI_TEST_PIP_INSTALL") != "1",
    reason="set RMI_TEST_PIP_INSTALL=1 to build and install the package into a fresh venv "
    "(minutes: a release build of the extension)",
)


def run(cmd, **kwargs):
    """Runs `cmd`, failing the test with its output when it fails."""
    done = subprocess.run(cmd, capture_output=True, text=True, **kwargs)
    assert done.returncode == 0, (
        f"{' '.join(map(str, cmd))} exited with {done.returncode}\n"
        f"stdout:\n{done.stdout[-4000:]}\nstderr:\n{done.stderr[-4000:]}"
    )
    return done


def test_pip_install_builds_and_imports_rmi_gym(tmp_path):
    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", str(venv)])
    python = venv / "bin" / "python"
    run([str(python), "-m", "pip", "install", "-q", "--upgrade", "pip"], timeout=600)
    run([str(python), "-m", "pip", "install", "-q", str(REPO)], timeout=3600)
    # Outside the repository, so the import finds the installed package, not python/rmi_gym.
    check = (
        "import gymnasium, rmi_gym\n"
        "assert 'rmi/Stack2-v0' in gymnasium.registry, sorted(gymnasium.registry)\n"
        "print(rmi_gym.__file__)\n"
    )
    done = run([str(python), "-c", check], cwd=tmp_path, timeout=300)
    installed = pathlib.Path(done.stdout.strip().splitlines()[-1]).resolve()
    assert venv.resolve() in installed.parents, f"rmi_gym imported from {installed}"
