"""emrl's domains as Gymnasium environments (registered on ``import emrl``).

* ``emrl/BoyanChain-v0`` (``n=13``, ``time_limit``),
* ``emrl/PuddleWorld-v0`` (``noise``, ``time_limit``, ``start``),
* ``emrl/MountainCar-v0`` (``variant="rl-glue" | "gymnasium"``, ``time_limit``),
* ``emrl/RobotNav-v0`` (``map="s1" | "s2" | path``, ``target``, ``radius``, ...),
* ``emrl/Acrobot-v0`` (Gymnasium's Acrobot-v1 step for step, ``time_limit``),
* ``emrl/CartPole-v0`` (Gymnasium's CartPole-v1 step for step, ``time_limit``).

Keyword arguments are the domain's parameters, checked by emrl as ``--set`` is. The
dynamics, rewards, time limits and random streams are emrl's (Rust); the episode's
time limit is the domain's own (``truncated``), so no TimeLimit wrapper is added.
Every domain but the chain draws an RGB frame with ``render_mode="rgb_array"``.
"""

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _emrl


class EmrlEnv(gym.Env):
    """One of emrl's domains. ``EmrlEnv(name, render_mode=None, **params)``."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}
    _name = ""

    def __init__(self, name=None, render_mode=None, **params):
        name = name or self._name
        self.core = _emrl.Env(name, params)
        self.observation_space = spaces.Box(
            np.array(self.core.low, dtype=np.float64),
            np.array(self.core.high, dtype=np.float64),
            dtype=np.float64,
        )
        self.action_space = spaces.Discrete(self.core.num_actions)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: found {render_mode!r}, expected one of "
                f"{self.metadata['render_modes']} or None"
            )
        self.render_mode = render_mode

    def reset(self, *, seed=None, options=None):
        """Starts an episode; ``seed`` reseeds emrl's stream of the domain."""
        super().reset(seed=seed)
        obs = self.core.reset(seed)
        return obs, {}

    def step(self, action):
        obs, reward, terminated, truncated = self.core.step(int(action))
        return obs, reward, terminated, truncated, {}

    def render(self):
        if self.render_mode == "rgb_array":
            return self.core.render(400, 400)
        return None

    @property
    def state(self):
        """The current state (a copy)."""
        return self.core.state

    def set_state(self, state):
        """Overrides the state after a reset (as ``emrl rollout --start``)."""
        self.core.set_state([float(x) for x in state])

    @property
    def scaling_bounds(self):
        """``(low, high)``: the box emrl's agents scale by on this domain (its
        observation space, except where that is unbounded: cart-pole's velocities)."""
        return list(self.core.low), list(self.core.high)

    @property
    def emrl_domain(self):
        """``(env name, resolved parameters)``: what a saved agent records."""
        return self.core.name, self.core.params


class BoyanChainEnv(EmrlEnv):
    """Boyan's chain: states n..0, two actions, reward -3 per step (-2 from state 1)."""

    metadata = {"render_modes": [], "render_fps": 30}
    _name = "boyan-chain"

    def __init__(self, render_mode=None, **params):
        super().__init__(self._name, render_mode=render_mode, **params)


class PuddleWorldEnv(EmrlEnv):
    """Puddle World: (x, y) in [0, 1]², four moves of 0.05, two puddles."""

    _name = "puddle-world"

    def __init__(self, render_mode=None, **params):
        super().__init__(self._name, render_mode=render_mode, **params)


class MountainCarEnv(EmrlEnv):
    """Mountain Car: (x, v), three actions; ``variant="gymnasium"`` is Gymnasium's
    MountainCar-v0 step for step, ``"rl-glue"`` (default) the paper's."""

    _name = "mountain-car"

    def __init__(self, render_mode=None, **params):
        super().__init__(self._name, render_mode=render_mode, **params)


class RobotNavEnv(EmrlEnv):
    """Robot navigation on an occupancy-grid map (``map="s1" | "s2" | path``), eight
    compass moves of 1 m."""

    _name = "robot-nav"

    def __init__(self, render_mode=None, **params):
        super().__init__(self._name, render_mode=render_mode, **params)


class AcrobotEnv(EmrlEnv):
    """Acrobot: Gymnasium's Acrobot-v1 step for step (six observations, three torques;
    float64 observations). ``set_state`` takes the physical state (θ1, θ2, dθ1, dθ2),
    Gymnasium's ``env.unwrapped.state``, or an observation."""

    _name = "acrobot"

    def __init__(self, render_mode=None, **params):
        super().__init__(self._name, render_mode=render_mode, **params)


