"""emrl's domains as Gymnasium environments."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import emrl  # noqa: F401  (registers the environments)

ENVS = [
    ("emrl/BoyanChain-v0", {"n": 13}),
    ("emrl/PuddleWorld-v0", {}),
    ("emrl/MountainCar-v0", {}),
    ("emrl/MountainCar-v0", {"variant": "gymnasium"}),
    ("emrl/RobotNav-v0", {"map": "s1"}),
    ("emrl/RobotNav-v0", {"map": "s2"}),
    ("emrl/Acrobot-v0", {}),
    ("emrl/CartPole-v0", {}),
]


@pytest.mark.parametrize("env_id,kwargs", ENVS)
def test_check_env(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    # any warning of the checker is a failure, but the one Gymnasium's own
    # CartPole-v1 gets too: its velocities are unbounded (±inf), and so are emrl's
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        if env_id == "emrl/CartPole-v0":
            warnings.filterwarnings("ignore", message=".*value is (-)?infinity")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize(
    "env_id,kwargs",
    [e for e in ENVS if e[0] != "emrl/BoyanChain-v0"],
)
def test_rgb_array_frames(env_id, kwargs):
    env = gym.make(env_id, render_mode="rgb_array", **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        if env_id == "emrl/CartPole-v0":
            warnings.filterwarnings("ignore", message=".*value is (-)?infinity")
        check_env(env.unwrapped)
    env.reset(seed=3)
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.dtype == np.uint8 and frame.shape == (400, 400, 3)
    # more than one colour: a background and the agent at least
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) >= 3


def test_registered_ids():
    for env_id in [
        "emrl/BoyanChain-v0",
        "emrl/PuddleWorld-v0",
        "emrl/MountainCar-v0",
        "emrl/RobotNav-v0",
        "emrl/Acrobot-v0",
        "emrl/CartPole-v0",
    ]:
        assert env_id in gym.registry


def test_gymnasium_mountain_car_step_for_step():
    """Gymnasium's MountainCar-v0 and emrl/MountainCar-v0 (variant="gymnasium") from
    the same start give the same states, rewards and flags on every step."""
    rng = np.random.default_rng(0)
    for episode in range(5):
        ours = gym.make("emrl/MountainCar-v0", variant="gymnasium")
        theirs = gym.make("MountainCar-v0")
        obs_t, _ = theirs.reset(seed=episode)
        ours.reset(seed=episode)
        start = np.array(theirs.unwrapped.state, dtype=np.float64)
        ours.unwrapped.set_state(start)
        assert np.array_equal(ours.unwrapped.state, start)
        steps = 0
        while True:
            a = int(rng.integers(3)) if episode < 4 else 2 if steps % 60 < 30 else 0
            obs_o, r_o, term_o, trunc_o, _ = ours.step(a)
            obs_t, r_t, term_t, trunc_t, _ = theirs.step(a)
            steps += 1
            # Gymnasium keeps the state in float64 and returns it as float32
            assert np.array_equal(
                obs_o, np.asarray(theirs.unwrapped.state, dtype=np.float64)
            ), (episode, steps)
            assert np.array_equal(obs_o.astype(np.float32), obs_t)
            assert (r_o, term_o, trunc_o) == (r_t, term_t, trunc_t), (episode, steps)
            if term_t or trunc_t:
                break
        assert steps <= 200


@pytest.mark.parametrize(
    "ours_id,theirs_id,n_actions",
    [("emrl/Acrobot-v0", "Acrobot-v1", 3), ("emrl/CartPole-v0", "CartPole-v1", 2)],
)
def test_gymnasium_classic_control_step_for_step(ours_id, theirs_id, n_actions):
    """Gymnasium's Acrobot-v1 / CartPole-v1 and emrl's from the same start: the same
    states in every bit, rewards and flags on every one of 10 000 random-action steps
    (and, for Acrobot, whose random episodes never end, 10 episodes that pump energy
    and end on the line)."""
    rng = np.random.default_rng(1)
    ours, theirs = gym.make(ours_id), gym.make(theirs_id)
    steps, episode, ends = 0, 0, 0
    pump = 0
    while steps < 10_000 or (n_actions == 3 and pump < 10):
        pumping = steps >= 10_000
        pump += pumping
        theirs.reset(seed=episode)
        ours.reset(seed=episode)
        start = np.array(theirs.unwrapped.state, dtype=np.float64)
        ours.unwrapped.set_state(start)
        while True:
            s = theirs.unwrapped.state
            if pumping and rng.random() > 0.2:
                a = 2 if s[3] > 0 else 0
            else:
                a = int(rng.integers(n_actions))
            obs_o, r_o, term_o, trunc_o, _ = ours.step(a)
            obs_t, r_t, term_t, trunc_t, _ = theirs.step(a)
            steps += 1
            key = (episode, steps)
            t = np.asarray(theirs.unwrapped.state, dtype=np.float64)
            if n_actions == 3:
                # emrl's observation: cos/sin of the float64 angles, not rounded
                t = np.array([np.cos(t[0]), np.sin(t[0]), np.cos(t[1]), np.sin(t[1]), t[2], t[3]])
            assert np.array_equal(obs_o, t), key
            assert np.array_equal(obs_o.astype(np.float32), obs_t), key
            assert (r_o, term_o, trunc_o) == (r_t, term_t, trunc_t), key
            if term_t or trunc_t:
                ends += term_t
                break
        episode += 1
    assert ends >= 10


def test_domain_parameters_are_checked():
    with pytest.raises(ValueError, match="unknown key 'nn'"):
        gym.make("emrl/BoyanChain-v0", nn=13)
    with pytest.raises(ValueError, match="variant"):
        gym.make("emrl/MountainCar-v0", variant="gym")
    with pytest.raises(ValueError, match="nonexistent"):
        gym.make("emrl/RobotNav-v0", map="/nonexistent/m.yaml")
    env = gym.make("emrl/PuddleWorld-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="out of range"):
        env.step(4)
    with pytest.raises(ValueError, match="out of range"):
        env.step(-1)
