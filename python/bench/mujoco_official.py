"""Physics steps/s of the official MuJoCo Python bindings (PyPI ``mujoco``) on a scene file, with
mujoco-testspeed's protocol: from the model's reference state, a small pseudo-random control
set every step, then ``mj_step``. ``rmi bench sim`` runs it as its second reference.

    python mujoco_official.py SCENE.xml STEPS CTRLNOISE

Prints ``mujoco VERSION`` and ``Steps per second: X`` (the Python loop's overhead included,
as a user of the bindings pays it).
"""

import sys
import time

import numpy as np

import mujoco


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
    print(f"mujoco {mujoco.__version__}")
    print(f"Steps per second: {steps / dt:.1f}")


if __name__ == "__main__":
    main()
