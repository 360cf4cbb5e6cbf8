"""Configurable environments (any task, inferred RMs, sizes, limits), numpy observations, seeds, the top view, vector environments in both modes, typing and the import error."""

import json
import pathlib
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rmi_gym

REPO = pathlib.Path(__file__).resolve().parents[2]
STACK4 = str(REPO / "tasks" / "examples" / "stack4.toml")


def test_presets_carry_their_task_and_episode_limit():
    for env_id, task in rmi_gym._rmi.presets():
        spec = gymnasium.registry[env_id]
        assert spec.kwargs == {"task": task}
        assert spec.max_episode_steps == rmi_gym.default_max_episode_steps(task)
    assert gymnasium.registry["rmi/Place3-v0"].max_episode_steps == 9
    generic = gymnasium.registry[rmi_gym.GENERIC_ID]
    assert generic.kwargs == {} and generic.max_episode_steps is None


def test_the_env_checker_passes_with_warnings_as_errors():
    # Every space bounded (depth up to the camera's far plane), nothing the checker flags.
    env = gymnasium.make("rmi/Stack2-v0", render_mode="rgb_array").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)
    depth = env.observation_space["top_depth"]
    assert np.isfinite(depth.high).all()
    env.close()


def test_a_task_file_with_its_own_limit_and_size(make):
    assert rmi_gym.default_max_episode_steps(STACK4) == 12
    env = make(rmi_gym.GENERIC_ID, task=STACK4, image_size=128, max_episode_steps=4)
    assert env.observation_space["top_rgb"].shape == (128, 128, 3)
    assert list(env.action_space.nvec) == [128, 128, 128, 128]
    obs, info = env.reset(seed=0)
    assert obs["top_rgb"].shape == (128, 128, 3) and info["object_poses"].shape == (4, 7)
    # Stack-4's RM has one path: 5 states.
    assert env.observation_space["rm_state"].n == 5
    # gymnasium's TimeLimit truncates at the given limit (the environment has none itself).
    table = env.unwrapped.expert_action(0)[2:]
    miss = np.array([table[0], table[1], table[0], table[1]])
    for i in range(4):
        _, _, terminated, truncated, info = env.step(miss)
        assert not terminated and truncated == (i == 3)
    # A limit longer than the task's usual one is honoured too.
    env = make("rmi/Stack2-v0", max_episode_steps=8)
    env.reset(seed=0)
    miss = env.unwrapped.expert_action(0)[2:]
    results = [env.step(np.array([*miss, *miss]))[3] for _ in range(8)]
    assert results == [False] * 7 + [True]


def test_bad_configurations_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="nope"):
        rmi_gym.RmiEnv("nope")
    with pytest.raises(ValueError, match="neither \"ground-truth\" nor a folder"):
        rmi_gym.RmiEnv("stack2", rm=str(tmp_path / "missing"))
    with pytest.raises(ValueError, match="render_camera"):
        rmi_gym.RmiEnv("stack2", render_camera="side")
    with pytest.raises(ValueError, match="image_size"):
        rmi_gym.RmiEnv("stack2", image_size=12.5)
    with pytest.raises(ValueError, match="start radius"):
        rmi_gym.RmiEnv("stack2", start_radius=0.5)
    # The old name is refused with a pointer to the new one.
    with pytest.raises(TypeError, match="renamed start_radius"):
        rmi_gym.RmiEnv("stack2", jitter=0.01)


