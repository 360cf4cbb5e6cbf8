"""RmiEnv: a gymnasium.Env over one Rust rmi environment (spaces, reset/step, numpy observations)."""

from __future__ import annotations

import os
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
    """An observation value: arrays arrive as numpy arrays built by the extension (they hold
    the Rust buffers, never a view of anything the simulator holds); ints become ``np.int64``."""
    if isinstance(v, dict):
        return {k: _value(x) for k, x in v.items()}
    if isinstance(v, int):
        return np.int64(v)
    return v


#: Default radius of the start distribution (metres): each ``reset(seed=...)`` draws every
#: block's start uniformly in a disc of this radius around the task's start (a task file may
#: give its own ``start_radius``; ``start_radius=None`` takes the task's). ``start_radius=0``
#: gives the task's exact layout (that of ``rmi demos`` by default).
DEFAULT_START_RADIUS = 0.03

# Processes that made an rmi environment hold a GL context (and maybe ONNX Runtime threads);
# neither survives fork, so a child forked from such a process must not make one.
_made_in_pid: int | None = None
_forked_from_a_maker = False


def _after_fork_in_child() -> None:
    global _forked_from_a_maker
    _forked_from_a_maker = _made_in_pid is not None


os.register_at_fork(after_in_child=_after_fork_in_child)


def _resolve(task: str) -> tuple[str, str]:
    """``(task, env id)``: a preset id's task (``rmi/Stack2-v0`` -> ``stack2``), a built-in
    task's preset id, or a task file under the configurable id."""
    for env_id, name in _rmi.presets():
        if task in (env_id, name):
            return name, env_id
    if task.startswith("rmi/"):
        known = ", ".join(i for i, _ in _rmi.presets())
        raise ValueError(
            f"unknown environment id {task!r}: registered ids are {known}, rmi/PickPlace-v0"
        )
    return task, f"rmi/PickPlace-v0({task})"


def _info(info: dict) -> dict:
    info = dict(info)
    info["object_poses"] = np.asarray(info["object_poses"], dtype=np.float64).reshape(-1, 7)
    return info


