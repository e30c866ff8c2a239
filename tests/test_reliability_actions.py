"""Reliability under what an agent throws at the envs: arbitrary in-box action
sequences from arbitrary valid starts (single env, and the native vector env with
bad and random batches); the reward bounds and every termination reason are reached."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit
from hypothesis import given, target
from hypothesis import strategies as st

from bicycle_env import BicyclePlanarEnv, BicyclePlanarVectorEnv
from bicycle_env.core.layouts import INFO_KEYS, TERMINATION_REASONS

from reliability import (  # the shared checks and settings
    ACTION_EXAMPLES,
    DOCUMENTED_REASONS,
    HORIZON,
    MAX_START_SPEED,
    ROADS,
    SLIPS,
    TIRES,
    VECTOR_ACTION_EXAMPLES,
    VECTOR_BAD_ACTION_EXAMPLES,
    hypothesis_settings,
    assert_vector_infos_equal,
    check_info,
    check_observation,
    check_transition,
    documented_reason,
    run_episode,
)
from reliability import one_numba_thread  # noqa: F401  (a fixture)


# ======================================================================================
# Arbitrary in-box action sequences from arbitrary valid starts
# ======================================================================================

#: A command in [-1, 1], its extremes and zero drawn often: full steer and full
#: torque are what an untrained agent does most.
unit = st.one_of(st.sampled_from((-1.0, 0.0, 1.0)), st.floats(-1.0, 1.0, width=32))
command = st.tuples(unit, unit, unit, unit)  # front steer, front torque, rear torque, rear steer


@st.composite
def start_states(draw, on_road: bool, road_start, lane_width: float, target_speed: float):
    """A valid start: Vx from standstill to 40 m/s, small Vy and r, any yaw; on the
    road's start (within the lane) or, without a road, anywhere. The ideal start
    (centred, aligned, at the target speed) is drawn often, so that the reward's
    upper bound is probed as well as its lower one."""
    def often(value, strategy):
        return st.one_of(st.just(value), strategy)

    state = {
        "vx": draw(often(target_speed, st.floats(0.0, MAX_START_SPEED))),
        "vy": draw(often(0.0, st.floats(-1.0, 1.0))),
        "yaw_rate": draw(often(0.0, st.floats(-0.5, 0.5))),
    }
    # Mostly near the road heading (episodes that run), sometimes any yaw at all
    # (an immediate spin-out on a road).
    yaw = draw(often(0.0, st.one_of(st.floats(-0.3, 0.3), st.floats(-2 * math.pi, 2 * math.pi))))
    if on_road:
        x0, y0, heading = road_start
        offset = draw(often(0.0, st.floats(-0.45, 0.45))) * lane_width
        state.update(yaw=heading + yaw, x=x0 - offset * math.sin(heading),
                     y=y0 + offset * math.cos(heading))
    else:
        state.update(yaw=yaw, x=draw(st.floats(-1e4, 1e4)), y=draw(st.floats(-1e4, 1e4)))
    return state


@hypothesis_settings(ACTION_EXAMPLES)
@given(data=st.data(), tire=st.sampled_from(TIRES), slip=st.sampled_from(SLIPS),
       road=st.sampled_from(ROADS), full_inputs=st.booleans(),
       road_length=st.sampled_from((120.0, 2500.0)), seed=st.integers(0, 2**31 - 1),
       commands=st.lists(command, min_size=1, max_size=40))
def test_arbitrary_actions_keep_everything_finite_and_in_bounds(
        data, tire, slip, road, full_inputs, road_length, seed, commands):
    """Any in-box action sequence (repeated to fill the horizon), both tire and slip
    models, any road, any valid start: every observation, reward and info value is
    finite and in bounds, and the episode ends only by a documented termination
    whose reason the state bears out, or by truncation."""
    raw = BicyclePlanarEnv(tire=tire, slip=slip, road=road, full_inputs=full_inputs,
                           road_length=road_length)
    env = TimeLimit(raw, max_episode_steps=HORIZON)
    env.reset(seed=seed)  # draws the episode's road, so its start is known
    on_road = raw.road is not None
    road_start = (raw.road.start_x, raw.road.start_y, raw.road.start_heading) if on_road else None
    state = data.draw(start_states(on_road, road_start, raw.lane_width, raw.target_speed))
    obs, info = env.reset(seed=seed, options={"state": state})
    check_observation(env, obs)
    check_info(info)
    for key, value in state.items():
        assert info[key] == value
    n_action = raw.action_space.shape[0]
    actions = np.array(commands, dtype=np.float32)[:, :n_action]
    assert all(raw.action_space.contains(a) for a in actions)
    _, _, rewards = run_episode(env, lambda k: actions[k % len(actions)], HORIZON)
    # Steer the search towards the reward's bounds.
    target(max(rewards), label="highest reward")
    target(-min(rewards), label="lowest reward")


@pytest.mark.parametrize("tire", TIRES)
def test_reward_bounds_are_attained(tire):
    """The bounds checked above are tight: standing, 1 rad off the road heading,
    reversing at full torque while flipping full steer scores exactly min_reward
    (every penalty saturated, no progress); centred, aligned, at the target speed
    and coasting scores 1 to within the speed penalty of one step's deceleration."""
    env = TimeLimit(BicyclePlanarEnv(tire=tire, road="straight"), max_episode_steps=HORIZON)
    low = env.unwrapped.reward_weights.min_reward
    env.reset(seed=0, options={"state": {"vx": 0.0, "yaw": 1.0}})
    for action in ([1.0, -1.0], [-1.0, -1.0]):
        step = env.step(np.array(action, dtype=np.float32))
        check_transition(env, *step)
    assert step[1] == pytest.approx(low, abs=1e-12)
    env.reset(seed=0, options={"state": {"vx": env.unwrapped.target_speed}})
    step = env.step(np.zeros(2, dtype=np.float32))
    check_transition(env, *step)
    assert step[1] == pytest.approx(1.0, abs=1e-5)


