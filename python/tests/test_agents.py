"""The agents from Python: the loop, errors, saving."""

import json
import math
import subprocess

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import emrl

BOX2 = spaces.Box(np.array([0.0, 0.0]), np.array([1.0, 1.0]), dtype=np.float64)
CLASSES = [emrl.OnlineEM, emrl.OnlineLSPI, emrl.SarsaLambda, emrl.ClusterRMax]


@pytest.mark.parametrize("cls", CLASSES + [emrl.LSTD])
def test_loop_and_q_values(cls):
    env = gym.make("emrl/PuddleWorld-v0")
    agent = cls(env.observation_space, env.action_space, seed=1)
    assert isinstance(agent, emrl.Agent) and isinstance(agent, cls)
    obs, _ = env.reset(seed=0)
    a = agent.begin_episode(obs)
    assert isinstance(a, int) and 0 <= a < 4
    for _ in range(20):
        obs, r, term, trunc, _ = env.step(a)
        a = agent.step(r, obs)
        assert 0 <= a < 4
    agent.end_episode(-1.0, False, obs)
    q = agent.q_values(obs)
    assert isinstance(q, np.ndarray) and q.dtype == np.float64
    assert q.shape == ((1,) if cls is emrl.LSTD else (4,))
    assert np.isfinite(q).all()
    # a list and a float32 array work too
    assert np.array_equal(agent.q_values(list(obs)), q)
    assert agent.q_values(obs.astype(np.float32)).shape == q.shape


def test_same_seed_same_run():
    def run(seed):
        env = gym.make("emrl/PuddleWorld-v0")
        agent = emrl.OnlineEM(env.observation_space, env.action_space, seed=seed)
        h = emrl.train(agent, env, episodes=3, seed=seed)
        return [e["return"] for e in h], agent.q_values([0.3, 0.4]).tolist()

    assert run(4) == run(4)
    assert run(4) != run(5)


def test_history_records():
    env = gym.make("emrl/MountainCar-v0", variant="gymnasium")
    agent = emrl.SarsaLambda(env.observation_space, env.action_space, seed=0)
    h = emrl.train(agent, env, episodes=2, seed=0)
    assert len(h) == 2 and set(h[0]) == {"return", "steps", "terminated"}
    assert h[0]["steps"] <= 200 and h[0]["return"] == -h[0]["steps"]
    assert agent.episodes == 2


# --- bad input -------------------------------------------------------------------


def test_wrong_space_types():
    with pytest.raises(TypeError, match="expected gymnasium.spaces.Box"):
        emrl.OnlineEM(spaces.Discrete(5), spaces.Discrete(2))
    with pytest.raises(TypeError, match="expected gymnasium.spaces.Discrete"):
        emrl.OnlineEM(BOX2, spaces.Box(-1.0, 1.0, shape=(1,)))
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        emrl.OnlineEM(spaces.Box(0.0, 1.0, shape=(2, 2)), spaces.Discrete(2))
    with pytest.raises(ValueError, match="numbered from 0"):
        emrl.OnlineEM(BOX2, spaces.Discrete(3, start=1))
    # unbounded boxes: the agents scale by the bounds, so they must be given
    with pytest.raises(ValueError, match=r"dimension 0 is unbounded .*bounds="):
        emrl.OnlineEM(spaces.Box(-np.inf, np.inf, shape=(2,)), spaces.Discrete(2))
    # bounds given: the Rust check still refuses an empty box
    with pytest.raises(ValueError, match="finite bounds"):
        emrl.OnlineEM(BOX2, spaces.Discrete(2), bounds=([0, 0], [1, 0]))
    with pytest.raises(ValueError, match="1 to 16 state dimensions"):
        emrl.OnlineEM(spaces.Box(0.0, 1.0, shape=(17,)), spaces.Discrete(2))


def test_unknown_and_bad_parameters():
    with pytest.raises(ValueError, match="unknown field `gama`"):
        emrl.OnlineEM(BOX2, spaces.Discrete(2), gama=0.9)
    with pytest.raises(ValueError, match="gamma"):
        emrl.OnlineEM(BOX2, spaces.Discrete(2), gamma=1.5)
    with pytest.raises(ValueError, match="online-lspi"):
        emrl.OnlineLSPI(BOX2, spaces.Discrete(2), epsilonn=0.1)
    with pytest.raises(ValueError, match="sarsa-lambda"):
        emrl.SarsaLambda(BOX2, spaces.Discrete(2), alpha="fast")
    with pytest.raises(ValueError, match="preset"):
        emrl.OnlineEM(BOX2, spaces.Discrete(2), preset="fancy")
    with pytest.raises(TypeError, match="expected a bool, int, float, str"):
        emrl.OnlineEM(BOX2, spaces.Discrete(2), gamma=None)
    # nested tables and numpy scalars are parameters too
    emrl.OnlineLSPI(BOX2, spaces.Discrete(2), rbf={"counts": [4, 4]}, gamma=np.float64(0.9))