class CartPoleEnv(EmrlEnv):
    """Cart-pole: Gymnasium's CartPole-v1 step for step (reward +1 per step). The
    observation space is Gymnasium's (unbounded velocities); the agents scale by
    ``scaling_bounds`` (``docs/domains.md`` says how they were chosen)."""

    _name = "cart-pole"

    def __init__(self, render_mode=None, **params):
        super().__init__(self._name, render_mode=render_mode, **params)
        high = np.array([4.8, np.inf, 2 * 12 * 2 * np.pi / 360, np.inf])
        self.observation_space = spaces.Box(-high, high, dtype=np.float64)


ENVS = {
    "emrl/BoyanChain-v0": BoyanChainEnv,
    "emrl/PuddleWorld-v0": PuddleWorldEnv,
    "emrl/MountainCar-v0": MountainCarEnv,
    "emrl/RobotNav-v0": RobotNavEnv,
    "emrl/Acrobot-v0": AcrobotEnv,
    "emrl/CartPole-v0": CartPoleEnv,
}


def register_envs():
    """Registers emrl's domains with Gymnasium (done on ``import emrl``)."""
    for env_id, cls in ENVS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=f"{__name__}:{cls.__name__}")


def _time_limit(spec, default, params):
    steps = spec.max_episode_steps
    if steps is not None and steps != default:
        params["time_limit"] = int(steps)
    return params


def domain_of(env):
    """``(emrl env name, parameters)`` of an environment emrl can rebuild, or None:
    one of emrl's own, or Gymnasium's MountainCar-v0 (emrl's ``mountain-car`` with
    ``variant="gymnasium"``), Acrobot-v1 (``acrobot``) or CartPole-v1 (``cart-pole``),
    each step for step, with their default physics."""
    base = getattr(env, "unwrapped", env)
    if isinstance(base, EmrlEnv):
        name, params = base.emrl_domain
        return name, params
    spec = getattr(env, "spec", None)
    if spec is not None and spec.id == "Acrobot-v1":
        from gymnasium.envs.classic_control.acrobot import AcrobotEnv as GymAcrobot

        if (
            type(base) is GymAcrobot
            and base.dt == 0.2
            and base.torque_noise_max == 0
            and base.book_or_nips == "book"
        ):
            return "acrobot", _time_limit(spec, 500, {})
    if spec is not None and spec.id == "CartPole-v1":
        from gymnasium.envs.classic_control.cartpole import CartPoleEnv as GymCartPole

        if (
            type(base) is GymCartPole
            and base.kinematics_integrator == "euler"
            and not base._sutton_barto_reward
        ):
            return "cart-pole", _time_limit(spec, 500, {})
    if spec is not None and spec.id == "MountainCar-v0":
        from gymnasium.envs.classic_control.mountain_car import MountainCarEnv as GymMC

        if type(base) is GymMC and base.goal_velocity == 0:
            steps = spec.max_episode_steps
            params = {"variant": "gymnasium"}
            if steps is not None and steps != 200:
                params["time_limit"] = int(steps)
            return "mountain-car", params
    return None


def scaling_bounds(env):
    """``(low, high)``: the box an agent should scale by on ``env`` (pass it as an
    agent's ``bounds=``). For emrl's domains and the Gymnasium environments emrl
    rebuilds (MountainCar-v0, Acrobot-v1, CartPole-v1) it is emrl's domain's box
    (cart-pole: ``x`` ±2.4, ``θ`` ±12°, and the velocities ±3, ±3.5 from recorded
    trajectories, ``docs/domains.md``); for another Box with finite bounds, the Box's.
    Another Box is a ``ValueError``: choose the bounds yourself."""
    found = domain_of(env)
    if found is not None:
        core = _emrl.Env(found[0], found[1])
        return list(core.low), list(core.high)
    space = env.observation_space
    if isinstance(space, spaces.Box):
        low, high = np.asarray(space.low), np.asarray(space.high)
        if np.all(np.isfinite(low)) and np.all(np.isfinite(high)):
            from ._agents import _bounds

            return _bounds(low), _bounds(high)
    raise ValueError(
        f"scaling_bounds: emrl knows no scaling box for {env} (its observation space "
        f"{space} is unbounded or not a Box); pass bounds=(low, high) to the agent, "
        "e.g. from the range of observations seen on trajectories"
    )