class RmiEnv(gymnasium.Env):
    """A task's pick-and-place workcell under a reward machine, in gymnasium's API.

    ``task``: a built-in task (``"place3"``), a preset id (``"rmi/Place3-v0"``) or a task
    file. ``rm``: ``"ground-truth"`` (the task's machine, labelled from the simulator's
    poses) or a folder written by ``rmi infer`` from demonstrations of that task (its
    labeling function, eq. 5 of the paper, reads the front camera; the episode ends only
    on the machine's goal state, never on the simulator's pose-based success).
    ``image_size``: pixels of the square camera images (an inferred machine needs its
    demonstrations' size). ``start_radius``: the radius (metres) of the disc each ``reset``
    draws every block's start from (seeded; ``None``, the default, is the task's:
    ``DEFAULT_START_RADIUS`` unless its file gives one). ``render_camera``: what ``render()`` returns with
    ``render_mode="rgb_array"``, ``"front"`` or ``"top"``. ``perturb``: a perturbation of
    every episode, ``"hold:BLOCK:K"`` (the block cannot be grasped for the first K actions),
    ``"hold:random:K"`` or ``"displace:BLOCK"`` (moved back to its start after its
    placement); ``info["perturbation"]`` says what each episode drew.

    Observation (``Dict``): ``top_rgb`` (H, W, 3) uint8 and ``top_depth`` (H, W) float32
    metres (at most the camera's far plane) from the top-down camera the actions refer to,
    ``front_rgb`` (H, W, 3) uint8, and ``rm_state``, the reward machine's state
    (``Discrete``).

    Action (``MultiDiscrete([W, H, W, H])``): ``(u_pick, v_pick, u_place, v_place)`` pixels
    of the current top-down image; the pick-and-place primitive executes it.

    Reward: the reward machine's (shaped) reward. ``terminated`` when the machine reaches a
    goal state. The environment has no time limit of its own: gymnasium's ``TimeLimit``
    truncates (the presets' specs carry ``max_episode_steps``). ``info`` holds the object
    poses (``(n, 7)`` x, y, z, qw, qx, qy, qz), the placement error, the true propositions,
    the labels the reward machine read, the primitive's outcome and the environment's own
    sparse reward: poses are for evaluation only.

    Processes: the environment owns a GL context (and, with a CNN labeling function, ONNX
    Runtime threads), which do not survive ``fork``. Async vector environments therefore
    need the ``"spawn"`` or ``"forkserver"`` start method:
    ``gymnasium.make_vec(id, num_envs=4, vectorization_mode="async",
    vector_kwargs={"context": "spawn"})``; making an environment in a child forked from a
    process that made one raises ``RmiError`` saying so.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(
        self,
        task: str = "stack2",
        rm: str = "ground-truth",
        image_size: int = 256,
        start_radius: float | None = None,
        render_mode: str | None = None,
        render_camera: str = "front",
        perturb: str | None = None,
        **renamed: Any,
    ):
        global _made_in_pid
        if "jitter" in renamed:
            raise TypeError(
                "jitter= was renamed start_radius=: pass start_radius="
                f"{renamed['jitter']!r} (metres; every block's start is drawn uniformly in a "
                "disc of that radius around the task's start)"
            )
        if renamed:
            raise TypeError(f"unexpected keyword arguments {sorted(renamed)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not supported: use one of "
                f"{self.metadata['render_modes']} or None"
            )
        if render_camera not in ("front", "top"):
            raise ValueError(f"render_camera {render_camera!r}: use 'front' or 'top'")
        if not isinstance(image_size, (int, np.integer)) or isinstance(image_size, bool):
            raise ValueError(f"image_size must be an integer number of pixels, got {image_size!r}")
        if _forked_from_a_maker:
            raise _rmi.RmiError(
                "this process was forked from one that had made an rmi environment: its GL "
                "context and ONNX Runtime threads do not survive fork. Start worker processes "
                "with 'spawn' or 'forkserver', e.g. gymnasium.make_vec(..., "
                "vectorization_mode='async', vector_kwargs={'context': 'spawn'})"
            )
        self.render_mode = render_mode
        self.render_camera = render_camera
        self.task, self.env_id = _resolve(str(task))
        self.rm = str(rm)
        self._env: _rmi.Env | None = _rmi.Env(
            self.task,
            self.rm,
            int(image_size),
            None if start_radius is None else float(start_radius),
            self.env_id,
            None if perturb is None else str(perturb),
        )
        _made_in_pid = os.getpid()
        self.observation_space = _space(self._env.observation_space())
        self.action_space = _space(self._env.action_space())
        self._last: dict[str, np.ndarray] | None = None

    @property
    def max_steps(self) -> int:
        """The task's usual episode limit (three attempts per block): the presets' ``max_episode_steps``."""
        return self._rust().max_steps

    @property
    def reward_machine_json(self) -> str:
        """The environment's reward machine in rmi's JSON format: the task's ground truth with
        ``rm="ground-truth"``, else the inferred machine of the ``rm`` folder."""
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
        if "jitter" in options:
            raise ValueError(
                "reset option 'jitter' was renamed 'start_radius' (metres; the radius of the "
                "disc each block's start is drawn from)"
            )
        start_radius = options.pop("start_radius", None)
        if options:
            raise ValueError(
                f"unknown reset options {sorted(options)}: rmi environments take only 'start_radius' (metres)"
            )
        super().reset(seed=seed)
        obs, info = self._rust().reset(
            None if seed is None else int(seed),
            None if start_radius is None else float(start_radius),
        )
        obs = _value(obs)
        self._last = obs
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
        self._last = obs
        return obs, float(reward), bool(terminated), bool(truncated), _info(info)

    def expert_action(self, block: int) -> np.ndarray:
        """The expert demonstrator's action moving ``block`` to its goal from the current scene."""
        return np.asarray(self._rust().expert_action(int(block)), dtype=np.int64)

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"``: a copy of the last front image, or of the top-down
        one with ``render_camera="top"`` (the view the actions' pixels refer to)."""
        if self.render_mode != "rgb_array":
            return None
        if self._last is None:
            raise RuntimeError("render() before reset(): call reset() first")
        return self._last[f"{self.render_camera}_rgb"].copy()

    def close(self) -> None:
        # Drops the Rust environment (MuJoCo data, GL context); closing twice is allowed.
        self._env = None
