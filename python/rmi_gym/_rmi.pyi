"""Type stubs of the compiled extension ``rmi_gym._rmi`` (``src/python.rs``)."""

from typing import Any

import numpy as np

class RmiError(RuntimeError):
    """An error of the rmi environment (simulation, rendering, task)."""

class MujocoError(RmiError):
    """MuJoCo or its renderer raised an error inside a call (the state is unusable until reset)."""

class UnstableSimulation(RmiError):
    """The simulation diverged (a MuJoCo physics warning); restart the episode."""

# A space as nested tuples: ("box", shape, low, high, dtype), ("discrete", n),
# ("multi_discrete", nvec) or ("dict", [(key, space), ...]).
SpaceDesc = tuple[Any, ...]
# Observations: {"top_rgb": uint8 (H, W, 3), "top_depth": float32 (H, W),
# "front_rgb": uint8 (H, W, 3), "rm_state": int}.
Obs = dict[str, np.ndarray | int]

class Env:
    """A task's pick-and-place environment under a reward machine (use ``rmi_gym.RmiEnv``)."""

    def __init__(
        self,
        task: str,
        rm: str = "ground-truth",
        image_size: int = 256,
        start_radius: float | None = None,
        id: str | None = None,
    ) -> None: ...
    @property
    def id(self) -> str: ...
    @property
    def max_steps(self) -> int: ...
    @property
    def num_rm_states(self) -> int: ...
    @property
    def reward_machine_json(self) -> str: ...
    @property
    def last_call_seconds(self) -> float: ...
    def observation_space(self) -> SpaceDesc: ...
    def action_space(self) -> SpaceDesc: ...
    def reset(
        self, seed: int | None = None, start_radius: float | None = None
    ) -> tuple[Obs, dict[str, Any]]: ...
    def step(self, action: list[int]) -> tuple[Obs, float, bool, bool, dict[str, Any]]: ...
    def expert_action(self, block: int) -> tuple[int, int, int, int]: ...

def presets() -> list[tuple[str, str]]:
    """Every built-in task's env id and task name."""

def default_max_episode_steps(task: str) -> int:
    """The usual episode limit of a task: three attempts per block."""
