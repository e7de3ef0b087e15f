"""Python call overhead of emrl's agents, and emrl.train's speed on MountainCar-v0.

    python python/benchmarks/overhead.py [--steps N]

1. Overhead per step: the same agent (a Sarsa(λ) agent with one tiling of one tile,
   whose own step costs ~100 ns) driven by a trivial environment -- a fixed
   observation, no Python environment at all -- through ``agent.step`` from Python,
   against the Rust agent's own cost per step (measured in Rust by the same calls
   through ``emrl._emrl``'s ``bench_agent_steps``). The difference is the binding's
   cost per call (argument conversion, numpy read, the call itself).
2. ``emrl.train`` on Gymnasium's MountainCar-v0 with OnlineEM and SarsaLambda, against
   the same loop with a random agent (``env.action_space.sample()``): steps per second.
"""

import argparse
import time

import gymnasium as gym
import numpy as np

import emrl
from emrl import _emrl


def per_step_python(agent, obs, n):
    step = agent.step
    agent.begin_episode(obs)
    t = time.perf_counter()
    for _ in range(n):
        step(-1.0, obs)
    return (time.perf_counter() - t) / n


def random_loop(env, steps):
    env.reset(seed=0)
    sample = env.action_space.sample
    done = 0
    t = time.perf_counter()
    while done < steps:
        _, _, term, trunc, _ = env.step(sample())
        done += 1
        if term or trunc:
            env.reset()
    return done / (time.perf_counter() - t)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--episodes", type=int, default=30)
    args = ap.parse_args()
    n = args.steps

    box = gym.spaces.Box(np.zeros(2), np.ones(2), dtype=np.float64)
    acts = gym.spaces.Discrete(3)
    obs64 = np.array([0.3, 0.6])
    print(f"# per-step overhead, {n} steps, fixed observation")
    for label, make in [
        ("sarsa-lambda (1 tiling x 1 tile)", lambda: emrl.SarsaLambda(
            box, acts, seed=0, tiles={"tilings": 1, "tiles": [1, 1]}, epsilon={"initial": 0.0, "decay": 1.0, "min": 0.0})),
        ("sarsa-lambda (default tiles)", lambda: emrl.SarsaLambda(box, acts, seed=0)),
    ]:
        rust = _emrl.bench_agent_steps(make(), list(obs64), n)
        for what, obs in [("float64 array", obs64), ("float32 array", obs64.astype(np.float32)),
                          ("list", [0.3, 0.6])]:
            best = min(per_step_python(make(), obs, n) for _ in range(3))
            print(f"{label:36s} {what:14s} python {best * 1e6:7.3f} us/step, "
                  f"rust {rust * 1e6:7.3f} us/step, overhead {(best - rust) * 1e6:6.3f} us")

    print(f"\n# MountainCar-v0 (Gymnasium), {args.episodes} episodes of emrl.train vs a random loop")
    env = gym.make("MountainCar-v0")
    rnd = random_loop(env, 50_000)
    print(f"random agent loop           {rnd:10.0f} steps/s")
    for label, cls in [("SarsaLambda", emrl.SarsaLambda), ("OnlineEM", emrl.OnlineEM)]:
        agent = cls(env.observation_space, env.action_space, seed=0)
        t = time.perf_counter()
        h = emrl.train(agent, env, episodes=args.episodes, seed=0)
        dt = time.perf_counter() - t
        steps = sum(e["steps"] for e in h)
        print(f"emrl.train {label:16s} {steps / dt:10.0f} steps/s ({steps} steps in {dt:.2f} s)")


if __name__ == "__main__":
    main()
