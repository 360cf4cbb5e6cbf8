"""RmiEnv: a gymnasium.Env over one Rust rmi environment (spaces, reset/step, numpy observations)."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from rmi_gym import _rmi


def _space(desc: tuple) -> gymnasium.Space:
    """A gymnasium space from the Rust side's description (see ``src/python.rs``)."""
    kind = desc[0]
    if kind == "box":
        _, shape, low, high, dtype = desc
        return spaces.Box(low=low, high=high, shape=tuple(shape), dtype=np.dtype(dtype))
    if kind == "discrete":
        return spaces.Discrete(desc[1])
    if kind == "multi_discrete":
        return spaces.MultiDiscrete(np.asarray(desc[1], dtype=np.int64))
    if kind == "dict":
        return spaces.Dict([(key, _space(sub)) for key, sub in desc[1]])
    raise ValueError(f"unknown space kind {kind!r} from the rmi extension")


def _value(v: Any) -> Any:
    """An observation value: ``(dtype, shape, bytes)`` triples become numpy arrays that own
    their memory (a copy of the bytes, never a view of anything the simulator holds)."""
    if isinstance(v, dict):
        return {k: _value(x) for k, x in v.items()}
    if isinstance(v, tuple):
        dtype, shape, data = v
        return np.frombuffer(data, dtype=np.dtype(dtype)).reshape(shape).copy()
    if isinstance(v, int):
        return np.int64(v)
    return v


def _info(info: dict) -> dict:
    info = dict(info)
    info["object_poses"] = np.asarray(info["object_poses"], dtype=np.float64).reshape(-1, 7)
    return info


class RmiEnv(gymnasium.Env):
    """One rmi environment (``rmi/Place3-v0``, ...) in gymnasium's API.

    Observation (``Dict``): ``top_rgb`` (H, W, 3) uint8 and ``top_depth`` (H, W) float32
    metres from the top-down camera the actions refer to, ``front_rgb`` (H, W, 3) uint8,
    and ``rm_state``, the ground-truth reward machine's state (``Discrete``).

    Action (``MultiDiscrete([W, H, W, H])``): ``(u_pick, v_pick, u_place, v_place)`` pixels
    of the current top-down image; the pick-and-place primitive executes it.

    Reward: the reward machine's (shaped) reward. ``terminated`` when the machine reaches a
    goal state, ``truncated`` at the time limit. ``info`` holds the object poses
    (``(n, 7)`` x, y, z, qw, qx, qy, qz), the placement error, the true propositions, the
    labels the reward machine read, the primitive's outcome and the environment's own
    sparse reward.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(self, env_id: str, render_mode: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not supported: use one of "
                f"{self.metadata['render_modes']} or None"
            )
        self.render_mode = render_mode
        self._env: _rmi.Env | None = _rmi.Env(env_id)
        self.env_id = env_id
        self.observation_space = _space(self._env.observation_space())
        self.action_space = _space(self._env.action_space())
        self._front: np.ndarray | None = None

    @property
    def max_steps(self) -> int:
        """Steps after which an episode is truncated."""
        return self._rust().max_steps

    @property
    def reward_machine_json(self) -> str:
        """The ground-truth reward machine in rmi's JSON format."""
        return self._rust().reward_machine_json

    def _rust(self) -> _rmi.Env:
        if self._env is None:
            raise RuntimeError(f"environment {self.env_id} is closed")
        return self._env

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        if seed is not None and (not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
        options = dict(options or {})
        jitter = options.pop("jitter", None)
        if options:
            raise ValueError(
                f"unknown reset options {sorted(options)}: rmi environments take only 'jitter' (metres)"
            )
        super().reset(seed=seed)
        obs, info = self._rust().reset(
            None if seed is None else int(seed), None if jitter is None else float(jitter)
        )
        obs = _value(obs)
        self._front = obs["front_rgb"]
        return obs, _info(info)

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        a = np.asarray(action)
        if a.shape != (4,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(
                "an action is 4 integer pixel coordinates (u_pick, v_pick, u_place, v_place), "
                f"got {action!r}"
            )
        obs, reward, terminated, truncated, info = self._rust().step([int(x) for x in a])
        obs = _value(obs)
        self._front = obs["front_rgb"]
        return obs, float(reward), bool(terminated), bool(truncated), _info(info)

    def expert_action(self, block: int) -> np.ndarray:
        """The expert demonstrator's action moving ``block`` to its goal from the current scene."""
        return np.asarray(self._rust().expert_action(int(block)), dtype=np.int64)

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"``: a copy of the last front camera image."""
        if self.render_mode != "rgb_array":
            return None
        if self._front is None:
            raise RuntimeError("render() before reset(): call reset() first")
        return self._front.copy()

    def close(self) -> None:
        # Drops the Rust environment (MuJoCo data, GL context); closing twice is allowed.
        self._env = None
