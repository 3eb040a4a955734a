"""Gymnasium environments whose dynamics are an OSWM given a context.

:class:`WorldModelEnv` is a ``gymnasium.Env`` that steps the engine (one query a step,
the context encoded once); :class:`WorldModelVectorEnv` steps ``num_envs`` copies in one
batched engine call and follows gymnasium's vector API with the next-step autoreset of
``SyncVectorEnv``, so it equals ``SyncVectorEnv`` over the same single environments.
:func:`collect_context` gathers a context from a real gymnasium environment with one of
the paper's context strategies (Table 3).

The real environment's spaces give the learned one its spaces. The model predicts next
state and reward; whether an episode ends is the real environment's rule, which the
model does not learn (the paper's protocol): pass it as ``termination``.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Optional, Union

import copy

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector.utils import batch_space

from . import Context, ContextEnsemble, Model

__all__ = ["ContextData", "collect_context", "WorldModelEnv", "WorldModelVectorEnv", "STRATEGIES"]

#: The context strategies of the paper's Table 3.
STRATEGIES = ("random", "repeat", "expert", "p-expert", "mixture")

Termination = Callable[[np.ndarray], bool]
StartStates = Union[None, np.ndarray, Callable[[np.random.Generator], np.ndarray]]


class ContextData(NamedTuple):
    """Transitions collected from a real environment, in :class:`oswm.Context`'s
    argument order (``oswm.Context(model, *data)`` encodes them)."""

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    rewards: np.ndarray
    episode_starts: np.ndarray
    discrete: Optional[int]


def _action_features(space: spaces.Space, action) -> np.ndarray:
    """An action of ``space`` as the engine's action features."""
    if isinstance(space, spaces.Discrete):
        return np.array([int(action) - int(space.start)], dtype=np.float32)
    return np.asarray(action, dtype=np.float32).reshape(-1)