def test_bad_observations():
    agent = emrl.OnlineEM(BOX2, spaces.Discrete(2), seed=0)
    with pytest.raises(ValueError, match="observation has 3 dimensions, the agent expects 2"):
        agent.begin_episode(np.zeros(3))
    with pytest.raises(ValueError, match="non-finite observation"):
        agent.begin_episode(np.array([0.5, np.nan]))
    with pytest.raises(ValueError, match=r"shape \[2, 1\]"):
        agent.begin_episode(np.zeros((2, 1)))
    with pytest.raises(TypeError, match="expected a numpy array or a sequence"):
        agent.begin_episode(None)
    with pytest.raises(TypeError, match="found a str"):
        agent.begin_episode("ab")
    with pytest.raises(RuntimeError, match="call begin_episode first"):
        emrl.OnlineEM(BOX2, spaces.Discrete(2)).step(0.0, [0.5, 0.5])
    agent.begin_episode([0.1, 0.2])
    with pytest.raises(ValueError, match="non-finite reward"):
        agent.step(math.inf, [0.1, 0.2])
    with pytest.raises(ValueError, match="non-finite observation"):
        agent.q_values([np.nan, 0.0])
    with pytest.raises(ValueError, match="observation has 1 dimensions"):
        agent.q_values([0.0])


def test_foreign_env_cannot_be_saved(tmp_path):
    # CartPole-v1 with the Sutton-Barto rewards: not a domain emrl rebuilds
    env = gym.make("CartPole-v1", sutton_barto_reward=True)
    assert emrl.envs.domain_of(env) is None
    box = spaces.Box(-np.ones(4), np.ones(4), dtype=np.float64)
    agent = emrl.SarsaLambda(box, env.action_space, seed=0)
    obs, _ = env.reset(seed=0)
    agent.begin_episode(np.clip(obs, -1, 1))
    with pytest.raises(ValueError, match="cannot save"):
        agent.save(tmp_path / "a.json")
    assert not (tmp_path / "a.json").exists()


# --- saving -----------------------------------------------------------------------


def evaluate_cli(cli, path, episodes=5, seed=7):
    out = subprocess.run(
        cli + ["evaluate", "--agent", str(path), "--episodes", str(episodes), "--seed", str(seed)],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out)


def test_python_save_cli_evaluate(tmp_path, emrl_cli):
    env = gym.make("emrl/PuddleWorld-v0")
    agent = emrl.OnlineEM(env.observation_space, env.action_space, seed=0)
    emrl.train(agent, env, episodes=5, seed=0)
    path = tmp_path / "a.json"
    agent.save(path)
    back = emrl.load(path)
    assert back.method == "online-em" and back.read_only
    for s in np.random.default_rng(0).random((50, 2)):
        assert np.array_equal(back.q_values(s), agent.q_values(s))
    cli = evaluate_cli(emrl_cli, path)
    py = emrl.evaluate(back, gym.make("emrl/PuddleWorld-v0"), episodes=5, seed=7)
    assert cli["method"] == "online-em" and cli["env"] == "puddle-world"
    assert math.isclose(cli["mean_return"], np.mean([e["return"] for e in py]), rel_tol=0, abs_tol=1e-9)


@pytest.mark.parametrize(
    "method,cls,env_name,env_id,kwargs",
    [
        ("online-em", emrl.OnlineEM, "puddle-world", "emrl/PuddleWorld-v0", {}),
        ("sarsa-lambda", emrl.SarsaLambda, "mountain-car", "emrl/MountainCar-v0", {}),
        ("online-lspi", emrl.OnlineLSPI, "puddle-world", "emrl/PuddleWorld-v0", {}),
        ("cluster-rmax", emrl.ClusterRMax, "mountain-car", "emrl/MountainCar-v0", {}),
    ],
)
def test_cli_train_equals_python_train(tmp_path, emrl_cli, method, cls, env_name, env_id, kwargs):
    """`emrl train --seed S` and emrl.train with seed S on the same environment give
    the same agent: the two files' states are equal, number for number."""
    cli_path = tmp_path / "cli.json"
    subprocess.run(
        emrl_cli
        + ["train", "--env", env_name, "--method", method, "--episodes", "3", "--seed", "11",
           "--save", str(cli_path)],
        check=True,
        capture_output=True,
    )
    env = gym.make(env_id, **kwargs)
    agent = cls(env.observation_space, env.action_space, seed=11)
    emrl.train(agent, env, episodes=3, seed=11)
    py_path = tmp_path / "py.json"
    agent.save(py_path)
    a, b = json.loads(cli_path.read_text()), json.loads(py_path.read_text())
    assert a["state"] == b["state"]
    assert a["params"] == b["params"] and a["domain"] == b["domain"]
    assert a["training"] == b["training"]
    # and the CLI's file loads in Python with the same Q values
    cli_agent = emrl.load(cli_path)
    for s in np.random.default_rng(1).random((20, 2)):
        s = env.observation_space.low + s * (env.observation_space.high - env.observation_space.low)
        assert np.array_equal(cli_agent.q_values(s), agent.q_values(s))


