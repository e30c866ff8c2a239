"""A counter-based random stream for the per-episode draws (road, start state).

Gymnasium envs draw their randomness from ``env.np_random``. Here each reset
draws one 63-bit *episode key* from it and everything random about the episode
(the generated road and the start perturbation) is drawn from a SplitMix64
stream seeded with that key, inside compiled code. This keeps a reset cheap,
lets a batched env reset thousands of vehicles in one compiled call, and makes
an episode a pure function of its key: the same key gives the same episode in
the single env and in any slot of the vector env.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_GOLDEN_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_MIX_1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX_2 = np.uint64(0x94D049BB133111EB)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2^-53
#: Episode keys are drawn in [0, KEY_RANGE).
KEY_RANGE = 2**63


def draw_episode_key(rng: np.random.Generator) -> int:
    """One episode key from a Gymnasium ``np_random`` generator."""
    return int(rng.integers(0, KEY_RANGE))


def new_stream(key: int) -> np.ndarray:
    """A stream state (uint64[1]) seeded with ``key``."""
    return np.array([key], dtype=np.uint64)


@njit(cache=True, inline="always")
def next_uniform(stream):
    """The next draw in [0, 1) from ``stream`` (uint64[1], advanced in place).
    SplitMix64 (Steele, Lea and Flood 2014), top 53 bits."""
    stream[0] += _GOLDEN_GAMMA
    z = stream[0]
    z = (z ^ (z >> np.uint64(30))) * _MIX_1
    z = (z ^ (z >> np.uint64(27))) * _MIX_2
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * _TO_UNIT


@njit(cache=True, inline="always")
def next_uniform_in(stream, low, high):
    """The next draw in [low, high) from ``stream``."""
    return low + (high - low) * next_uniform(stream)
