"""The synthetic prior of random environments (docs/design.md §5), sampled by the Rust prior.

:func:`sample` gives a training batch in the layout the trainers read, equal bit for bit
to ``oswm prior sample`` with the same configuration, seed, batch size and target.
"""

from __future__ import annotations

import json
import os
from typing import Optional, Tuple, Union

import numpy as np

from . import _native

__all__ = ["default_config", "load_config", "sample"]

Config = Union[None, dict, str, os.PathLike]


def default_config() -> dict:
    """The reference's BO-tuned prior configuration (what ``config=None`` uses)."""
    return json.loads(_native.prior_default_config())


def load_config(path: Union[str, os.PathLike]) -> dict:
    """Reads and validates a prior configuration TOML file (absent keys: defaults)."""
    with open(path, "r", encoding="utf-8") as f:
        text = f.read()
    try:
        return json.loads(_native.prior_config_from_toml(text))
    except ValueError as e:
        raise ValueError(f"{os.fspath(path)}: {e}") from None


def _config_json(config: Config) -> Optional[str]:
    if config is None:
        return None
    if isinstance(config, dict):
        return json.dumps(config)
    if isinstance(config, (str, os.PathLike)):
        return json.dumps(load_config(config))
    raise TypeError(f"config: expected None, a dict or a TOML path, got {type(config).__name__}")


def sample(
    config: Config = None,
    seed: int = 0,
    batch: int = 8,
    target: str = "next_state",
) -> Tuple[np.ndarray, np.ndarray]:
    """One batch of ``batch`` sequences: ``x`` and ``y``, each
    ``[batch, seq_len, max_state_dims + max_action_dims]`` float32, normalised per
    dataset and shuffled in time. ``x = [s, a]``; ``y = [s' (or s' - s for target
    "delta"), 0.., r]`` with the reward in the last feature.

    ``config``: None (the default), a dict of keys to change (the rest keep their
    defaults) or the path of a TOML file. Deterministic per ``seed``.
    """
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"batch: expected a positive int, got {batch!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
        raise ValueError(f"seed: expected an int in 0..2**64, got {seed!r}")
    x, y, shape = _native.prior_sample(_config_json(config), int(seed), int(batch), target)
    return (
        np.frombuffer(x, dtype="<f4").reshape(shape),
        np.frombuffer(y, dtype="<f4").reshape(shape),
    )
