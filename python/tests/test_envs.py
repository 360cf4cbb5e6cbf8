"""The rmi environments through gymnasium: registration, the env checker, the reset/step contract, determinism, the RM state, owned memory, errors, the GIL."""

import json
import threading
import time
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rmi_gym

IDS = ["rmi/Stack2-v0", "rmi/Place2-v0", "rmi/Pyramid3-v0", "rmi/Stack3-v0", "rmi/Place3-v0"]
OBS_KEYS = ["top_rgb", "top_depth", "front_rgb", "rm_state"]
INFO_KEYS = {
    "object_poses",
    "placement_error",
    "true_propositions",
    "success",
    "outcome",
    "env_reward",
    "rm_reward",
    "labels",
}


def assert_obs_equal(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k]), f"observation {k} differs"


def test_every_id_is_registered():
    assert rmi_gym.ids() == IDS + ["rmi/PickPlace-v0"]
    for env_id in IDS:
        assert env_id in gymnasium.registry
        spec = gymnasium.registry[env_id]
        assert spec.entry_point == "rmi_gym.env:RmiEnv"
        assert spec.kwargs == {"task": env_id[4:-3].lower()}
    # Registration is idempotent.
    assert rmi_gym.register_envs() == IDS + ["rmi/PickPlace-v0"]


def test_make_with_module_prefix_imports_the_package():
    env = gymnasium.make("rmi_gym:rmi/Place2-v0")
    try:
        assert env.unwrapped.env_id == "rmi/Place2-v0"
    finally:
        env.close()


# The checker gives no warning (depth is bounded by the camera's far plane).
EXPECTED_WARNINGS: list = []


@pytest.mark.parametrize("env_id", ["rmi/Stack2-v0", "rmi/Pyramid3-v0"])
def test_gymnasium_env_checker_passes(make, env_id):
    env = make(env_id).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    unexpected = [
        str(w.message)
        for w in caught
        if not any(e in str(w.message) for e in EXPECTED_WARNINGS)
    ]
    assert unexpected == []


@pytest.mark.parametrize("env_id", IDS)
def test_reset_step_contract(make, env_id):
    env = make(env_id)
    u = env.unwrapped
    obs_space = env.observation_space
    assert isinstance(obs_space, gymnasium.spaces.Dict)
    assert list(obs_space.spaces) == OBS_KEYS
    assert obs_space["top_rgb"].dtype == np.uint8
    assert obs_space["top_depth"].dtype == np.float32
    assert isinstance(obs_space["rm_state"], gymnasium.spaces.Discrete)
    assert isinstance(env.action_space, gymnasium.spaces.MultiDiscrete)
    h, w, _ = obs_space["top_rgb"].shape
    assert list(env.action_space.nvec) == [w, h, w, h]

    obs, info = env.reset(seed=3)
    assert isinstance(obs, dict) and isinstance(info, dict)
    assert obs in obs_space
    assert obs["rm_state"] == 0
    assert set(info) == INFO_KEYS
    assert info["outcome"] is None
    n_blocks = info["object_poses"].shape[0]
    assert info["object_poses"].shape == (n_blocks, 7) and n_blocks in (2, 3)
    # The depth is metric: the table is a bit under a metre below the top camera.
    assert 0.3 < float(np.median(obs["top_depth"])) < 3.0

    out = env.step(u.expert_action(0))
    assert len(out) == 5
    obs, reward, terminated, truncated, info = out
    assert obs in obs_space
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert set(info) == INFO_KEYS
    assert info["outcome"] == {"kind": "done"}
    assert info["rm_reward"] == reward
    assert not truncated


def test_same_seed_same_episode_bit_for_bit(make):
    a, b = make("rmi/Place2-v0"), make("rmi/Place2-v0")
    oa, ia = a.reset(seed=11)
    ob, ib = b.reset(seed=11)
    assert_obs_equal(oa, ob)
    assert np.array_equal(ia["object_poses"], ib["object_poses"])
    action = a.unwrapped.expert_action(1)
    assert np.array_equal(action, b.unwrapped.expert_action(1))
    sa, sb = a.step(action), b.step(action)
    assert_obs_equal(sa[0], sb[0])
    assert sa[1:4] == sb[1:4]
    assert np.array_equal(sa[4]["object_poses"], sb[4]["object_poses"])
    # A block moved: the step changed the scene.
    assert not np.array_equal(oa["top_rgb"], sa[0]["top_rgb"])
    # Resetting with the seed again leaves nothing of the last episode.
    oa2, ia2 = a.reset(seed=11)
    assert_obs_equal(oa, oa2)
    assert np.array_equal(ia["object_poses"], ia2["object_poses"])


