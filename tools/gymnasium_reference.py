#!/usr/bin/env python3
"""Writes the Gymnasium reference trajectories that emrl's acrobot and cart-pole are
checked against (tests/it/gymnasium_domains.rs).

    .venv/bin/python tools/gymnasium_reference.py   # gymnasium==1.4.0, numpy==2.4.6

For each of Acrobot-v1 and CartPole-v1: episodes of uniformly random actions
(numpy's default_rng(2026)) from Gymnasium's own starts (reset(seed=episode)) until
10 000 steps in all; then, for Acrobot-v1, whose random episodes never reach the
line, 20 episodes that pump energy (the torque along θ̇₂, a random action one step in
five), each ending on a terminal step. Per episode the file holds the start (`env.unwrapped.state`,
float64, printed with repr: exact), the actions, the state after every 25th step and
after the last, how the episode ended, and an FNV-1a hash over the bits of every
state of the episode, so that a difference in any bit of any step is seen.
"""

import struct
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

STEPS = 10_000
EVERY = 25
FNV_OFFSET = 0xCBF29CE484222325
FNV_PRIME = 0x100000001B3


def fnv(h, values):
    for x in values:
        for b in struct.pack("<d", float(x)):
            h = ((h ^ b) * FNV_PRIME) & 0xFFFFFFFFFFFFFFFF
    return h


def random_policy(rng, n_actions):
    return lambda state: int(rng.integers(n_actions))


def pump_policy(rng):
    def act(state):
        if rng.random() < 0.2:
            return int(rng.integers(3))
        return 2 if state[3] > 0 else 0

    return act


def record(env_id, n_actions, out, pump_episodes=0):
    env = gym.make(env_id)
    rng = np.random.default_rng(2026)
    lines = [
        f"# {env_id}, gymnasium {gym.__version__}, numpy {np.__version__}: "
        "tools/gymnasium_reference.py",
    ]
    total, episode, pumped = 0, 0, 0
    while total < STEPS or pumped < pump_episodes:
        if total < STEPS:
            policy = random_policy(rng, n_actions)
        else:
            policy = pump_policy(rng)
            pumped += 1
        env.reset(seed=episode)
        start = np.array(env.unwrapped.state, dtype=np.float64)
        actions, marks, h, t = [], [], FNV_OFFSET, 0
        while True:
            a = policy(env.unwrapped.state)
            _, reward, terminated, truncated, _ = env.step(a)
            t += 1
            actions.append(str(a))
            s = np.array(env.unwrapped.state, dtype=np.float64)
            h = fnv(h, s)
            end = terminated or truncated
            if t % EVERY == 0 or end:
                marks.append(f"at {t} " + " ".join(repr(float(x)) for x in s))
            if end:
                break
        total += t
        lines.append(f"episode {episode} start " + " ".join(repr(float(x)) for x in start))
        lines.append("actions " + "".join(actions))
        lines.extend(marks)
        how = "terminated" if terminated else "truncated"
        lines.append(f"end {t} {how} reward {reward!r} hash {h:016x}")
        episode += 1
    out.write_text("\n".join(lines) + "\n")
    print(f"{out}: {episode} episodes, {total} steps")


def main():
    root = Path(__file__).resolve().parent.parent / "tests" / "data"
    root.mkdir(parents=True, exist_ok=True)
    record("Acrobot-v1", 3, root / "gymnasium-acrobot-v1.txt", pump_episodes=20)
    record("CartPole-v1", 2, root / "gymnasium-cartpole-v1.txt")


if __name__ == "__main__":
    sys.exit(main())