def test_an_inferred_reward_machine_labels_from_the_front_camera(make, stack2_inferred):
    rm_dir = str(stack2_inferred)
    env = make(rmi_gym.GENERIC_ID, task="stack2", rm=rm_dir, max_episode_steps=6)
    u = env.unwrapped
    rm = json.loads(u.reward_machine_json)
    assert len(rm["states"]) == env.observation_space["rm_state"].n == 3
    # It is the environment's machine, the inferred one, not the task's ground truth.
    gt = json.loads(rmi_gym.RmiEnv("stack2").reward_machine_json)
    assert rm != gt
    obs, _ = env.reset(seed=0)
    assert obs["rm_state"] == rm["initial"]
    states, total = [obs["rm_state"]], 0.0
    for block in (0, 1):
        obs, reward, terminated, truncated, info = env.step(u.expert_action(block))
        states.append(obs["rm_state"])
        total += reward
    # The inferred machine moves through its three states and ends on its goal.
    assert len(set(states)) == 3 and terminated and not truncated
    assert states[-1] in rm["goals"]
    assert info["success"] and total == pytest.approx(1.0, abs=0.05)
    # Another task's machine is refused, naming the task.
    with pytest.raises(ValueError, match="stack2"):
        rmi_gym.RmiEnv("place2", rm=rm_dir)
    # The machine needs its demonstrations' image size.
    with pytest.raises(ValueError, match="environment renders 128x128"):
        rmi_gym.RmiEnv("stack2", rm=rm_dir, image_size=128)


def test_observations_are_numpy_arrays_of_the_space(make):
    env = make("rmi/Place2-v0")
    obs, _ = env.reset(seed=0)
    assert obs["top_rgb"].dtype == np.uint8 and obs["top_rgb"].shape == (256, 256, 3)
    assert obs["front_rgb"].dtype == np.uint8 and obs["front_rgb"].shape == (256, 256, 3)
    assert obs["top_depth"].dtype == np.float32 and obs["top_depth"].shape == (256, 256)
    assert obs["top_rgb"].flags.c_contiguous and obs["top_rgb"].flags.writeable
    assert isinstance(obs["rm_state"], np.int64)
    assert obs in env.observation_space
    # Each array is its own buffer.
    assert not np.shares_memory(obs["top_rgb"], obs["front_rgb"])


def test_a_different_seed_gives_a_different_start_and_the_same_seed_the_same(make):
    env = make("rmi/Stack2-v0")
    a, ia = env.reset(seed=0)
    b, ib = env.reset(seed=1)
    a2, _ = env.reset(seed=0)
    assert not np.array_equal(ia["object_poses"], ib["object_poses"])
    assert not np.array_equal(a["top_rgb"], b["top_rgb"])
    assert np.array_equal(a["top_rgb"], a2["top_rgb"])
    # The default start radius (3 cm, as in Rust and the CLI) is what the seed draws from;
    # start_radius=0 is the task's exact layout.
    assert rmi_gym.DEFAULT_START_RADIUS == 0.03
    still = make("rmi/Stack2-v0", start_radius=0.0)
    _, s0 = still.reset(seed=0)
    _, s1 = still.reset(seed=1)
    assert np.array_equal(s0["object_poses"], s1["object_poses"])
    moved = np.linalg.norm(ia["object_poses"][:, :2] - s0["object_poses"][:, :2], axis=1).max()
    assert 0 < moved <= rmi_gym.DEFAULT_START_RADIUS + 2e-3


def test_render_returns_the_front_or_the_top_view(make):
    front = make("rmi/Stack2-v0", render_mode="rgb_array")
    top = make("rmi/Stack2-v0", render_mode="rgb_array", render_camera="top")
    of, _ = front.reset(seed=0)
    ot, _ = top.reset(seed=0)
    assert np.array_equal(front.render(), of["front_rgb"])
    assert np.array_equal(top.render(), ot["top_rgb"])
    assert not np.array_equal(top.render(), front.render())


def _expert(envs, block, n):
    return np.stack([envs.call("expert_action", block)[i] for i in range(n)])


