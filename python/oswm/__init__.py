"""One-Shot World Models from Python: the Rust engine behind numpy arrays.

A :class:`Model` (a weight file) and ~1,000 real transitions make a :class:`Context`:
the transitions are encoded once (every layer's keys and values), after which each
:meth:`Context.predict` pays only for its own queries. A :class:`ContextEnsemble`
encodes K resamples of the transitions and reports the members' spread as uncertainty.

Arrays go in as anything numpy converts to float32 (float64 is converted) and come out
as float32. Errors: ``ValueError`` for bad shapes and for what the engine refuses (with
its message), ``TypeError`` for arrays that are not numbers, ``OSError`` for files.
The GIL is released while the engine computes.
"""

from __future__ import annotations

import os
from typing import NamedTuple, Optional, Union

import numpy as np

from . import _native

__all__ = [
    "Model",
    "Context",
    "ContextEnsemble",
    "EnsemblePrediction",
    "FORMAT_VERSION",
]

__version__ = "0.1.0"

#: The version of the weight format this engine writes (it also reads version 1).
FORMAT_VERSION: int = _native.FORMAT_VERSION

_F32 = np.dtype("<f4")


def _array(name: str, value) -> np.ndarray:
    """``value`` as a C-contiguous little-endian float32 array."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiub":
        raise TypeError(f"{name}: expected an array of numbers, got dtype {arr.dtype}")
    return np.ascontiguousarray(arr, dtype=_F32)


def _rows(name: str, value, cols: int, rows: Optional[int] = None) -> np.ndarray:
    """``value`` as a ``[rows, cols]`` float32 matrix; a vector is one column when
    ``cols`` is 1 (``[n]`` actions of a one-dimensional action space)."""
    arr = _array(name, value)
    if arr.ndim == 1 and cols == 1:
        arr = arr.reshape(-1, 1)
    want = f"({'n' if rows is None else rows}, {cols})"
    if arr.ndim != 2 or arr.shape[1] != cols or (rows is not None and arr.shape[0] != rows):
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    return arr


def _bool_rows(name: str, value, rows: int) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != (rows,):
        raise ValueError(f"{name}: expected shape ({rows},), got {arr.shape}")
    if arr.dtype.kind not in "biu":
        raise TypeError(f"{name}: expected booleans, got dtype {arr.dtype}")
    return np.ascontiguousarray(arr != 0, dtype=np.uint8)


def _floats(buf, shape) -> np.ndarray:
    """A writable float32 array over a bytearray the engine returned (no copy)."""
    return np.frombuffer(buf, dtype=_F32).reshape(shape)


class Model:
    """A trained OSWM, loaded from oswm's safetensors format (f32 or f16 weights)."""

    def __init__(self, native: "_native.Model"):
        self._native = native

    @classmethod
    def load(cls, path: Union[str, os.PathLike]) -> "Model":
        """Reads a weight file; ``OSError`` if it cannot be read, ``ValueError`` if the
        engine refuses it."""
        with open(path, "rb") as f:
            data = f.read()
        try:
            return cls(_native.Model.from_bytes(data))
        except ValueError as e:
            raise ValueError(f"{os.fspath(path)}: {e}") from None

    @classmethod
    def from_bytes(cls, data: Union[bytes, bytearray, memoryview]) -> "Model":
        """Parses a weight file's bytes."""
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise TypeError(f"expected bytes, got {type(data).__name__}")
        return cls(_native.Model.from_bytes(bytes(data)))

    @property
    def config(self) -> dict:
        """The architecture as the file's metadata gives it (a fresh dict each call)."""
        return self._native.config()

    @property
    def parameter_count(self) -> int:
        return self._native.parameter_count

    @property
    def fingerprint(self) -> int:
        """The 64-bit hash of the weight file; a context runs only with its own model."""
        return self._native.fingerprint

    @property
    def weight_dtype(self) -> str:
        """``"float32"``, ``"float16"`` or ``"int8"`` (``oswm quantize``): how the weight
        matrices are stored; compute is f32 either way."""
        return self._native.weight_dtype

    @property
    def cache_dtype(self) -> str:
        """``"float16"`` for a model loaded from f16 or int8 weights: its contexts keep
        their keys and values in f16, halving the bytes each step streams."""
        return self._native.cache_dtype

    @property
    def max_state_dims(self) -> int:
        return self.config["max_state_dims"]

    @property
    def max_action_dims(self) -> int:
        return self.config["max_action_dims"]

    def __repr__(self) -> str:
        c = self.config
        return (
            f"oswm.Model(emsize={c['emsize']}, nlayers={c['nlayers']}, "
            f"target={c['target']!r}, parameters={self.parameter_count})"
        )


