from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import gymnasium as gym

from ._emrl import Agent as Agent
from ._emrl import derive_seed as derive_seed

__version__: str

class OnlineEM(Agent):
    def __new__(
        cls, observation_space: gym.Space, action_space: gym.Space, *, seed: int = 0,
        bounds: Optional[Tuple[Sequence[float], Sequence[float]]] = None, **params: Any
    ) -> "OnlineEM": ...

class OnlineLSPI(Agent):
    def __new__(
        cls, observation_space: gym.Space, action_space: gym.Space, *, seed: int = 0,
        bounds: Optional[Tuple[Sequence[float], Sequence[float]]] = None, **params: Any
    ) -> "OnlineLSPI": ...

class LSTD(Agent):
    def __new__(
        cls, observation_space: gym.Space, action_space: gym.Space, *, seed: int = 0,
        bounds: Optional[Tuple[Sequence[float], Sequence[float]]] = None, **params: Any
    ) -> "LSTD": ...

class SarsaLambda(Agent):
    def __new__(
        cls, observation_space: gym.Space, action_space: gym.Space, *, seed: int = 0,
        bounds: Optional[Tuple[Sequence[float], Sequence[float]]] = None, **params: Any
    ) -> "SarsaLambda": ...

class ClusterRMax(Agent):
    def __new__(
        cls, observation_space: gym.Space, action_space: gym.Space, *, seed: int = 0,
        bounds: Optional[Tuple[Sequence[float], Sequence[float]]] = None, **params: Any
    ) -> "ClusterRMax": ...

def load(path: Union[str, PathLike[str]]) -> Agent: ...
def train(
    agent: Agent,
    env: gym.Env,
    episodes: int,
    seed: Optional[int] = 0,
    max_steps: Optional[int] = None,
) -> List[Dict[str, Any]]: ...
def evaluate(
    agent: Agent, env: gym.Env, episodes: int, seed: Optional[int] = 0
) -> List[Dict[str, Any]]: ...
def reproduce(
    id: str,
    trials: Optional[int] = None,
    episodes: Optional[int] = None,
    seed: Optional[int] = None,
    jobs: Optional[int] = None,
    out: Union[str, PathLike[str]] = "results",
    quick: bool = False,
) -> Dict[str, Any]: ...
def experiment_ids() -> List[str]: ...
def scaling_bounds(env: gym.Env) -> Tuple[List[float], List[float]]: ...