def _two_episodes(envs, seeds):
    """Two whole Stack-2 episodes of the expert in every copy (gymnasium's next-step
    autoreset between them); returns the first start's top images and poses."""
    n = len(seeds)
    obs, info = envs.reset(seed=seeds)
    first = (obs["top_rgb"], info["object_poses"])
    for episode in range(2):
        assert obs["top_rgb"].shape == (n, 256, 256, 3) and obs["top_rgb"].dtype == np.uint8
        assert list(obs["rm_state"]) == [0] * n
        total = np.zeros(n)
        for block, state in ((0, 1), (1, 2)):
            obs, rewards, terminated, truncated, _ = envs.step(_expert(envs, block, n))
            assert list(obs["rm_state"]) == [state] * n
            assert rewards.shape == (n,) and not truncated.any()
            total += rewards
        # Each copy reached the RM's goal with the optimal total reward.
        assert terminated.all() and np.allclose(total, 1.0)
        if episode == 0:
            # The next step resets every copy (its action is ignored).
            obs, rewards, terminated, truncated, _ = envs.step(_expert(envs, 0, n))
            assert np.all(rewards == 0.0) and not terminated.any()
    return first


@pytest.mark.parametrize(
    "mode, kwargs", [("sync", {}), ("async", {"vector_kwargs": {"context": "spawn"}})]
)
def test_vector_environments_step_in_both_modes(mode, kwargs):
    envs = gymnasium.make_vec("rmi/Stack2-v0", num_envs=2, vectorization_mode=mode, **kwargs)
    try:
        frames, poses = _two_episodes(envs, [3, 4])
        # Different seeds, different starts; the same seeds again, the same ones.
        assert not np.array_equal(poses[0], poses[1])
        again, _ = envs.reset(seed=[3, 4])
        assert np.array_equal(again["top_rgb"], frames)
    finally:
        envs.close()


def test_a_forked_worker_is_refused_with_the_start_method_to_use():
    # The parent has made environments (this test session): a fork child must not.
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    q = ctx.Queue()

    def child(q):
        try:
            rmi_gym.RmiEnv("stack2")
            q.put("made")
        except rmi_gym.RmiError as e:
            q.put(str(e))

    rmi_gym.RmiEnv("stack2").close()
    p = ctx.Process(target=child, args=(q,))
    p.start()
    msg = q.get(timeout=120)
    p.join()
    assert "spawn" in msg and "fork" in msg


def test_the_package_ships_its_types():
    pkg = pathlib.Path(rmi_gym.__file__).parent
    assert (pkg / "py.typed").is_file()
    stub = (pkg / "_rmi.pyi").read_text()
    assert "class Env" in stub and "def presets" in stub


def test_a_missing_extension_is_an_import_error_naming_the_set_up():
    code = (
        "import sys; sys.modules['rmi_gym._rmi'] = None\n"
        "try:\n    import rmi_gym\nexcept ImportError as e:\n    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "scripts/setup.sh" in out.stdout and "compiled extension" in out.stdout


def test_a_perturbation_holds_a_block_and_is_named_in_info(make):
    env = make(rmi_gym.GENERIC_ID, task="place2", start_radius=0.0, perturb="hold:0:2",
               max_episode_steps=6)
    obs, info = env.reset(seed=1)
    assert info["perturbation"] == "hold:0:2"
    before = info["object_poses"][0].copy()
    for _ in range(2):
        _, _, _, _, info = env.step(env.unwrapped.expert_action(0))
        assert info["outcome"] == {"kind": "nothing_grasped"}
        assert np.abs(info["object_poses"][0][:3] - before[:3]).max() < 1e-3
    _, _, _, _, info = env.step(env.unwrapped.expert_action(0))
    assert info["outcome"] == {"kind": "done"}
    # Unperturbed, info has no such key; a bad spec is refused by name.
    plain = make(rmi_gym.GENERIC_ID, task="place2", max_episode_steps=6)
    _, info = plain.reset(seed=1)
    assert "perturbation" not in info
    with pytest.raises(ValueError, match="no block \"purple\""):
        make(rmi_gym.GENERIC_ID, task="place2", perturb="hold:purple:2", max_episode_steps=6)
