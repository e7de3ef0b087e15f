"""OnlineEM driven by emrl.train learns far beyond a random policy.

Thresholds from 10 trials each (docs/python.md): on Gymnasium's MountainCar-v0 with
the defaults, 300 episodes, every trial reached the goal in 51-100 of the last 100
episodes, mean return -119 to -176 (a random policy: none in 200 steps); on emrl/PuddleWorld-v0 with the
defaults, 150 episodes, every trial reached the goal in 17-20 of the last 20, with a
mean return of -23 to -271 over them (a random policy: about -4000).
"""

import numpy as np
import gymnasium as gym
import pytest

import emrl


def random_returns(env, episodes, seed):
    env.action_space.seed(seed)
    out = []
    env.reset(seed=seed)
    for _ in range(episodes):
        env.reset()
        ret, goal = 0.0, False
        while True:
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            ret += r
            if term or trunc:
                goal = term
                break
        out.append((ret, goal))
    return out


@pytest.mark.parametrize("seed", [0, 3])
def test_online_em_learns_gymnasium_mountain_car(seed):
    env = gym.make("MountainCar-v0")
    rnd = random_returns(env, 50, seed)
    assert sum(g for _, g in rnd) <= 2 and np.mean([r for r, _ in rnd]) < -198
    agent = emrl.OnlineEM(env.observation_space, env.action_space, seed=seed)
    h = emrl.train(agent, env, episodes=300, seed=seed)
    last = h[-100:]
    goals = sum(e["terminated"] for e in last)
    mean = np.mean([e["return"] for e in last])
    assert goals >= 20, (goals, mean)
    assert mean > -195, mean


@pytest.mark.parametrize("seed", [0, 2, 6])
def test_online_em_learns_puddle_world(seed):
    env = gym.make("emrl/PuddleWorld-v0")
    rnd = np.mean([r for r, _ in random_returns(env, 20, seed)])
    assert rnd < -1000, rnd
    agent = emrl.OnlineEM(env.observation_space, env.action_space, seed=seed)
    h = emrl.train(agent, env, episodes=150, seed=seed)
    last = h[-20:]
    assert sum(e["terminated"] for e in last) >= 15
    mean = np.mean([e["return"] for e in last])
    assert mean > -400, mean
    assert mean > rnd + 700