def test_gymnasium_mountain_car_saves_as_emrl_domain(tmp_path, emrl_cli):
    env = gym.make("MountainCar-v0")
    agent = emrl.OnlineEM(env.observation_space, env.action_space, seed=0)
    emrl.train(agent, env, episodes=2, seed=0)
    assert agent.domain == ("mountain-car", {"variant": "gymnasium"})
    agent.save(tmp_path / "mc.json")
    cli = evaluate_cli(emrl_cli, tmp_path / "mc.json", episodes=2)
    assert cli["env"] == "mountain-car"


def test_unbounded_box_needs_bounds_and_cart_pole_saves_as_emrl_domain(tmp_path, emrl_cli):
    env = gym.make("CartPole-v1")
    with pytest.raises(ValueError, match=r"dimension 1 is unbounded .*bounds=\(low, high\)"):
        emrl.OnlineEM(env.observation_space, env.action_space)
    with pytest.raises(ValueError, match="bounds: low has 3 numbers"):
        emrl.OnlineEM(env.observation_space, env.action_space, bounds=([0] * 3, [1] * 4))
    with pytest.raises(ValueError, match="dimension 2 is not finite"):
        emrl.OnlineEM(
            env.observation_space, env.action_space, bounds=([0] * 4, [1, 1, np.inf, 1])
        )
    bounds = emrl.scaling_bounds(env)
    assert bounds == emrl.scaling_bounds(gym.make("emrl/CartPole-v0"))
    assert bounds[1][1] == 3.0 and bounds[1][3] == 3.5
    agent = emrl.SarsaLambda(env.observation_space, env.action_space, seed=0, bounds=bounds)
    history = emrl.train(agent, env, episodes=3, seed=0)
    assert len(history) == 3 and all(h["return"] >= 1 for h in history)
    assert agent.domain == ("cart-pole", {"time_limit": 500})
    agent.save(tmp_path / "cp.json")
    cli = evaluate_cli(emrl_cli, tmp_path / "cp.json", episodes=2)
    assert cli["env"] == "cart-pole"
    with pytest.raises(ValueError, match="knows no scaling box"):
        emrl.scaling_bounds(gym.make("CartPole-v1", sutton_barto_reward=True))


def test_rmax_optimism_must_cover_cart_poles_rewards():
    env = gym.make("emrl/CartPole-v0")
    bounds = emrl.scaling_bounds(env)
    agent = emrl.ClusterRMax(env.observation_space, env.action_space, bounds=bounds)
    with pytest.raises(ValueError, match="set r_max = 1"):
        emrl.train(agent, env, episodes=1)
    agent = emrl.ClusterRMax(env.observation_space, env.action_space, bounds=bounds, r_max=1)
    assert len(emrl.train(agent, env, episodes=2)) == 2


def test_lstd_saves_with_its_policy(tmp_path, emrl_cli):
    env = gym.make("emrl/BoyanChain-v0", n=13)
    agent = emrl.LSTD(env.observation_space, env.action_space, seed=0, rbf={"counts": [4]})
    h = emrl.train(agent, env, episodes=20, seed=0)
    assert all(e["terminated"] for e in h)
    agent.save(tmp_path / "lstd.json")
    saved = json.loads((tmp_path / "lstd.json").read_text())
    assert saved["policy"] == "uniform-random" and saved["method"] == "lstd"
    evaluate_cli(emrl_cli, tmp_path / "lstd.json", episodes=2)
    # V(13) of the random policy is about -24 (Boyan's chain, n = 13)
    v = emrl.load(tmp_path / "lstd.json").q_values([13.0])[0]
    assert -40 < v < -10


def test_load_errors(tmp_path):
    with pytest.raises(OSError, match="cannot read"):
        emrl.load(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text('{"format": "other"}')
    with pytest.raises(ValueError, match="field 'format'"):
        emrl.load(tmp_path / "bad.json")