def _transitions(states, actions, next_states, rewards, episode_starts, discrete):
    """Checks the arrays of a context and fills the engine's transitions."""
    s = _array("states", states)
    if s.ndim != 2:
        raise ValueError(f"states: expected shape (n, state_dims), got {s.shape}")
    n, ds = s.shape
    a = _array("actions", actions)
    if a.ndim == 1:
        a = a.reshape(-1, 1)
    if a.ndim != 2 or a.shape[0] != n:
        raise ValueError(f"actions: expected shape ({n}, action_dims), got {np.shape(actions)}")
    ns = _rows("next_states", next_states, ds, n)
    r = _array("rewards", rewards)
    if r.shape != (n,):
        raise ValueError(f"rewards: expected shape ({n},), got {r.shape}")
    if episode_starts is None:
        starts = np.zeros(n, dtype=np.uint8)
        starts[:1] = 1
    else:
        starts = _bool_rows("episode_starts", episode_starts, n)
    if discrete is not None and (isinstance(discrete, bool) or not isinstance(discrete, (int, np.integer))):
        raise TypeError(f"discrete: expected the number of actions (an int), got {discrete!r}")
    tr = _native.Transitions(ds, a.shape[1], None if discrete is None else int(discrete))
    tr.extend(s.tobytes(), a.tobytes(), ns.tobytes(), r.tobytes(), starts.tobytes())
    return tr, s[starts.astype(bool)]


class _Queries:
    """Queries checked against a context's dims: ``states`` ``[b, d_s]`` (or one
    ``[d_s]``), ``actions`` ``[b, d_a]`` (or ``[b]`` / a scalar when ``d_a`` is 1)."""

    def __init__(self, states, actions, ds: int, da: int):
        s = _array("states", states)
        self.single = s.ndim == 1
        if self.single:
            s = s.reshape(1, -1)
        if s.ndim != 2 or s.shape[1] != ds:
            want = f"({ds},) or (b, {ds})"
            raise ValueError(f"states: expected shape {want}, got {np.shape(states)}")
        b = s.shape[0]
        a = _array("actions", actions)
        if self.single:
            ok = a.shape == (da,) or (da == 1 and a.ndim == 0)
            want = f"({da},)"
        else:
            ok = a.shape == (b, da) or (da == 1 and a.shape == (b,))
            want = f"({b}, {da})"
        if not ok:
            raise ValueError(f"actions: expected shape {want}, got {np.shape(actions)}")
        self.states, self.actions, self.b = s, a.reshape(b, da), b

    def out(self, arr: np.ndarray):
        if not self.single:
            return arr
        return arr[0] if arr.ndim > 1 else float(arr[0])


_BASELINES = ("none", "linear", "quadratic", "auto")


def _baseline(baseline: Optional[str]) -> Optional[str]:
    if baseline is not None and baseline not in _BASELINES:
        raise ValueError(f"baseline: expected one of {', '.join(_BASELINES)} or None, got {baseline!r}")
    return baseline


class _Encoded:
    """What a context and a context ensemble share: the model that encoded them, their
    dims, and the episode starts of the transitions they were given."""

    _native: object
    _starts: np.ndarray

    def _encode(self, model, transitions, discrete):
        if not isinstance(model, Model):
            raise TypeError(f"model: expected oswm.Model, got {type(model).__name__}")
        tr, self._starts = _transitions(*transitions, discrete)
        self.model, self.discrete = model, discrete
        return tr

    def __len__(self) -> int:
        return len(self._native)

    @property
    def state_dims(self) -> int:
        return self._native.state_dims

    @property
    def action_dims(self) -> int:
        return self._native.action_dims

    @property
    def episode_starts(self) -> np.ndarray:
        """``[k, d_s]``: the states that start episodes in the transitions given."""
        return self._starts.copy()

    def _queries(self, states, actions) -> "_Queries":
        return _Queries(states, actions, self.state_dims, self.action_dims)


