"""emrl for Python: model-based reinforcement learning by on-line clustering.

The agents, domains and experiments are emrl's Rust library (``emrl._emrl``, built by
maturin); this package plugs them into Gymnasium::

    import gymnasium as gym, emrl
    env = gym.make("MountainCar-v0")
    agent = emrl.OnlineEM(env.observation_space, env.action_space, seed=0, gamma=0.99)
    history = emrl.train(agent, env, episodes=100, seed=0)

Importing ``emrl`` registers emrl's domains with Gymnasium: ``emrl/BoyanChain-v0``,
``emrl/PuddleWorld-v0``, ``emrl/MountainCar-v0``, ``emrl/RobotNav-v0``,
``emrl/Acrobot-v0``, ``emrl/CartPole-v0``.
"""

from . import _emrl
from ._agents import LSTD, Agent, ClusterRMax, OnlineEM, OnlineLSPI, SarsaLambda, load
from ._train import evaluate, train
from .envs import register_envs, scaling_bounds

__version__ = _emrl.__version__

derive_seed = _emrl.derive_seed


def reproduce(
    id,
    trials=None,
    episodes=None,
    seed=None,
    jobs=None,
    out="results",
    quick=False,
):
    """Runs the shipped experiment ``id`` (e.g. ``"fig4-puddle"``) as
    ``emrl reproduce ID`` does: the same files under ``<out>/<id>/`` (records, curves,
    ``summary.json``, plots). Returns the summary as a dict. ``trials``, ``episodes``,
    ``seed`` and ``jobs`` override the file's; ``quick`` runs its smoke scale.
    ``id="all"`` runs every figure, writes ``<out>/REPORT.md`` as ``emrl reproduce all``
    does, and returns the summaries by id.
    The GIL is released while it runs."""
    return _emrl.reproduce(
        id,
        trials=trials,
        episodes=episodes,
        seed=seed,
        jobs=jobs,
        out=str(out),
        quick=quick,
    )


def experiment_ids():
    """The ids of the shipped experiments."""
    return _emrl.experiment_ids()


register_envs()

__all__ = [
    "Agent",
    "OnlineEM",
    "OnlineLSPI",
    "LSTD",
    "SarsaLambda",
    "ClusterRMax",
    "load",
    "train",
    "evaluate",
    "reproduce",
    "experiment_ids",
    "derive_seed",
    "scaling_bounds",
]