def collect_context(
    env: gymnasium.Env,
    n: int = 1000,
    strategy: str = "random",
    policy: Optional[Callable[[np.ndarray], Any]] = None,
    seed: int = 0,
    max_episode_steps: Optional[int] = None,
    steps_past_end: int = 0,
) -> ContextData:
    """Rolls ``env`` for ``n`` transitions.

    ``strategy``: ``random`` (uniform actions), ``repeat`` (a random action held 3 steps),
    ``expert`` (``policy(obs)``), ``p-expert`` (each step the expert or random, 50/50),
    ``mixture`` (thirds: random, p-expert, expert). Episodes end when the environment
    terminates or truncates, or after ``max_episode_steps``; ``steps_past_end`` more
    steps are taken before the reset (the reference keeps stepping CartPole-v0 4 steps
    past its end, so its contexts show states beyond the thresholds).
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy: unknown {strategy!r} (one of {', '.join(STRATEGIES)})")
    if strategy not in ("random", "repeat") and policy is None:
        raise ValueError(f"strategy {strategy!r} needs a policy (an expert: obs -> action)")
    if n < 1:
        raise ValueError(f"n: expected a positive number of transitions, got {n}")
    space = env.action_space
    if not isinstance(space, (spaces.Discrete, spaces.Box)):
        raise ValueError(f"action space: expected Discrete or Box, got {space}")
    rng = np.random.default_rng(seed)
    space.seed(seed)
    obs, _ = env.reset(seed=seed)
    rows: dict = {"s": [], "a": [], "ns": [], "r": [], "start": []}
    t, past, held, hold_left = 0, None, None, 0
    for i in range(n):
        phase = strategy
        if strategy == "mixture":
            phase = ("random", "p-expert", "expert")[min(3 * i // n, 2)]
        if t == 0:
            hold_left = 0
        if phase == "random":
            action = space.sample()
        elif phase == "repeat":
            if hold_left == 0:
                held, hold_left = space.sample(), 3
            hold_left -= 1
            action = held
        elif phase == "expert" or rng.random() < 0.5:
            action = policy(obs)
        else:
            action = space.sample()
        next_obs, reward, terminated, truncated, _ = env.step(action)
        rows["s"].append(np.asarray(obs, dtype=np.float32).reshape(-1))
        rows["a"].append(_action_features(space, action))
        rows["ns"].append(np.asarray(next_obs, dtype=np.float32).reshape(-1))
        rows["r"].append(float(reward))
        rows["start"].append(t == 0)
        t += 1
        cut = max_episode_steps is not None and t >= max_episode_steps
        if past is None and (terminated or truncated or cut):
            past = 0
        elif past is not None:
            past += 1
        if past is not None and past >= steps_past_end:
            obs, _ = env.reset()
            t, past = 0, None
        else:
            obs = next_obs
    return ContextData(
        np.stack(rows["s"]),
        np.stack(rows["a"]),
        np.stack(rows["ns"]),
        np.asarray(rows["r"], dtype=np.float32),
        np.asarray(rows["start"], dtype=bool),
        int(space.n) if isinstance(space, spaces.Discrete) else None,
    )


class _Dynamics:
    """What the single and the vector environment share: the context, the spaces, the
    termination rule, the start states, and a batched step."""

    def __init__(
        self,
        model: Model,
        context,
        observation_space: spaces.Box,
        action_space: spaces.Space,
        termination: Optional[Termination],
        start_states: StartStates,
        max_episode_steps: Optional[int],
        uncertainty_penalty: float,
    ):
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(f"observation space: expected a one-dimensional Box, got {observation_space}")
        if not isinstance(action_space, (spaces.Discrete, spaces.Box)):
            raise ValueError(f"action space: expected Discrete or Box, got {action_space}")
        if isinstance(context, ContextData):
            context = Context(model, *context)
        if not isinstance(context, (Context, ContextEnsemble)):
            raise TypeError(
                f"context: expected oswm.Context, oswm.ContextEnsemble or ContextData, got {type(context).__name__}"
            )
        if context.model.fingerprint != model.fingerprint:
            raise ValueError("context: encoded by another model than `model`")
        (ds,) = observation_space.shape
        if context.state_dims != ds:
            raise ValueError(f"context: {context.state_dims} state dims, the observation space has {ds}")
        da = 1 if isinstance(action_space, spaces.Discrete) else int(np.prod(action_space.shape))
        if context.action_dims != da:
            raise ValueError(f"context: {context.action_dims} action dims, the action space has {da}")
        if max_episode_steps is not None and max_episode_steps < 1:
            raise ValueError(f"max_episode_steps: expected a positive int or None, got {max_episode_steps}")
        if uncertainty_penalty and not isinstance(context, ContextEnsemble):
            raise ValueError("uncertainty_penalty needs a ContextEnsemble as the context")
        if start_states is None:
            start_states = context.episode_starts
        if not callable(start_states):
            start_states = np.asarray(start_states, dtype=np.float32)
            if start_states.ndim != 2 or start_states.shape[1] != ds or len(start_states) == 0:
                raise ValueError(f"start_states: expected shape (k, {ds}) with k >= 1, got {start_states.shape}")
        self.context, self.model = context, model
        self.observation_space, self.action_space = observation_space, action_space
        self.termination, self.start_states = termination, start_states
        self.max_episode_steps, self.penalty = max_episode_steps, float(uncertainty_penalty)
        self.state_dims, self.action_dims = ds, da

    def start(self, rng: np.random.Generator) -> np.ndarray:
        if callable(self.start_states):
            s = np.asarray(self.start_states(rng), dtype=np.float32).reshape(-1)
            if s.shape != (self.state_dims,):
                raise ValueError(f"start_states(): expected shape ({self.state_dims},), got {s.shape}")
            return s
        return self.start_states[rng.integers(len(self.start_states))].copy()

    def actions(self, actions, b: int) -> np.ndarray:
        """``b`` actions of the action space as engine features ``[b, d_a]``."""
        space = self.action_space
        if isinstance(space, spaces.Discrete):
            a = np.asarray(actions).reshape(-1)
            if a.shape != (b,) or a.dtype.kind not in "iu" and not np.all(np.mod(a, 1) == 0):
                raise ValueError(f"action: expected {b} integer action(s) of {space}, got {actions!r}")
            idx = a.astype(np.int64) - int(space.start)
            if np.any(idx < 0) or np.any(idx >= space.n):
                raise ValueError(f"action: {actions!r} is outside {space}")
            return idx.astype(np.float32).reshape(b, 1)
        a = np.asarray(actions, dtype=np.float32)
        if a.size != b * self.action_dims:
            raise ValueError(f"action: expected shape {(b,) + space.shape if b > 1 else space.shape}, got {a.shape}")
        # Out-of-bounds actions are clipped, as the real continuous-control tasks do.
        low = space.low.reshape(1, -1).astype(np.float32)
        high = space.high.reshape(1, -1).astype(np.float32)
        return np.clip(a.reshape(b, -1), low, high)

    def step(self, states: np.ndarray, actions: np.ndarray):
        """Next states ``[b, d_s]``, rewards ``[b]`` (float64) and the spreads (or None)."""
        if isinstance(self.context, ContextEnsemble):
            p = self.context.predict(states, actions)
            rewards = p.rewards.astype(np.float64) - self.penalty * p.spread
            return p.next_states, rewards, p.spread
        ns, r = self.context.predict(states, actions)
        return ns, r.astype(np.float64), None

    def terminated(self, state: np.ndarray) -> bool:
        return bool(self.termination(state)) if self.termination is not None else False


class WorldModelEnv(gymnasium.Env):
    """A gymnasium environment stepped by an OSWM.

    ``context``: an :class:`oswm.Context` or :class:`oswm.ContextEnsemble` encoded by
    ``model``, or :class:`ContextData` (encoded here). ``termination(next_state) -> bool``:
    the real environment's end-of-episode rule (default: never). ``start_states``: where
    episodes start, ``[k, d_s]`` states drawn uniformly or a function of the environment's
    ``np_random`` (default: the context's episode starts). ``max_episode_steps``: the step
    count that truncates an episode (default: none). With a ContextEnsemble, each step's
    ``info["spread"]`` is the members' disagreement, and ``uncertainty_penalty`` (λ)
    subtracts λ·spread from the reward (MOPO).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        model: Model,
        context,
        observation_space: spaces.Box,
        action_space: spaces.Space,
        termination: Optional[Termination] = None,
        start_states: StartStates = None,
        max_episode_steps: Optional[int] = None,
        uncertainty_penalty: float = 0.0,
    ):
        self._dyn = _Dynamics(
            model, context, observation_space, action_space, termination,
            start_states, max_episode_steps, uncertainty_penalty,
        )
        self.observation_space, self.action_space = observation_space, action_space
        self._state: Optional[np.ndarray] = None
        self._steps = 0

    @classmethod
    def from_env(
        cls,
        model: Model,
        env: gymnasium.Env,
        n: int = 1000,
        strategy: str = "random",
        policy: Optional[Callable[[np.ndarray], Any]] = None,
        seed: int = 0,
        **kwargs,
    ) -> "WorldModelEnv":
        """Collects ``n`` transitions of ``env`` (see :func:`collect_context`) and builds
        the learned environment with ``env``'s spaces; ``kwargs`` go to the constructor."""
        data = collect_context(env, n, strategy, policy, seed)
        return cls(model, data, env.observation_space, env.action_space, **kwargs)

    @property
    def context(self):
        return self._dyn.context

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        self._state = self._dyn.start(self.np_random)
        self._steps = 0
        return self._state.astype(self.observation_space.dtype), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("step() before reset()")
        a = self._dyn.actions(action, 1)
        ns, r, spread = self._dyn.step(self._state.reshape(1, -1), a)
        self._state = ns[0].copy()
        self._steps += 1
        terminated = self._dyn.terminated(self._state)
        limit = self._dyn.max_episode_steps
        truncated = limit is not None and self._steps >= limit
        info = {} if spread is None else {"spread": float(spread[0])}
        return self._state.astype(self.observation_space.dtype), float(r[0]), terminated, truncated, info


class WorldModelVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` copies of :class:`WorldModelEnv` stepped in one batched engine call.

    The arguments after ``num_envs`` are :class:`WorldModelEnv`'s. Autoreset follows
    gymnasium's next-step mode: the step after an episode ends resets that copy (its
    action is ignored, its reward 0). ``reset(seed=s)`` seeds copy i with ``s + i``, as
    ``SyncVectorEnv`` does, so the two give equal trajectories.
    """

    metadata = {"render_modes": [], "autoreset_mode": gymnasium.vector.AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int,
        model: Model,
        context,
        observation_space: spaces.Box,
        action_space: spaces.Space,
        termination: Optional[Termination] = None,
        start_states: StartStates = None,
        max_episode_steps: Optional[int] = None,
        uncertainty_penalty: float = 0.0,
    ):
        if num_envs < 1:
            raise ValueError(f"num_envs: expected a positive int, got {num_envs}")
        self._dyn = _Dynamics(
            model, context, observation_space, action_space, termination,
            start_states, max_episode_steps, uncertainty_penalty,
        )
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = observation_space, action_space
        self.observation_space = batch_space(observation_space, num_envs)
        self.action_space = batch_space(action_space, num_envs)
        n, ds = num_envs, self._dyn.state_dims
        self._rngs: list = [None] * n
        self._states = np.zeros((n, ds), dtype=np.float32)  # [N, d_s] current states
        self._steps = np.zeros(n, dtype=np.int64)  # [N] steps since each copy's reset
        self._autoreset = np.zeros(n, dtype=bool)  # [N] copies that reset on the next step
        self._started = False

    @property
    def context(self):
        return self._dyn.context

    def _reset_one(self, i: int, seed: Optional[int] = None) -> None:
        if seed is not None or self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random(seed)
        self._states[i] = self._dyn.start(self._rngs[i])
        self._steps[i] = 0

    def reset(self, *, seed=None, options: Optional[dict] = None):
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed: expected {self.num_envs} seeds, got {len(seeds)}")
        for i, s in enumerate(seeds):
            self._reset_one(i, s)
        self._autoreset[:] = False
        self._started = True
        return self._states.astype(self.single_observation_space.dtype), {}

    def step(self, actions):
        if not self._started:
            raise RuntimeError("step() before reset()")
        n = self.num_envs
        a = self._dyn.actions(actions, n)
        ns, rewards, spread = self._dyn.step(self._states, a)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        limit = self._dyn.max_episode_steps
        for i in range(n):
            if self._autoreset[i]:
                self._reset_one(i)
                rewards[i] = 0.0
                continue
            self._states[i] = ns[i]
            self._steps[i] += 1
            terminated[i] = self._dyn.terminated(self._states[i])
            truncated[i] = limit is not None and self._steps[i] >= limit
        infos: dict = {}
        if spread is not None:
            stepped = ~self._autoreset
            infos = {"spread": np.where(stepped, spread, 0.0).astype(np.float64), "_spread": stepped}
        self._autoreset = terminated | truncated
        obs = self._states.astype(self.single_observation_space.dtype)
        return obs, rewards, terminated, truncated, infos


class BestCheckpoint:
    """The best policy seen so far, by a score on the real environment.

    `offer(score, step, parameters)` keeps a deep copy of `parameters` when `score` beats
    the best so far. The copy matters: stable-baselines3's `get_parameters()` returns the
    policy's live state dicts, whose tensors go on changing as training continues, so a
    reference kept without copying ends up as the final policy, not the best one.
    """

    def __init__(self):
        self.score, self.step, self.parameters = -np.inf, None, None

    def offer(self, score: float, step: int, parameters) -> bool:
        """Keeps `parameters` (copied) if `score` is the best yet; says whether it was."""
        if not np.isfinite(score) or score <= self.score:
            return False
        self.score, self.step = float(score), int(step)
        self.parameters = copy.deepcopy(parameters)
        return True