class Context(_Encoded):
    """Real transitions of one environment, encoded once by ``model``.

    ``states``, ``next_states``: ``[n, d_s]``; ``actions``: ``[n, d_a]`` (``[n]`` for one
    action dimension); ``rewards``: ``[n]``; ``episode_starts``: ``[n]`` booleans, true
    where the row's state starts an episode (default: the first row only);
    ``discrete``: the number of actions when the single action column holds an index;
    ``baseline``: the closed-form baseline (``"none"``, ``"linear"``, ``"quadratic"`` or
    ``"auto"``) fitted to the targets before the model reads what it leaves (default: the
    model's own, ``model.config["baseline"]``).
    """

    def __init__(
        self,
        model: Model,
        states,
        actions,
        next_states,
        rewards,
        episode_starts=None,
        discrete: Optional[int] = None,
        *,
        baseline: Optional[str] = None,
    ):
        tr = self._encode(model, (states, actions, next_states, rewards, episode_starts), discrete)
        self._native = _native.Context(model._native, tr, _baseline(baseline))

    def predict(self, states, actions):
        """Next states ``[b, d_s]`` and rewards ``[b]`` for ``b`` queries (a single query
        ``[d_s]`` gives ``[d_s]`` and a float)."""
        q = self._queries(states, actions)
        ns, r = self._native.predict(q.states.tobytes(), q.actions.tobytes(), q.b)
        return q.out(_floats(ns, (q.b, self.state_dims))), q.out(_floats(r, (q.b,)))

    @property
    def cache_bytes(self) -> int:
        """Bytes of the key/value cache: what each query reads besides the weights."""
        return self._native.cache_bytes

    @property
    def baseline(self) -> str:
        """The closed-form baseline this context was encoded with (what ``"auto"``
        chose): ``"none"``, ``"linear"`` or ``"quadratic"``, or where the outputs differ
        each output's basis, comma-separated (the state dimensions, then the reward)."""
        return self._native.baseline

    def __repr__(self) -> str:
        return f"oswm.Context(transitions={len(self)}, state_dims={self.state_dims}, action_dims={self.action_dims})"


class EnsemblePrediction(NamedTuple):
    """The members' mean and sample standard deviation of every output, and ``spread``:
    per query, the largest std over its outputs in units of that output's std over the
    context (MOPO's max-norm; larger = less known)."""

    next_states: np.ndarray
    next_state_std: np.ndarray
    rewards: np.ndarray
    reward_std: np.ndarray
    spread: np.ndarray


class ContextEnsemble(_Encoded):
    """``members`` contexts over resamples of one set of transitions, for uncertainty.

    ``resample``: ``"bootstrap"`` (each member draws n rows with replacement) or
    ``"split"`` (disjoint parts of about n / members); ``seed`` fixes the draws. The other
    arguments are :class:`Context`'s; with ``"auto"`` the basis is chosen once, on all the
    transitions, for every member.
    """

    def __init__(
        self,
        model: Model,
        states,
        actions,
        next_states,
        rewards,
        episode_starts=None,
        discrete: Optional[int] = None,
        *,
        members: int = 8,
        resample: str = "bootstrap",
        seed: int = 0,
        baseline: Optional[str] = None,
    ):
        tr = self._encode(model, (states, actions, next_states, rewards, episode_starts), discrete)
        if not 1 <= members <= 64:
            raise ValueError(f"members: expected 1..=64, got {members}")
        if seed < 0:
            raise ValueError(f"seed: expected a non-negative int, got {seed}")
        self._native = _native.ContextEnsemble(
            model._native, tr, members, resample, seed, _baseline(baseline)
        )

    def predict(self, states, actions) -> EnsemblePrediction:
        """Every member's prediction of ``b`` queries, reduced to mean, std and spread."""
        q = self._queries(states, actions)
        out = self._native.predict(q.states.tobytes(), q.actions.tobytes(), q.b)
        ds = self.state_dims
        shapes = [(q.b, ds), (q.b, ds), (q.b,), (q.b,), (q.b,)]
        return EnsemblePrediction(*(q.out(_floats(o, sh)) for o, sh in zip(out, shapes)))

    def __repr__(self) -> str:
        return f"oswm.ContextEnsemble(members={len(self)}, state_dims={self.state_dims}, action_dims={self.action_dims})"
