"""The agents: emrl's Rust agents built from Gymnasium spaces."""

import numpy as np

from . import _emrl

Agent = _emrl.Agent


def _spaces(observation_space, action_space, bounds=None):
    """(low, high, num_actions) of a Box observation space and a Discrete action space;
    ``bounds=(low, high)`` replaces the Box's bounds as the box the agent scales by."""
    from gymnasium import spaces

    if not isinstance(observation_space, spaces.Box):
        raise TypeError(
            f"observation_space: found {type(observation_space).__name__}, "
            "expected gymnasium.spaces.Box (a vector of numbers)"
        )
    if len(observation_space.shape) != 1:
        raise ValueError(
            f"observation_space: found a Box of shape {observation_space.shape}, "
            "expected a flat Box of shape (d,) (flatten it, e.g. with "
            "gymnasium.wrappers.FlattenObservation)"
        )
    if not isinstance(action_space, spaces.Discrete):
        raise TypeError(
            f"action_space: found {type(action_space).__name__}, "
            "expected gymnasium.spaces.Discrete"
        )
    if int(action_space.start) != 0:
        raise ValueError(
            f"action_space: found Discrete(start={int(action_space.start)}), "
            "expected actions numbered from 0"
        )
    n = int(action_space.n)
    d = observation_space.shape[0]
    if bounds is not None:
        try:
            low, high = bounds
        except (TypeError, ValueError):
            raise ValueError(
                "bounds: expected a pair (low, high) of sequences of "
                f"{d} numbers, found {bounds!r}"
            ) from None
        low, high = _bounds(low), _bounds(high)
        for name, b in (("low", low), ("high", high)):
            if len(b) != d:
                raise ValueError(
                    f"bounds: {name} has {len(b)} numbers, the observation space {d}"
                )
        bad = _first_unbounded(low, high)
        if bad is not None:
            raise ValueError(f"bounds: dimension {bad} is not finite; all must be")
        return low, high, n
    low, high = _bounds(observation_space.low), _bounds(observation_space.high)
    bad = _first_unbounded(low, high)
    if bad is not None:
        raise ValueError(
            f"observation_space: dimension {bad} is unbounded "
            f"({low[bad]} .. {high[bad]}); pass bounds=(low, high), the box the "
            "agent scales its features by (an observation may leave it), e.g. "
            "bounds=emrl.scaling_bounds(env), which knows emrl's domains and "
            "Gymnasium's CartPole-v1"
        )
    return low, high, n


def _first_unbounded(low, high):
    """The first dimension whose low or high bound is not finite, or None."""
    for i, (lo, hi) in enumerate(zip(low, high)):
        if not (np.isfinite(lo) and np.isfinite(hi)):
            return i
    return None


def _bounds(a):
    """Box bounds as float64. A float32 (float16) bound is read as the shortest decimal
    that rounds to it -- Gymnasium's MountainCar-v0 bound -1.2 is float32 -1.2000000477,
    and becomes -1.2 again -- so the agent scales exactly as on the Rust domain."""
    a = np.asarray(a)
    if a.dtype in (np.float32, np.float16):
        return [float(str(x)) if np.isfinite(x) else float(x) for x in a]
    return np.asarray(a, dtype=np.float64).tolist()


class _Method(Agent):
    __slots__ = ()
    _method = ""

    def __new__(cls, observation_space, action_space, *, seed=0, bounds=None, **params):
        low, high, n = _spaces(observation_space, action_space, bounds)
        return super().__new__(cls, cls._method, low, high, n, seed, params)

    def __init__(self, *args, **kwargs):
        pass


class OnlineEM(_Method):
    """The paper's agent: on-line EM clustering of state-action pairs, a semi-MDP over
    the clusters and a least-squares value function (``online-em``).

    ``OnlineEM(observation_space, action_space, seed=0, **params)``: the parameters
    are those of an experiment file's ``[methods.params]`` for ``online-em``
    (``preset="paper"``, ``gamma``, ``k_min``, ``sigma0``, ``solver``, ...; see
    docs/method.md), checked by emrl with the same messages. The Box's bounds scale
    the clustering (Σ₀) as the Rust domains' bounds do; for a Box with unbounded
    dimensions pass ``bounds=(low, high)`` (every agent takes it), e.g.
    ``bounds=emrl.scaling_bounds(env)``."""

    __slots__ = ()
    _method = "online-em"


class OnlineLSPI(_Method):
    """Online LSPI over a Gaussian RBF grid (``online-lspi``); parameters as an
    experiment file's (``rbf={"counts": [...], "width": ...}``, ``gamma``, ``epsilon``...)."""

    __slots__ = ()
    _method = "online-lspi"


class LSTD(_Method):
    """LSTD(0) policy evaluation over a Gaussian RBF grid (``lstd``) of the uniformly
    random policy: the agent draws the actions itself and ``q_values`` gives the one
    value ``V(obs)``. Parameters: ``rbf``, ``gamma``, ``ridge``, ``solve_every``."""

    __slots__ = ()
    _method = "lstd"


class SarsaLambda(_Method):
    """Sarsa(λ) with replacing traces over a tile coding (``sarsa-lambda``);
    parameters: ``tiles``, ``alpha``, ``lambda``, ``gamma``, ``epsilon``..."""

    __slots__ = ()
    _method = "sarsa-lambda"


class ClusterRMax(_Method):
    """A planner over on-line state clusters (``cluster-rmax``, beyond the paper): a
    per-(cluster, action) model of reward, termination and mean displacement, R-MAX
    optimism for pairs not yet known, and a value iteration over the clusters kept
    within ``tolerance`` after every step; parameters ``width``, ``known``,
    ``act_width``, ``gamma``, ``r_max``, ``tolerance``... (docs/method.md §7)."""

    __slots__ = ()
    _method = "cluster-rmax"


def load(path):
    """Loads a saved agent (``emrl train --save`` or ``Agent.save``): a read-only
    ``emrl.Agent`` acting greedily, whose Q values equal the trained agent's."""
    return _emrl.load(str(path))
