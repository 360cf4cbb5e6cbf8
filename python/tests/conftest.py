"""Shared fixtures of the rmi_gym tests: environments made through gymnasium's registry."""

import gymnasium
import pytest

import rmi_gym  # noqa: F401  (registers the ids)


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
