#!/usr/bin/env python3
"""Records Place-2 in robosuite, another simulator, as a folder of PNG-frame takes that
`rmi infer` reads (docs/robustness.md, "A recording from another simulator").

Two cubes go to two goals in both orders, one take per order. A scripted Panda (robosuite's
default operational-space controller) rests at home at the start and, after each placement,
above the cube it placed, in view, as a teleoperator's arm does.

    python3 -m venv rs && rs/bin/pip install robosuite==1.5.2 && \
      rs/bin/pip install --force-reinstall --no-deps mujoco==3.3.0
    rs/bin/python scripts/record_robosuite_place2.py OUT [frontview|agentview]
    rmi infer --demos OUT --out OUT_rm

robosuite 1.5.2 does not run on MuJoCo 4.x, hence the pin; MUJOCO_GL=egl renders off-screen.
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")
import numpy as np
import robosuite as suite
from PIL import Image

OUT = sys.argv[1]
CAMERA = sys.argv[2] if len(sys.argv) > 2 else "frontview"
STARTS = {"cubeA": (0.06, -0.14), "cubeB": (0.06, 0.14)}
GOALS = {"cubeA": (-0.10, -0.06), "cubeB": (-0.10, 0.06)}
REST, EVERY = 40, 2  # frames a rest lasts; a frame every EVERY control steps


def make():
    return suite.make(
        "Stack", robots="Panda", has_renderer=False, has_offscreen_renderer=True,
        use_camera_obs=True, camera_names=[CAMERA], camera_heights=256, camera_widths=256,
        control_freq=20, horizon=100000, ignore_done=True,
    )


def take(env, order, folder):
    env.reset()
    sim = env.sim
    for name, (x, y) in STARTS.items():
        q = sim.data.get_joint_qpos(f"{name}_joint0").copy()
        q[:2] = (x, y)
        q[3:] = (1, 0, 0, 0)
        sim.data.set_joint_qpos(f"{name}_joint0", q)
    sim.forward()
    os.makedirs(folder, exist_ok=True)
    state = {"obs": env._get_observations(force_update=True), "step": 0, "frame": 0, "grip": -1.0}

    def save():
        img = state["obs"][f"{CAMERA}_image"][::-1]
        Image.fromarray(img).save(os.path.join(folder, f"{state['frame']:06d}.png"))
        state["frame"] += 1

    def act(target=None, grip=None, steps=1):
        if grip is not None:
            state["grip"] = grip
        for _ in range(steps):
            a = np.zeros(7)
            if target is not None:
                d = np.asarray(target) - state["obs"]["robot0_eef_pos"]
                a[:3] = np.clip(8.0 * d, -1, 1)
            a[6] = state["grip"]
            state["obs"], _, _, _ = env.step(a)
            state["step"] += 1
            if state["step"] % EVERY == 0:
                save()

    def move(target, tol=0.004, limit=400):
        for _ in range(limit):
            if np.linalg.norm(np.asarray(target) - state["obs"]["robot0_eef_pos"]) < tol:
                break
            act(target)

    def rest(target):
        act(target, steps=REST * EVERY)

    table_z = state["obs"]["cubeA_pos"][2]
    home = state["obs"]["robot0_eef_pos"].copy()
    rest(home)
    for name in order:
        p = state["obs"][f"{name}_pos"]
        above = (p[0], p[1], table_z + 0.12)
        move(above)
        move((p[0], p[1], table_z - 0.005))
        act((p[0], p[1], table_z - 0.005), grip=1.0, steps=20)
        move(above)
        gx, gy = GOALS[name]
        move((gx, gy, table_z + 0.12))
        move((gx, gy, table_z + 0.01))
        act((gx, gy, table_z + 0.01), grip=-1.0, steps=20)
        rest((gx, gy, table_z + 0.12))  # rests above the cube it placed
    for name in ("cubeA", "cubeB"):
        p = state["obs"][f"{name}_pos"]
        print(folder, name, "at", np.round(p[:2], 4), "goal", GOALS[name],
              "error %.4f" % np.linalg.norm(p[:2] - np.asarray(GOALS[name])))
    print(folder, state["frame"], "frames")


env = make()
# The first episode's camera images do not follow the scene (seen with robosuite 1.5.2 and
# MuJoCo 3.3.0): one episode is run and dropped first.
env.reset()
for _ in range(5):
    env.step(np.zeros(7))
take(env, ("cubeA", "cubeB"), os.path.join(OUT, "take_01"))
take(env, ("cubeB", "cubeA"), os.path.join(OUT, "take_02"))
