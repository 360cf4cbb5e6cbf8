"""rmi_gym: the rmi MuJoCo Panda block-manipulation environments, registered with gymnasium.

Importing the package registers one id per built-in task (``rmi/Stack2-v0``,
``rmi/Place3-v0``, ...) and the configurable ``rmi/PickPlace-v0``;
``gymnasium.make("rmi_gym:rmi/Place3-v0")`` imports it on demand. Each environment is a
task's pick-and-place workcell under a reward machine (potential-based shaping): the task's
ground truth, or one inferred by ``rmi infer`` (its labeling function reads the front
camera)::

    import gymnasium, rmi_gym
    env = gymnasium.make("rmi/Stack2-v0")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.unwrapped.expert_action(0))

    # Any task file, an inferred reward machine, another image size or start radius:
    env = gymnasium.make("rmi/PickPlace-v0", task="tasks/examples/stack4.toml",
                         rm="runs/stack4/rm", max_episode_steps=12)
"""

from __future__ import annotations

import gymnasium

try:
    from rmi_gym._rmi import (
        MujocoError,
        RmiError,
        UnstableSimulation,
        default_max_episode_steps,
        presets,
    )
except ImportError as e:  # pragma: no cover - exercised by test_import_error_names_the_set_up
    raise ImportError(
        f"rmi_gym could not load its compiled extension ({e}). It links system libraries that "
        "rmi's set-up script installs (MuJoCo 4.1 from PyPI in its venv, EGL or OSMesa, libhdf5) and ONNX Runtime "
        "(ORT_DYLIB_PATH): run `bash scripts/setup.sh` from the rmi checkout, then "
        "`source ~/.cache/rmi/env.sh` before starting Python."
    ) from e

from rmi_gym.env import DEFAULT_START_RADIUS, RmiEnv

__all__ = [
    "DEFAULT_START_RADIUS",
    "GENERIC_ID",
    "MujocoError",
    "RmiEnv",
    "RmiError",
    "UnstableSimulation",
    "default_max_episode_steps",
    "ids",
    "register_envs",
]

#: The configurable id: ``gymnasium.make(GENERIC_ID, task=..., rm=..., image_size=...,
#: start_radius=..., max_episode_steps=...)``. Its spec has no ``max_episode_steps`` (the task is
#: a keyword): pass one, e.g. ``default_max_episode_steps(task)``.
GENERIC_ID = "rmi/PickPlace-v0"


def ids() -> list[str]:
    """Every registered rmi id: the built-in tasks' presets, then ``rmi/PickPlace-v0``."""
    return [env_id for env_id, _ in presets()] + [GENERIC_ID]


def register_envs() -> list[str]:
    """Registers every rmi environment id with gymnasium (idempotent); returns the ids.

    A preset's spec carries the task (``kwargs={"task": ...}``) and its usual episode limit
    (``max_episode_steps``: three attempts per block), which gymnasium's ``TimeLimit``
    applies; ``gymnasium.make(id, max_episode_steps=N)`` overrides it.
    """
    for env_id, task in presets():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="rmi_gym.env:RmiEnv",
                kwargs={"task": task},
                max_episode_steps=default_max_episode_steps(task),
            )
    if GENERIC_ID not in gymnasium.registry:
        gymnasium.register(id=GENERIC_ID, entry_point="rmi_gym.env:RmiEnv", kwargs={})
    return ids()


register_envs()
