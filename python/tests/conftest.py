"""Shared fixtures of the rmi_gym tests: environments made through gymnasium's registry."""

import pytest

try:
    import gymnasium
    import rmi_gym  # noqa: F401  (registers the ids)
except ImportError:
    # Only test_docs_links.py runs without the wheel (pure Python); every other test module
    # imports rmi_gym or runs it itself, and fails there.
    gymnasium = None


@pytest.fixture
def make():
    """Makes registered environments and closes them after the test."""
    made = []

    def _make(env_id, **kwargs):
        env = gymnasium.make(env_id, **kwargs)
        made.append(env)
        return env

    yield _make
    for env in made:
        env.close()


REPO = __import__("pathlib").Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def rmi_bin():
    """The rmi command-line tool of this checkout (built with cargo if absent)."""
    import os
    import subprocess

    path = REPO / "target" / "debug" / "rmi"
    if not path.exists():
        subprocess.run(["cargo", "build", "--locked", "--bin", "rmi"], cwd=REPO, check=True)
    return str(path)


@pytest.fixture(scope="session")
def stack2_inferred(rmi_bin, tmp_path_factory):
    """Stack-2 demonstrations recorded by `rmi demos` and the RM `rmi infer` inferred from them."""
    import subprocess

    d = tmp_path_factory.mktemp("stack2")
    subprocess.run([rmi_bin, "demos", "--task", "stack2", "--out", str(d / "demos")], check=True,
                   capture_output=True)
    subprocess.run([rmi_bin, "infer", "--demos", str(d / "demos"), "--out", str(d / "rm"),
                    "--gamma", "0.9"], check=True, capture_output=True)
    return d / "rm"
