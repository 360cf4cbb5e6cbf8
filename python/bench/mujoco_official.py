"""Physics steps/s of the official MuJoCo Python bindings (PyPI ``mujoco``) on a scene file, with
mujoco-testspeed's protocol: from the model's reference state, a small pseudo-random control
set every step, then ``mj_step``. ``rmi bench sim`` runs it as its second reference.

    python mujoco_official.py SCENE.xml STEPS CTRLNOISE

Prints ``mujoco VERSION``, ``Steps per second: X`` (the Python loop's overhead included,
as a user of the bindings pays it) and ``Rollout steps per second: Y``: the same steps
through ``mujoco.rollout`` on one thread, a C++ loop, so the library's own speed without
Python's per-step cost.
"""

import sys
import time

import numpy as np

import mujoco
from mujoco import rollout


def main() -> None:
    xml, steps, noise = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    m = mujoco.MjModel.from_xml_path(xml)
    d = mujoco.MjData(m)
    ctrl = noise * np.random.default_rng(0).uniform(-1.0, 1.0, size=(steps, m.nu))
    t = time.perf_counter()
    for s in range(steps):
        d.ctrl[:] = ctrl[s]
        mujoco.mj_step(m, d)
    dt = time.perf_counter() - t

    # The same controls from the same reference state, stepped inside the library.
    d2 = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d2, state0, spec)
    t = time.perf_counter()
    rollout.rollout(m, d2, state0, ctrl)
    dt_rollout = time.perf_counter() - t

    print(f"mujoco {mujoco.__version__}")
    print(f"Steps per second: {steps / dt:.1f}")
    print(f"Rollout steps per second: {steps / dt_rollout:.1f}")


if __name__ == "__main__":
    main()
