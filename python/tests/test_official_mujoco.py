"""rmi_gym beside the official ``mujoco`` Python package in one process: both load the same libmujoco (rmi's set-up links the package's own), and each catches its own MuJoCo errors."""

import subprocess
import sys
import textwrap

import pytest

# The official package is not imported here: only the subprocesses load it. rmi's set-up
# always installs it (its folder holds the libmujoco that rmi links), so it is not skipped.

# An engine error inside `mj_makeData`/`mj_step` (MuJoCo's `mju_error`): its arena is too small.
SCRIPT = textwrap.dedent(
    """
    import ctypes, glob, os, sys
    order = sys.argv[1]
    if order == "rmi-first":
        import gymnasium, rmi_gym
        env = gymnasium.make("rmi/Stack2-v0")
        env.reset(seed=0)
    import mujoco
    if order == "mujoco-first":
        import gymnasium, rmi_gym
        env = gymnasium.make("rmi/Stack2-v0")
        env.reset(seed=0)
    lib = ctypes.CDLL(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*"))[0])
    handler = lambda: ctypes.c_void_p.in_dll(lib, "mju_user_error").value
    rmi_handler = handler()
    xml = "<mujoco><size memory='100'/><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>"
    try:
        m = mujoco.MjModel.from_xml_string(xml)
        d = mujoco.MjData(m)
        mujoco.mj_step(m, d)
        print("no mujoco error")
    except ValueError as e:
        print("mujoco raised:", str(e).splitlines()[0])
    assert handler() == rmi_handler, "the official package replaced the global error handler"
    obs, reward, terminated, truncated, info = env.step(env.unwrapped.expert_action(0))
    print("rmi stepped:", info["outcome"], "handler kept:", rmi_handler is not None)
    """
)


@pytest.mark.parametrize("order", ["rmi-first", "mujoco-first"])
def test_the_official_package_and_rmi_gym_each_catch_their_own_errors(order):
    # In a subprocess: a MuJoCo error that reached rmi's global handler outside one of rmi's
    # guarded calls would abort the process (vendor/mjguard.c), which this test must see.
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT, order], capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, f"rc {r.returncode}\n{r.stdout}\n{r.stderr}"
    assert "mujoco raised: Error: engine error" in r.stdout, r.stdout
    assert "stack overflow" in r.stdout, r.stdout
    # rmi's own handler stays installed (non-null) and its environment keeps stepping.
    assert "rmi stepped:" in r.stdout and "handler kept: True" in r.stdout, r.stdout


def test_control_an_error_outside_both_guards_aborts_the_process():
    # The control: MuJoCo's `mju_error` called directly (through ctypes, neither through the
    # official package's wrapper nor through one of rmi's guarded calls) reaches rmi's
    # handler, which cannot return and aborts; the subprocess check above would see that.
    control = SCRIPT.split("lib = ctypes.CDLL")[0] + textwrap.dedent(
        """
        lib = ctypes.CDLL(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*"))[0])
        lib.mju_error(b"control error")
        print("returned")
        """
    )
    r = subprocess.run(
        [sys.executable, "-c", control, "rmi-first"], capture_output=True, text=True, timeout=300
    )
    assert r.returncode != 0 and "returned" not in r.stdout, r.stdout
    assert "MuJoCo error outside a guarded call" in r.stderr and "control error" in r.stderr, r.stderr
