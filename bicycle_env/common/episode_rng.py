"""A counter-based random stream for the per-episode draws (road, start state).

Gymnasium envs draw their randomness from ``env.np_random``. Here each reset
draws one 63-bit *episode key* from it and everything random about the episode
(the generated road and the start perturbation) is drawn from a SplitMix64
stream seeded with that key, inside compiled code. This keeps a reset cheap,
lets a batched env reset thousands of vehicles in one compiled call, and makes
an episode a pure function of its key: the same key gives the same episode in
the single env and in any slot of the vector env, which both draw it with
``core.lane_keeping.draw_episode`` (the road, the vehicle, the start, the actuators
and the sensor noise, in that order).
"""

from __future__ import annotations

import math

import numpy as np

from .kernels import kernel

_GOLDEN_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_MIX_1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX_2 = np.uint64(0x94D049BB133111EB)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2^-53
#: Episode keys are drawn in [0, KEY_RANGE).
KEY_RANGE = 2**63


def draw_episode_key(rng: np.random.Generator) -> int:
    """One episode key from a Gymnasium ``np_random`` generator: its next 64 raw bits
    shifted right by one, which is ``rng.integers(0, KEY_RANGE)`` for numpy's
    generators (``tests/test_episode_rng.py``)."""
    return int(rng.bit_generator.random_raw()) >> 1


# --- numpy's PCG64, compiled ----------------------------------------------------
# The vector env keeps each sub-env's Gymnasium generator (seeding.np_random, a
# PCG64) as its 128-bit state and increment, and draws the episode keys of
# resetting sub-envs inside its compiled step: the draws equal the single env's
# ``draw_episode_key(env.np_random)`` bit for bit, without a Python call per reset.
# PCG64 is O'Neill's PCG XSL RR 128/64: state <- state * M + inc (mod 2^128), output
# rotr64(hi ^ lo, hi >> 58) of the new state.
PCG64_STATE_HI, PCG64_STATE_LO, PCG64_INC_HI, PCG64_INC_LO = range(4)
_PCG_MULT_HI = np.uint64(2549297995355413924)
_PCG_MULT_LO = np.uint64(4865540595714422341)
_LOW_32 = np.uint64(0xFFFFFFFF)
_U32 = np.uint64(32)
_U58 = np.uint64(58)
_U63 = np.uint64(63)
_U1 = np.uint64(1)
_MASK_64 = (1 << 64) - 1


def pcg64_words(rng: np.random.Generator) -> np.ndarray:
    """uint64[4] (state hi, state lo, inc hi, inc lo) of a PCG64 generator."""
    state = rng.bit_generator.state
    if state["bit_generator"] != "PCG64":
        raise ValueError(f"expected a PCG64 generator, got {state['bit_generator']}")
    words = state["state"]
    return np.array([words["state"] >> 64, words["state"] & _MASK_64, words["inc"] >> 64,
                     words["inc"] & _MASK_64], dtype=np.uint64)


@kernel(inline="always")
def _mul_64x64(a, b):
    # (high, low) 64-bit words of the 128-bit product a b, from 32-bit halves.
    a_lo = a & _LOW_32
    a_hi = a >> _U32
    b_lo = b & _LOW_32
    b_hi = b >> _U32
    p0 = a_lo * b_lo
    p1 = a_lo * b_hi
    p2 = a_hi * b_lo
    mid = (p0 >> _U32) + (p1 & _LOW_32) + (p2 & _LOW_32)
    high = a_hi * b_hi + (p1 >> _U32) + (p2 >> _U32) + (mid >> _U32)
    return high, a * b


@kernel(inline="always")
def pcg64_next(words):
    """The next 64 raw bits of the PCG64 generator in ``words`` (uint64[4],
    pcg64_words layout, advanced in place): numpy's ``bit_generator.random_raw()``."""
    hi = words[PCG64_STATE_HI]
    lo = words[PCG64_STATE_LO]
    carry_hi, low = _mul_64x64(lo, _PCG_MULT_LO)
    high = carry_hi + lo * _PCG_MULT_HI + hi * _PCG_MULT_LO
    low_sum = low + words[PCG64_INC_LO]
    high = high + words[PCG64_INC_HI] + (_U1 if low_sum < low else np.uint64(0))
    words[PCG64_STATE_HI] = high
    words[PCG64_STATE_LO] = low_sum
    mixed = high ^ low_sum
    rot = high >> _U58
    return (mixed >> rot) | (mixed << ((np.uint64(64) - rot) & _U63))


@kernel(inline="always")
def pcg64_episode_key(words):
    """``draw_episode_key`` of the PCG64 generator in ``words``."""
    return pcg64_next(words) >> _U1


def new_stream(key: int) -> np.ndarray:
    """A stream state (uint64[1]) seeded with ``key``."""
    return np.array([key], dtype=np.uint64)


@kernel(inline="always")
def _unit_of_state(z):
    # SplitMix64's output function of the state z, top 53 bits as a float in [0, 1).
    z = (z ^ (z >> np.uint64(30))) * _MIX_1
    z = (z ^ (z >> np.uint64(27))) * _MIX_2
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * _TO_UNIT


@kernel()
def next_uniform(stream):
    """The next draw in [0, 1) from ``stream`` (uint64[1], advanced in place).
    SplitMix64 (Steele, Lea and Flood 2014), top 53 bits."""
    # Not inlined by numba: the draws of a reset are sequential (each advances the
    # stream), so a call costs no vectorisation, LLVM still inlines it, and one copy
    # is typed and lowered where the reset's kernels would each type their own
    # (docs/performance.md, Cold compile).
    stream[0] += _GOLDEN_GAMMA
    return _unit_of_state(stream[0])


#: A counter key (next_counter_key) is an integer below 2^53, exact as a float64.
_KEY_SCALE = 9007199254740992.0  # 2^53


@kernel(inline="always")
def next_counter_key(stream):
    """A key for counter_normal drawn from ``stream``: an integer in [0, 2^53) as a
    float64 (exact), so that a float record can keep it."""
    return next_uniform(stream) * _KEY_SCALE


@kernel(inline="always")
def counter_uniform(key, counter):
    """Draw number ``counter`` (an integer >= 0, as a float) in [0, 1) of the stream
    new_stream(key): SplitMix64's state is key + (counter + 1) gamma, so any draw is
    found without the ones before it."""
    return _unit_of_state(np.uint64(key) + (np.uint64(counter) + np.uint64(1)) * _GOLDEN_GAMMA)


@kernel()
def counter_normal(key, counter):
    """A standard normal draw from draws 2 counter and 2 counter + 1 of the stream of
    ``key`` (Box and Muller 1958: sqrt(-2 ln(1 - u1)) cos(2 pi u2))."""
    # Not inlined by numba, as next_uniform: the noisy observation calls it five times
    # in a pass that is scalar anyway (libm's log and cos), and LLVM inlines the calls.
    u1 = counter_uniform(key, 2.0 * counter)
    u2 = counter_uniform(key, 2.0 * counter + 1.0)
    return math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(2.0 * math.pi * u2)


@kernel(inline="always")
def next_uniform_in(stream, low, high):
    """The next draw in [low, high) from ``stream``."""
    return low + (high - low) * next_uniform(stream)
