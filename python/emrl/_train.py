"""Training and evaluation loops over Gymnasium environments."""

from . import _emrl
from .envs import domain_of


def train(agent, env, episodes, seed=0, max_steps=None):
    """Trains ``agent`` on the Gymnasium environment ``env`` for ``episodes`` episodes
    and returns one dict per episode: ``return``, ``steps``, ``terminated``.

    The environment is reset with ``seed=derive_seed(seed, ["train", "env"])`` at the
    first episode and continues its stream after (``seed=None``: not reseeded), as
    ``emrl train --seed`` does; with an agent built with the same ``seed`` on one of
    emrl's environments the result is the CLI's, bit for bit. ``max_steps`` truncates
    longer episodes (default: the environment's own limit). Records the domain for
    ``agent.save`` when emrl can rebuild it (emrl's environments, Gymnasium's
    MountainCar-v0, Acrobot-v1 and CartPole-v1)."""
    if int(episodes) < 1:
        raise ValueError(f"episodes: found {episodes}, expected at least 1")
    dom = domain_of(env)
    if dom is None:
        agent.set_domain(None)
    else:
        agent.set_domain(dom[0], dom[1])
    env_seed = None if seed is None else _emrl.derive_seed(int(seed), ["train", "env"])
    history = []
    step = agent.step
    env_step = env.step
    for ep in range(int(episodes)):
        obs, _ = env.reset(seed=env_seed if ep == 0 else None)
        action = agent.begin_episode(obs)
        ret = 0.0
        steps = 0
        while True:
            obs, reward, terminated, truncated, _ = env_step(action)
            ret += reward
            steps += 1
            if max_steps is not None and steps >= max_steps:
                truncated = True
            if terminated or truncated:
                agent.end_episode(reward, bool(terminated), obs)
                break
            action = step(reward, obs)
        history.append(
            {"return": float(ret), "steps": steps, "terminated": bool(terminated)}
        )
    agent.record_training(int(episodes), 0 if seed is None else int(seed))
    return history


def evaluate(agent, env, episodes, seed=0):
    """Runs the greedy policy of ``agent`` (no learning) for ``episodes`` episodes;
    one dict per episode as ``train``. The environment is reset with
    ``seed=derive_seed(seed, ["evaluate", "env"])`` at the first episode, as
    ``emrl evaluate --seed`` does."""
    env_seed = None if seed is None else _emrl.derive_seed(int(seed), ["evaluate", "env"])
    history = []
    for ep in range(int(episodes)):
        obs, _ = env.reset(seed=env_seed if ep == 0 else None)
        ret, steps = 0.0, 0
        while True:
            obs, reward, terminated, truncated, _ = env.step(agent.greedy_action(obs))
            ret += reward
            steps += 1
            if terminated or truncated:
                break
        history.append(
            {"return": float(ret), "steps": steps, "terminated": bool(terminated)}
        )
    return history
