"""Shared pieces of the reliability tests (tests/test_reliability_*.py): example
counts, hypothesis settings, and the checks every property applies to a step.

Property-based (hypothesis) where it fits: arbitrary in-box action sequences from
arbitrary valid starts, arbitrary vehicles, bad reset options, bad vector actions.
Every property runs with ``derandomize=True`` and no example database, so a CI run
tests the same, bounded set of examples every time; the example counts are the
``*_EXAMPLES`` constants below. The million-step and 10,000-frame memory checks are
in ``benchmarks/soak.py``.
"""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import inspect
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

import bicycle_env
from bicycle_env import BicyclePlanarEnv
from bicycle_env.core.layouts import INFO_KEYS, SPIN_MIN_SPEED, TERMINATION_REASONS


# --- example counts (all the reliability tests run in 30-45 s on 2 shared cores) ----
ACTION_EXAMPLES = 400        # action sequences x starts x tire x slip x road, 200 steps
VEHICLE_EXAMPLES = 120       # vehicles, four episodes of up to 1000 steps each
INVALID_VEHICLE_EXAMPLES = 300
BAD_OPTIONS_EXAMPLES = 300
GOOD_OPTIONS_EXAMPLES = 100
VECTOR_BAD_ACTION_EXAMPLES = 60
VECTOR_ACTION_EXAMPLES = 80  # batches of 1 to 4 vehicles, 200 steps

#: Steps of one property episode (10 s), after which TimeLimit truncates it.
HORIZON = 200
#: The registered ids' episode length, used for the vehicle episodes.
EPISODE_STEPS = bicycle_env.MAX_EPISODE_STEPS
#: Start speeds the issue asks for: standstill to 40 m/s.
MAX_START_SPEED = 40.0
#: Worker processes for the multiprocessing vector envs.
N_WORKERS = 2
_ENV_DEFAULTS = inspect.signature(BicyclePlanarEnv).parameters
DEFAULT_DT = _ENV_DEFAULTS["dt"].default

TIRES = ("linear", "nonlinear")
SLIPS = ("small_angle", "exact")
ROADS = (None, "random", "straight", "circle", "double_lane_change")
#: The documented ways an episode can end (TERMINATION_REASONS[info["termination_code"]]).
DOCUMENTED_REASONS = ("off_lane", "spin_out", "road_end")


#: Multiplies every example count, for a deeper run than CI's:
#: ``BICYCLE_ENV_EXAMPLES_SCALE=20 python -m pytest tests/test_reliability_*.py``.
EXAMPLES_SCALE = int(os.environ.get("BICYCLE_ENV_EXAMPLES_SCALE", "1"))


def hypothesis_settings(examples: int):
    """Bounded, reproducible hypothesis settings (no database: a run never replays a
    failure found on another machine, so every CI run tests the same examples)."""
    # The one function-scoped fixture (one_numba_thread) is meant to hold for all of a
    # test's examples.
    return settings(max_examples=examples * EXAMPLES_SCALE, deadline=None, derandomize=True,
                    database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.function_scoped_fixture])


# ======================================================================================
# Checks shared by the properties
# ======================================================================================

def documented_reason(info: dict, road, max_sideslip: float) -> str:
    """The termination reason the env's documentation gives for the state in ``info``
    ("" while the episode may go on), checked in the documented order."""
    if road is None:
        return ""
    if abs(info["lateral_error"]) > 0.5 * road.lane_width:
        return "off_lane"
    vx, vy = info["vx"], info["vy"]
    if abs(info["heading_error"]) > 0.5 * math.pi or (
            math.hypot(vx, vy) > SPIN_MIN_SPEED and abs(math.atan2(vy, vx)) > max_sideslip):
        return "spin_out"
    if info["s"] >= road.length:
        return "road_end"
    return ""


def check_observation(env, obs) -> None:
    assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
    assert np.all(np.isfinite(obs)), obs
    assert env.observation_space.contains(obs), obs


def check_info(info: dict) -> None:
    # numpy scalars, as numeric readers (TorchRL) need them; float64 is also a float.
    for key in INFO_KEYS:
        value = info[key]
        assert type(value) is np.float64 and math.isfinite(value), (key, value)
    code = info["termination_code"]
    assert type(code) is np.int64 and 0 <= code < len(TERMINATION_REASONS)
    # Numbers only (numeric_info=True, the default); the opt-in string agrees with the code.
    assert set(info) <= {*INFO_KEYS, "termination_code", "termination_reason"}, sorted(info)
    if "termination_reason" in info:
        assert info["termination_reason"] == TERMINATION_REASONS[code]


def check_transition(env, obs, reward, terminated, truncated, info) -> None:
    """Everything a step returns is finite and in bounds, and the episode ends only
    for a documented reason that the returned state bears out."""
    raw = env.unwrapped
    check_observation(env, obs)
    check_info(info)
    assert type(reward) is float and math.isfinite(reward)
    assert raw.reward_weights.min_reward <= reward <= 1.0, reward
    if raw.road is None:
        assert reward == 0.0
    reason = TERMINATION_REASONS[info["termination_code"]]
    assert reason == documented_reason(info, raw.road, raw.max_sideslip), info
    assert terminated == (reason in DOCUMENTED_REASONS)


def run_episode(env, next_action, steps: int) -> tuple[int, dict, list[float]]:
    """Step ``env`` (reset already) with ``next_action(k)`` until it ends, checking
    every transition; the episode must end by termination or by truncation at exactly
    ``steps`` (the TimeLimit). Returns the number of steps taken, the last info and
    the rewards."""
    rewards = []
    for k in range(1, steps + 1):
        obs, reward, terminated, truncated, info = env.step(next_action(k - 1))
        check_transition(env, obs, reward, terminated, truncated, info)
        rewards.append(reward)
        assert truncated == (k == steps)
        if terminated or truncated:
            return k, info, rewards
    raise AssertionError("the TimeLimit did not truncate the episode")


@pytest.fixture
def one_numba_thread():
    """Run the vector env's parallel kernels on one thread. Its rows are independent,
    so what these tests check cannot depend on the thread count (the cross-process
    digest test compares one thread against the default); but a parallel region on
    an oversubscribed 2-core runner costs milliseconds (measured 2-4 ms a step for 3
    vehicles at load 2.5-4, against 36 us on one thread), which would dominate."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


def transition_bytes(obs, reward, terminated, truncated, info) -> bytes:
    """Everything a step returned, as bytes: equal bytes are a bit-identical step."""
    values = np.array([info[k] for k in INFO_KEYS] + [reward], dtype=np.float64)
    return b"".join([np.asarray(obs).tobytes(), values.tobytes(),
                     bytes([bool(terminated), bool(truncated)]),
                     np.int64(info["termination_code"]).tobytes()])


def assert_vector_infos_equal(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for key in a:
        x, y = np.asarray(a[key]), np.asarray(b[key])
        if key in INFO_KEYS:
            assert x.astype(np.float64).tobytes() == y.astype(np.float64).tobytes(), key
        elif x.dtype != object:
            assert np.array_equal(x, y), key
        else:
            assert [str(v) for v in x.ravel()] == [str(v) for v in y.ravel()], key