@pytest.mark.parametrize("tire", TIRES)
def test_termination_reasons_are_all_reached(tire):
    """The consistency checks above are not vacuous: each documented reason is
    reached (and borne out by the state) from a simple start."""
    cases = {
        "off_lane": (dict(road="straight"), {"vx": 20.0}, [0.3, 0.0]),
        "spin_out": (dict(road="straight", lane_width=1000.0, tire="nonlinear"), {"vx": 35.0}, [1.0, 1.0]),
        "road_end": (dict(road="straight", road_length=30.0), {"vx": 20.0}, [0.0, 0.0]),
    }
    for reason, (kwargs, start, action) in cases.items():
        kwargs = {"tire": tire, **kwargs}
        env = TimeLimit(BicyclePlanarEnv(**kwargs), max_episode_steps=HORIZON)
        env.reset(seed=0, options={"state": start})
        action = np.array(action, dtype=np.float32)
        steps, info, _ = run_episode(env, lambda k: action, HORIZON)
        assert steps < HORIZON and TERMINATION_REASONS[info["termination_code"]] == reason, (kwargs, info)



# ======================================================================================
# The native vector env
# ======================================================================================

@hypothesis_settings(VECTOR_BAD_ACTION_EXAMPLES)
@given(num_envs=st.integers(2, 4), data=st.data(), warmup=st.integers(0, 30),
       bad=st.sampled_from([math.nan, math.inf, -math.inf]),
       dtype=st.sampled_from([np.float32, np.float64]))
def test_vector_env_refuses_non_finite_row_and_changes_nothing(one_numba_thread, num_envs, data, warmup,
                                                               bad, dtype):
    """A non-finite entry in one row: ValueError naming that row, and no sub-env
    changes (the batch goes on exactly as a twin's). A row whose sub-env ended on the
    previous step is about to be reset, and its action is documented as ignored."""
    row = data.draw(st.integers(0, num_envs - 1))
    column = data.draw(st.integers(0, 1))
    envs, twin = (BicyclePlanarVectorEnv(num_envs=num_envs, max_episode_steps=25) for _ in range(2))
    envs.reset(seed=warmup)
    twin.reset(seed=warmup)
    rng = np.random.default_rng(warmup)
    pending = np.zeros(num_envs, dtype=bool)
    for _ in range(warmup):
        actions = rng.uniform(-1, 1, (num_envs, 2)).astype(dtype)
        _, _, terminated, truncated, _ = envs.step(actions)
        twin.step(actions)
        pending = terminated | truncated
    actions = rng.uniform(-1, 1, (num_envs, 2)).astype(dtype)
    poisoned = actions.copy()
    poisoned[row, column] = bad
    if pending[row]:
        a, b = envs.step(poisoned), twin.step(actions)
    else:
        with pytest.raises(ValueError, match=rf"actions\[{row}\] must be finite"):
            envs.step(poisoned)
        a, b = envs.step(actions), twin.step(actions)
    for x, y in zip(a[:4], b[:4]):
        assert np.asarray(x).tobytes() == np.asarray(y).tobytes()
    assert_vector_infos_equal(a[4], b[4])


@hypothesis_settings(VECTOR_ACTION_EXAMPLES)
@given(num_envs=st.integers(1, 4), tire=st.sampled_from(TIRES), slip=st.sampled_from(SLIPS),
       road=st.sampled_from([None, "straight", "circle"]), seed=st.integers(0, 2**31 - 1),
       data=st.data())
def test_vector_env_random_actions_finite_and_in_bounds(one_numba_thread, num_envs, tire, slip, road,
                                                        seed, data):
    """Arbitrary in-box action batches (repeated to fill the horizon) on a short road,
    with autoresets: batched observations in the batched space, finite rewards in
    bounds, finite info arrays, and each row ends only for a documented reason that
    its state bears out."""
    batches = data.draw(st.lists(st.lists(st.tuples(unit, unit), min_size=num_envs,
                                          max_size=num_envs), min_size=1, max_size=20))
    actions = np.array(batches, dtype=np.float32)
    envs = BicyclePlanarVectorEnv(num_envs=num_envs, max_episode_steps=HORIZON // 2, tire=tire,
                                  slip=slip, road=road, road_length=150.0)
    task = envs.task
    obs, _ = envs.reset(seed=seed)
    assert envs.observation_space.contains(obs)
    low = task.reward_weights.min_reward
    for k in range(HORIZON):
        obs, rewards, terminated, truncated, infos = envs.step(actions[k % len(actions)])
        assert obs.dtype == np.float32 and np.all(np.isfinite(obs))
        assert envs.observation_space.contains(obs)
        assert np.all(np.isfinite(rewards)) and np.all((low <= rewards) & (rewards <= 1.0))
        for key in INFO_KEYS:
            assert np.all(np.isfinite(np.asarray(infos[key], dtype=np.float64))), key
        for i in range(num_envs):
            info = {key: float(infos[key][i]) for key in INFO_KEYS}
            reason = TERMINATION_REASONS[infos["termination_code"][i]]
            assert reason == documented_reason(info, envs.road, task.max_sideslip)
            assert bool(terminated[i]) == (reason in DOCUMENTED_REASONS)
    envs.close()
