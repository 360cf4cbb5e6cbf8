"""rmi_gym: the rmi MuJoCo Panda block-manipulation environments, registered with gymnasium.

Importing the package registers every environment id of the Rust crate
(``rmi/Stack2-v0``, ``rmi/Place3-v0``, ...); ``gymnasium.make("rmi_gym:rmi/Place3-v0")``
imports it on demand. Each environment is a task's pick-and-place workcell under the
task's ground-truth reward machine (potential-based shaping, a time limit)::

    import gymnasium, rmi_gym
    env = gymnasium.make("rmi/Stack2-v0")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
"""

from __future__ import annotations

import gymnasium

from rmi_gym._rmi import MujocoError, RmiError, UnstableSimulation, ids
from rmi_gym.env import RmiEnv

__all__ = ["MujocoError", "RmiEnv", "RmiError", "UnstableSimulation", "ids", "register_envs"]


def register_envs() -> list[str]:
    """Registers every rmi environment id with gymnasium (idempotent); returns the ids."""
    registered = []
    for env_id in ids():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="rmi_gym.env:RmiEnv",
                kwargs={"env_id": env_id},
                # The time limit is the Rust TimeLimit wrapper's, reported as `truncated`.
                max_episode_steps=None,
            )
        registered.append(env_id)
    return registered


register_envs()