def test_rm_state_follows_the_subgoals_in_the_observation(make):
    # Stack-2: red (block 0) first, then green on it; the RM has 3 states.
    env = make("rmi/Stack2-v0")
    u = env.unwrapped
    assert env.observation_space["rm_state"].n == 3
    obs, info = env.reset(seed=0)
    assert obs["rm_state"] == 0
    obs, r1, term, trunc, info = env.step(u.expert_action(0))
    assert obs["rm_state"] == 1 and not term and not trunc
    assert info["labels"] == info["true_propositions"]
    obs, r2, term, trunc, info = env.step(u.expert_action(1))
    assert obs["rm_state"] == 2 and term and not trunc
    assert info["success"] and info["env_reward"] == 1.0
    assert info["placement_error"] < 0.02
    assert r2 > r1 and r2 > 0.0


@pytest.mark.parametrize(
    "env_id, states", [("rmi/Place3-v0", 8), ("rmi/Pyramid3-v0", 5), ("rmi/Stack3-v0", 4)]
)
def test_rm_state_space_is_the_ground_truth_machine(env_id, states):
    # Issue 3: one RM state per reachable set of achieved sub-goals.
    env = rmi_gym.RmiEnv(env_id)
    rm = json.loads(env.reward_machine_json)
    assert len(rm["states"]) == states == env.observation_space["rm_state"].n
    assert rm["initial"] == 0 and len(rm["goals"]) == 1
    assert rm["shaping_gamma"] == pytest.approx(0.9)
    assert env.max_steps == 9  # three attempts per block
    env.close()


def test_place2_orders_reach_different_rm_states(make):
    a, b = make("rmi/Place2-v0"), make("rmi/Place2-v0")
    a.reset(seed=0)
    b.reset(seed=0)
    sa = a.step(a.unwrapped.expert_action(0))[0]["rm_state"]
    sb = b.step(b.unwrapped.expert_action(1))[0]["rm_state"]
    assert 0 not in (sa, sb) and sa != sb


def test_observations_own_their_memory(make):
    env = make("rmi/Stack2-v0")
    obs, _ = env.reset(seed=0)
    for k in ["top_rgb", "top_depth", "front_rgb"]:
        assert obs[k].flags.writeable
    before = {k: v.copy() for k, v in obs.items()}
    obs["top_rgb"][:] = 0
    obs["top_depth"][:] = -1.0
    nxt, _ = env.reset(seed=0)
    assert_obs_equal(nxt, before)
    for k in ["top_rgb", "top_depth", "front_rgb"]:
        assert not np.shares_memory(nxt[k], obs[k])


def test_truncation_at_the_time_limit_is_not_termination(make):
    env = make("rmi/Stack2-v0")
    limit = env.unwrapped.max_steps
    assert limit == 6
    env.reset(seed=0)
    # Picking the bare table at the tower's spot grasps nothing and leaves the scene alone.
    goal_px = env.unwrapped.expert_action(0)[2:]
    action = np.array([goal_px[0], goal_px[1], goal_px[0], goal_px[1]])
    for i in range(limit):
        obs, reward, terminated, truncated, info = env.step(action)
        assert info["outcome"] == {"kind": "nothing_grasped"}
        assert not terminated
        assert truncated == (i == limit - 1)
        assert obs["rm_state"] == 0


