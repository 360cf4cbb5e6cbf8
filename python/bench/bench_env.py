"""Wall time of reset/step through the Python bindings against the Rust environment's own time in the same calls (medians, ratios)."""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium

import rmi_gym  # noqa: F401  (registers the ids)
from rmi_gym.env import _value


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--env", default="rmi/Stack2-v0", help="registered env id")
    p.add_argument("--episodes", type=int, default=10, help="expert episodes timed")
    a = p.parse_args()
    if a.episodes < 1:
        raise SystemExit("--episodes must be at least 1")

    env = gymnasium.make(a.env).unwrapped
    rust = env._rust()
    rows: dict[str, list[float]] = {k: [] for k in ("reset", "step")}
    inside: dict[str, list[float]] = {k: [] for k in ("reset", "step")}
    decode: list[float] = []
    n_blocks = None
    for ep in range(a.episodes):
        t0 = time.perf_counter()
        obs, info = env.reset(seed=ep)
        rows["reset"].append(time.perf_counter() - t0)
        inside["reset"].append(rust.last_call_seconds)
        n_blocks = info["object_poses"].shape[0]
        for block in range(n_blocks):
            action = env.expert_action(block)
            t0 = time.perf_counter()
            obs, reward, terminated, truncated, info = env.step(action)
            rows["step"].append(time.perf_counter() - t0)
            inside["step"].append(rust.last_call_seconds)
        # The observation conversion alone (the extension gives numpy arrays; ints -> np.int64).
        raw_obs, _ = rust.reset(ep)
        t0 = time.perf_counter()
        _value(raw_obs)
        decode.append(time.perf_counter() - t0)
    env.close()

    med = statistics.median
    print(f"{a.env}: {a.episodes} expert episodes, {n_blocks} blocks, medians")
    print(f"{'call':<6} {'python (ms)':>12} {'rust env (ms)':>14} {'overhead (ms)':>14} {'ratio':>7}")
    for k in ("reset", "step"):
        py, rs = med(rows[k]), med(inside[k])
        print(f"{k:<6} {py * 1e3:12.2f} {rs * 1e3:14.2f} {(py - rs) * 1e3:14.2f} {py / rs:7.3f}")
    print(f"numpy decode of one observation: {med(decode) * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