def test_bad_input_raises_clear_errors(make):
    env = make("rmi/Stack2-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="not in the action space"):
        env.unwrapped.step(np.array([0, 0, 256, 0]))
    with pytest.raises(ValueError, match="4 integer pixel coordinates"):
        env.unwrapped.step(np.array([1, 2, 3]))
    with pytest.raises(ValueError, match="4 integer pixel coordinates"):
        env.unwrapped.step(np.array([1.5, 2, 3, 4]))
    with pytest.raises(ValueError, match="block 5 does not exist"):
        env.unwrapped.expert_action(5)
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"layout": 1})
    with pytest.raises(ValueError, match="non-negative"):
        env.unwrapped.reset(seed=-1)
    with pytest.raises(ValueError, match="unknown environment id .*registered ids are"):
        rmi_gym.RmiEnv("rmi/Nope-v0")
    with pytest.raises(ValueError, match="render_mode"):
        rmi_gym.RmiEnv("rmi/Stack2-v0", render_mode="human")
    # After termination, stepping again asks for a reset.
    u = env.unwrapped
    env.reset(seed=0)
    env.step(u.expert_action(0))
    assert env.step(u.expert_action(1))[2]
    with pytest.raises(ValueError, match="call reset"):
        u.step(u.expert_action(1))
    # Closed environments say so; closing twice is fine.
    u.close()
    u.close()
    with pytest.raises(RuntimeError, match="closed"):
        u.reset()


def test_render_rgb_array_is_a_copy_of_the_front_image(make):
    env = make("rmi/Stack2-v0", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == obs["front_rgb"].shape
    assert np.array_equal(frame, obs["front_rgb"])
    assert not np.shares_memory(frame, obs["front_rgb"])


def test_step_releases_the_gil(make):
    env = make("rmi/Stack2-v0")
    u = env.unwrapped
    env.reset(seed=0)
    action = u.expert_action(0)
    count = [0]
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            count[0] += 1

    t = threading.Thread(target=spin)
    t.start()
    try:
        time.sleep(0.05)
        start_count, t0 = count[0], time.perf_counter()
        obs, *_ = u.step(action)
        during, wall = count[0] - start_count, time.perf_counter() - t0
    finally:
        stop.set()
        t.join()
    assert obs["rm_state"] == 1
    # With the GIL held for the whole step the spinning thread would not run at all.
    assert wall > 0.05
    assert during > 10_000, f"only {during} increments in {wall:.2f} s of step"


def test_envs_made_on_one_thread_step_on_others_concurrently(make):
    # Each environment owns a GL context that its renderer makes current on the calling
    # thread: two environments stepped at once from two worker threads give the frames
    # of one stepped on the main thread.
    ref, a, b = make("rmi/Place2-v0"), make("rmi/Place2-v0"), make("rmi/Place2-v0")
    for env in (ref, a, b):
        env.reset(seed=5)
    action = ref.unwrapped.expert_action(0)
    expected = ref.step(action)
    results, errors = {}, []

    def run(name, env):
        try:
            results[name] = env.step(action)
        except Exception as e:  # noqa: BLE001  (reported below)
            errors.append(e)

    threads = [threading.Thread(target=run, args=(n, e)) for n, e in (("a", a), ("b", b))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    for name in ("a", "b"):
        assert_obs_equal(results[name][0], expected[0])
        assert results[name][1:4] == expected[1:4]
        assert np.array_equal(results[name][4]["object_poses"], expected[4]["object_poses"])


def test_reset_option_start_radius_moves_the_layout_reproducibly():
    env = gymnasium.make("rmi/Stack2-v0")
    _, plain = env.reset(seed=5, options={"start_radius": 0.0})
    _, a = env.reset(seed=5, options={"start_radius": 0.01})
    _, b = env.reset(seed=5, options={"start_radius": 0.01})
    assert np.array_equal(a["object_poses"], b["object_poses"])
    assert not np.array_equal(a["object_poses"], plain["object_poses"])
    with pytest.raises(ValueError, match="start_radius"):
        env.reset(seed=5, options={"start_radius": 0.5})
    with pytest.raises(ValueError, match="renamed 'start_radius'"):
        env.reset(seed=5, options={"jitter": 0.01})
    env.close()


def test_exception_classes_tell_bad_input_from_simulator_failures():
    # Bad input is ValueError (above); the simulator's failures have their own classes under
    # RmiError, and I/O failures are OSError.
    assert issubclass(rmi_gym.MujocoError, rmi_gym.RmiError)
    assert issubclass(rmi_gym.UnstableSimulation, rmi_gym.RmiError)
    assert issubclass(rmi_gym.RmiError, RuntimeError)
    assert not issubclass(rmi_gym.RmiError, ValueError)
    with pytest.raises(ValueError, match="call reset"):
        env = rmi_gym.RmiEnv("rmi/Stack2-v0")
        env.reset(seed=0)
        u = env.unwrapped
        env.step(u.expert_action(0))
        env.step(u.expert_action(1))
        u.step(u.expert_action(1))
