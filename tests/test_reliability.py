"""Reliability: no NaN, no crash, no drift, whatever an agent or a user throws at it.

Property-based (hypothesis) where it fits: arbitrary in-box action sequences from
arbitrary valid starts, arbitrary vehicles, bad reset options, bad vector actions.
Every property runs with ``derandomize=True`` and no example database, so a CI run
tests the same, bounded set of examples every time; the example counts are the
``*_EXAMPLES`` constants below. The rest: pickling, deep copies and subprocesses give
bit-identical continuations, the envs run under Gymnasium's AsyncVectorEnv and
Stable-Baselines3's SubprocVecEnv with the spawn and forkserver start methods, and
rendering and ``close()`` hold no resources they should not. The million-step and
10,000-frame memory checks are in ``benchmarks/soak.py``.
"""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import copy
import functools
import hashlib
import inspect
import math
import pickle
import re
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit
from hypothesis import HealthCheck, assume, given, settings, target
from hypothesis import strategies as st

import bicycle_env
from bicycle_env import BicyclePlanarEnv, BicyclePlanarVectorEnv, VehicleParams
from bicycle_env.dynamics import RK4_REAL_STABILITY_LIMIT, STATE_NAMES, low_speed_lateral_rate
from bicycle_env.task import INFO_KEYS, SPIN_MIN_SPEED, TERMINATION_REASONS
from bicycle_env.params import GRAVITY

# --- example counts (the whole file runs in 30-45 s on 2 shared cores) ---------------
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
DEFAULT_SUBSTEPS = _ENV_DEFAULTS["substeps"].default

TIRES = ("linear", "nonlinear")
SLIPS = ("small_angle", "exact")
ROADS = (None, "random", "straight", "circle", "double_lane_change")
#: The documented ways an episode can end (info["termination_reason"]).
DOCUMENTED_REASONS = ("off_lane", "spin_out", "road_end")


#: Multiplies every example count, for a deeper run than CI's:
#: ``BICYCLE_ENV_EXAMPLES_SCALE=20 python -m pytest tests/test_reliability.py``.
EXAMPLES_SCALE = int(os.environ.get("BICYCLE_ENV_EXAMPLES_SCALE", "1"))


def _settings(examples: int):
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
    for key in INFO_KEYS:
        value = info[key]
        assert type(value) is float and math.isfinite(value), (key, value)
    assert info["termination_reason"] in TERMINATION_REASONS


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
    reason = info["termination_reason"]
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


@_settings(ACTION_EXAMPLES)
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
        assert steps < HORIZON and info["termination_reason"] == reason, (kwargs, info)


# ======================================================================================
# Arbitrary vehicles
# ======================================================================================

#: Cornering stiffness per unit static axle load [1/rad]: 3 is a soft truck tire, 25
#: a stiff racing tire; drawn independently front and rear, so a vehicle can
#: understeer or oversteer strongly.
CORNERING_COEFFICIENT = (3.0, 25.0)
MASS_RANGE = (600.0, 40000.0)   # kg: a light car to a 40 t truck


@st.composite
def vehicles(draw):
    """A valid VehicleParams over the range of road vehicles, with the wheelbase, yaw
    inertia and tire stiffnesses scaled plausibly with the mass."""
    log_mass = draw(st.floats(math.log(MASS_RANGE[0]), math.log(MASS_RANGE[1])))
    mass = math.exp(log_mass)
    # Wheelbase ~2.3 m at 600 kg to ~6.6 m at 40 t (m^(1/4)), +-15 %.
    wheelbase = 2.3 * (mass / MASS_RANGE[0]) ** 0.25 * draw(st.floats(0.85, 1.15))
    a = draw(st.floats(0.3, 0.7)) * wheelbase
    b = wheelbase - a
    load_front = b * mass * GRAVITY / wheelbase
    load_rear = a * mass * GRAVITY / wheelbase
    return VehicleParams(
        mass=mass,
        yaw_inertia=mass * a * b * draw(st.floats(0.6, 1.4)),  # dynamic index 0.6 to 1.4
        a=a,
        b=b,
        cornering_stiffness_front=draw(st.floats(*CORNERING_COEFFICIENT)) * load_front,
        cornering_stiffness_rear=draw(st.floats(*CORNERING_COEFFICIENT)) * load_rear,
        wheel_radius_front=draw(st.floats(0.25, 0.6)),
        wheel_radius_rear=draw(st.floats(0.25, 0.6)),
        mu=draw(st.floats(0.1, 1.5)),
        shape_factor=draw(st.floats(0.0, 2.0, exclude_min=True)),
        slip_speed_floor=draw(st.sampled_from((0.5, 1.0, 2.0))),
    )


def _stable_env(params, **kwargs):
    """The env for ``params``; a vehicle too stiff for the default RK4 step must be
    refused with a message giving the (tight) number of substeps that does."""
    try:
        return BicyclePlanarEnv(params=params, **kwargs)
    except ValueError as error:
        message = str(error)
        assert "substeps" in message, message
        needed = int(re.search(r"substeps >= (\d+)", message).group(1))
        dt = DEFAULT_DT
        rate = low_speed_lateral_rate(params)
        assert rate * dt / DEFAULT_SUBSTEPS > RK4_REAL_STABILITY_LIMIT
        assert needed % 2 == 0
        assert rate * dt / needed <= RK4_REAL_STABILITY_LIMIT < rate * dt / (needed - 2)
        with pytest.raises(ValueError, match="substeps"):
            BicyclePlanarEnv(params=params, substeps=needed - 2, **kwargs)
        return BicyclePlanarEnv(params=params, substeps=needed, **kwargs)


@_settings(VEHICLE_EXAMPLES)
@given(params=vehicles(), tire=st.sampled_from(TIRES), slip=st.sampled_from(SLIPS),
       start_speed=st.floats(0.0, MAX_START_SPEED), seed=st.integers(0, 2**31 - 1))
def test_arbitrary_vehicles_run_full_episodes_finite(params, tire, slip, start_speed, seed):
    """Any plausible vehicle, open loop and on a road, full steer and full torque
    then random (uniform and bang-bang) actions for a whole 1000-step episode: every
    value stays finite. An oversteering vehicle above its critical speed may spin
    (and on a road terminate), but never overflows."""
    rng = np.random.default_rng(seed)
    uniform = rng.uniform(-1.0, 1.0, size=(EPISODE_STEPS, 2)).astype(np.float32)
    bang = rng.choice(np.array([-1.0, 1.0], dtype=np.float32), size=(EPISODE_STEPS, 2))
    full = np.ones(2, dtype=np.float32)
    for road in (None, "random"):
        raw = _stable_env(params, tire=tire, slip=slip, road=road)
        env = TimeLimit(raw, max_episode_steps=EPISODE_STEPS)
        for policy in (lambda k: full, lambda k: uniform[k] if k % 2 else bang[k]):
            obs, info = env.reset(seed=seed, options={"state": {"vx": start_speed}})
            check_observation(env, obs)
            check_info(info)
            run_episode(env, policy, EPISODE_STEPS)


def test_stiff_light_vehicle_is_refused_and_finite_with_enough_substeps():
    """Found by the property above: a 600 kg car with a stiff front axle, a soft rear
    one and a small yaw inertia (critical speed 5 m/s) overflowed in the open-loop
    episode at 4 substeps (vx 2e184 m/s after 1000 steps, NaN at step 1122): its
    lateral modes below the slip speed floor decay at 502 1/s, too fast for a 12.5 ms
    RK4 step. The env refuses it and it runs finite at the substeps it names."""
    wheelbase, mass = 2.5, 600.0
    a = 0.7 * wheelbase
    b = wheelbase - a
    params = VehicleParams(mass=mass, yaw_inertia=0.5 * mass * a * b, a=a, b=b,
                           cornering_stiffness_front=30.0 * b * mass * GRAVITY / wheelbase,
                           cornering_stiffness_rear=1.0 * a * mass * GRAVITY / wheelbase,
                           wheel_radius_front=0.25, wheel_radius_rear=0.25)
    with pytest.raises(ValueError, match=r"substeps=4 is too few .* substeps >= 10"):
        BicyclePlanarEnv(params=params, road=None)
    env = TimeLimit(BicyclePlanarEnv(params=params, road=None, substeps=10), EPISODE_STEPS)
    env.reset(options={"state": {"vx": 40.0}})
    action = np.array([0.3, 1.0], dtype=np.float32)
    run_episode(env, lambda k: action, EPISODE_STEPS)
    # the report's vehicle keeps a margin of almost 2 at the default step
    assert low_speed_lateral_rate(VehicleParams()) * 0.05 / 4 < RK4_REAL_STABILITY_LIMIT / 1.8


def test_light_car_on_ice_spun_up_by_full_torque_stays_finite():
    """Found by the property above: a 625 kg car with 0.25 m front wheels on mu = 0.25,
    open loop (road=None never terminates), full steer and full torque. With the drive
    force Q/R unlimited it spun up without bound (6 rad/s^2) until RK4 diverged (NaN at
    step 958, |r| 305 rad/s); the nonlinear tire now limits the drive force to mu Fz
    (dynamics.drive_force) and the car circles at under 2 rad/s."""
    params = VehicleParams(mass=625.0, yaw_inertia=545.0, a=1.6, b=0.73,
                           cornering_stiffness_front=5750.0, cornering_stiffness_rear=12640.0,
                           wheel_radius_front=0.25, wheel_radius_rear=0.5, mu=0.25,
                           shape_factor=1.0, slip_speed_floor=0.5)
    env = TimeLimit(BicyclePlanarEnv(params=params, tire="nonlinear", road=None), EPISODE_STEPS)
    env.reset(options={"state": {"vx": 0.0}})
    full = np.ones(2, dtype=np.float32)
    run_episode(env, lambda k: full, EPISODE_STEPS)
    raw = env.unwrapped
    raw.reset(options={"state": {"vx": 0.0}})
    yaw_rates = [raw.step(full)[4]["yaw_rate"] for _ in range(EPISODE_STEPS)]
    assert np.all(np.isfinite(yaw_rates)) and np.max(np.abs(yaw_rates)) < 5.0


_PARAM_FIELDS = tuple(f for f in VehicleParams.__dataclass_fields__)
#: Values no field accepts: not positive, not finite, or not a real number.
bad_field_values = st.one_of(
    st.floats(max_value=0.0),                                       # 0, -0.0, negatives, -inf
    st.sampled_from([math.nan, math.inf, np.float64("nan"), np.float32("inf"),
                     np.float32(-1.0), np.int64(0), np.int32(-3)]),
    st.integers(max_value=0),
    st.booleans(), st.sampled_from([np.True_, np.False_]),
    st.none(), st.text(max_size=5), st.complex_numbers(max_magnitude=10),
    st.lists(st.floats(1.0, 2.0), max_size=2),
)


@_settings(INVALID_VEHICLE_EXAMPLES)
@given(params=vehicles(), field=st.sampled_from(_PARAM_FIELDS), bad=bad_field_values)
def test_invalid_vehicle_refused_naming_the_field(params, field, bad):
    """One bad field in an otherwise valid vehicle, at construction and through
    ``replace``: ValueError naming the field."""
    kwargs = {f: getattr(params, f) for f in _PARAM_FIELDS}
    with pytest.raises(ValueError, match=rf"VehicleParams\.{field}\b"):
        VehicleParams(**{**kwargs, field: bad})
    with pytest.raises(ValueError, match=rf"VehicleParams\.{field}\b"):
        params.replace(**{field: bad})


@_settings(INVALID_VEHICLE_EXAMPLES // 3)
@given(params=vehicles(), field=st.sampled_from(_PARAM_FIELDS),
       dtype=st.sampled_from([np.float16, np.float32, np.float64, np.int64]))
def test_numpy_scalar_fields_accepted_as_plain_floats(params, field, dtype):
    """Numpy scalars are real numbers: accepted, stored as float, equal vehicle."""
    with np.errstate(over="ignore"):  # a float16 beyond 65504 becomes inf: assumed away
        value = dtype(getattr(params, field))
    # Rounding to the dtype may leave the valid range (an int of 0.3 m, a float16
    # beyond 65504): those are invalid values, tested above.
    assume(math.isfinite(float(value)) and float(value) > 0)
    assume(field != "shape_factor" or float(value) <= 2.0)
    other = params.replace(**{field: value})
    assert type(getattr(other, field)) is float
    assert getattr(other, field) == float(value)


# ======================================================================================
# Pickling, deep copies and other processes: identical continuations
# ======================================================================================

def _cloudpickle():
    return pytest.importorskip("cloudpickle")


DUMPERS = {
    "pickle": lambda env: pickle.loads(pickle.dumps(env)),
    "cloudpickle": lambda env: _cloudpickle().loads(_cloudpickle().dumps(env)),
    "deepcopy": copy.deepcopy,
}


def transition_bytes(obs, reward, terminated, truncated, info) -> bytes:
    """Everything a step returned, as bytes: equal bytes are a bit-identical step."""
    values = np.array([info[k] for k in INFO_KEYS] + [reward], dtype=np.float64)
    return b"".join([np.asarray(obs).tobytes(), values.tobytes(),
                     bytes([bool(terminated), bool(truncated)]),
                     info["termination_reason"].encode()])


def step_both(a, b, actions) -> int:
    """Step ``a`` and ``b`` through ``actions``, resetting each (unseeded, so from
    its own np_random) when it ends; every step must be bit-identical. Returns the
    number of episodes that ended."""
    ended = 0
    for action in actions:
        ra = a.step(action)
        rb = b.step(action)
        assert transition_bytes(*ra) == transition_bytes(*rb)
        if ra[2] or ra[3]:
            ended += 1
            oa, ia = a.reset()
            ob, ib = b.reset()
            assert oa.tobytes() == ob.tobytes() and ia == ib
    return ended


@pytest.mark.parametrize("rendered", [False, True], ids=["no_renderer", "rendered"])
@pytest.mark.parametrize("dumper", DUMPERS)
@pytest.mark.parametrize("env_id", ["BicyclePlanar-v0", "BicyclePlanarNonlinear-v0"])
def test_copy_mid_episode_continues_bit_identically(env_id, dumper, rendered):
    """A mid-episode pickle / cloudpickle / deepcopy of a ``gym.make`` env (wrappers,
    TimeLimit count and np_random included, with or without a renderer) continues
    exactly as the original, through terminations and unseeded resets."""
    env = gym.make(env_id, render_mode="rgb_array" if rendered else None, max_episode_steps=150)
    env.reset(seed=21)
    rng = np.random.default_rng(21)
    for _ in range(37):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        if terminated or truncated:
            env.reset()
    if rendered:
        env.render()
    clone = DUMPERS[dumper](env)
    if rendered:
        assert np.array_equal(clone.render(), env.render())
    # Aggressive actions, so that episodes end and the resets draw from np_random.
    ended = step_both(env, clone, rng.uniform(-1, 1, (400, 2)).astype(np.float32))
    assert ended >= 2
    clone.close()
    env.close()


@pytest.mark.parametrize("dumper", ["pickle", "deepcopy"])
def test_vector_env_copy_mid_episode_continues_bit_identically(one_numba_thread, dumper):
    envs = BicyclePlanarVectorEnv(num_envs=3, max_episode_steps=80)
    envs.reset(seed=4)
    rng = np.random.default_rng(4)
    for _ in range(30):
        envs.step(rng.uniform(-1, 1, (3, 2)).astype(np.float32))
    clone = DUMPERS[dumper](envs)
    ended = 0
    for _ in range(200):
        actions = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        a, b = envs.step(actions), clone.step(actions)
        for x, y in zip(a[:4], b[:4]):
            assert np.asarray(x).tobytes() == np.asarray(y).tobytes()
        assert_vector_infos_equal(a[4], b[4])
        ended += int(np.sum(a[2] | a[3]))
    assert ended >= 3
    envs.close()
    clone.close()


def rollout_digest(env_id: str = "BicyclePlanar-v0", seed: int = 3, steps: int = 600,
                   vector: bool = False) -> str:
    """SHA-256 of a seeded random-action rollout with autoresets: every observation,
    reward, flag and info value (the single env through ``gym.make``, or the native
    vector env with 3 vehicles)."""
    digest = hashlib.sha256()
    rng = np.random.default_rng(seed)
    if vector:
        envs = BicyclePlanarVectorEnv(num_envs=3, max_episode_steps=100)
        obs, _ = envs.reset(seed=seed)
        digest.update(obs.tobytes())
        for _ in range(steps // 2):  # 3 vehicles: 900 transitions for the default 600
            obs, rewards, terminated, truncated, infos = envs.step(
                rng.uniform(-1, 1, (3, 2)).astype(np.float32))
            for array in (obs, rewards, terminated, truncated) + tuple(
                    np.asarray(infos[k], dtype=np.float64) for k in INFO_KEYS):
                digest.update(np.ascontiguousarray(array).tobytes())
            digest.update("|".join(map(str, infos["termination_reason"])).encode())
        return digest.hexdigest()
    env = gym.make(env_id, max_episode_steps=100)
    obs, _ = env.reset(seed=seed)
    digest.update(obs.tobytes())
    for _ in range(steps):
        step = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        digest.update(transition_bytes(*step))
        if step[2] or step[3]:
            obs, _ = env.reset()
            digest.update(obs.tobytes())
    return digest.hexdigest()


def test_rollouts_identical_across_runs_and_processes():
    """The same seeded rollouts hash the same twice in this process and in a fresh
    interpreter with another hash seed and one numba thread (the vector env's
    parallel loop must not change a bit)."""
    cases = [("BicyclePlanar-v0", False), ("BicyclePlanarNonlinear-v0", False),
             ("BicyclePlanar-v0", True)]
    here = [rollout_digest(env_id, vector=vector) for env_id, vector in cases]
    assert here == [rollout_digest(env_id, vector=vector) for env_id, vector in cases]
    assert here[0] != here[1]  # the digest does see the tire model
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import test_reliability as t\n"
        f"for env_id, vector in {cases!r}: print(t.rollout_digest(env_id, vector=vector))\n"
    )
    env = {**os.environ, "PYTHONHASHSEED": "12345", "NUMBA_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", code, os.path.dirname(__file__)],
                         capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == here


# ======================================================================================
# Multiprocessing vector envs
# ======================================================================================

#: Env factories that pickle by reference: a spawned worker imports gymnasium only,
#: and the "module:id" form makes it import bicycle_env, which registers the ids.
PREFIXED_FNS = [functools.partial(gym.make, "bicycle_env:BicyclePlanar-v0"),
                functools.partial(gym.make, "bicycle_env:BicyclePlanarNonlinear-v0")]


def make_after_import():
    """The plain id, after importing the package in the worker (SB3 style)."""
    import bicycle_env  # noqa: F401  (registers the ids in this process)

    return gym.make("BicyclePlanarNonlinear-v0")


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


@pytest.mark.parametrize("context", ["spawn", "forkserver"])
def test_async_vector_env_equals_sync_vector_env(context):
    """AsyncVectorEnv workers (spawned or forkserver'd) register the ids and step
    exactly as SyncVectorEnv does with the same seeds, autoresets included."""
    rng = np.random.default_rng(8)
    actions = rng.uniform(-1, 1, (150, N_WORKERS, 2)).astype(np.float32)
    async_envs = gym.vector.AsyncVectorEnv(PREFIXED_FNS, context=context)
    sync_envs = gym.vector.SyncVectorEnv(PREFIXED_FNS)
    try:
        assert async_envs.get_attr("tire") == ("linear", "nonlinear")
        a_obs, a_info = async_envs.reset(seed=8)
        s_obs, s_info = sync_envs.reset(seed=8)
        assert a_obs.tobytes() == s_obs.tobytes()
        assert_vector_infos_equal(a_info, s_info)
        ended = 0
        for action in actions:
            a, s = async_envs.step(action), sync_envs.step(action)
            for x, y in zip(a[:4], s[:4]):
                assert np.asarray(x).tobytes() == np.asarray(y).tobytes()
            assert_vector_infos_equal(a[4], s[4])
            ended += int(np.sum(a[2] | a[3]))
        assert ended >= 2  # the autoreset path ran
    finally:
        async_envs.close()
        sync_envs.close()


@pytest.mark.parametrize("context", ["spawn", "forkserver"])
def test_sb3_subproc_vec_env_equals_dummy_vec_env(context):
    vec_env = pytest.importorskip("stable_baselines3.common.vec_env")
    rng = np.random.default_rng(9)
    actions = rng.uniform(-1, 1, (150, N_WORKERS, 2)).astype(np.float32)
    fns = [make_after_import, PREFIXED_FNS[0]]
    subproc = vec_env.SubprocVecEnv(fns, start_method=context)
    dummy = vec_env.DummyVecEnv(fns)
    try:
        assert subproc.get_attr("tire") == ["nonlinear", "linear"]
        subproc.seed(9)
        dummy.seed(9)
        assert subproc.reset().tobytes() == dummy.reset().tobytes()
        done_count = 0
        for action in actions:
            (p_obs, p_rew, p_done, p_info), (d_obs, d_rew, d_done, d_info) = \
                subproc.step(action), dummy.step(action)
            assert p_obs.tobytes() == d_obs.tobytes()
            # DummyVecEnv keeps rewards in a float32 buffer, SubprocVecEnv stacks floats.
            assert np.array_equal(p_rew.astype(d_rew.dtype), d_rew) and np.array_equal(p_done, d_done)
            for pi, di in zip(p_info, d_info):
                assert [pi[k] for k in INFO_KEYS] == [di[k] for k in INFO_KEYS]
                assert pi["termination_reason"] == di["termination_reason"]
            done_count += int(p_done.sum())
        assert done_count >= 2
    finally:
        subproc.close()
        dummy.close()


# ======================================================================================
# Resources
# ======================================================================================

def test_rgb_array_rendering_reuses_its_surface_and_opens_no_window(monkeypatch):
    """A few hundred rgb_array frames (through resets) draw on one off-screen surface:
    no pygame surface is made per frame, and no display is opened."""
    pygame = pytest.importorskip("pygame")
    env = gym.make("BicyclePlanar-v0", render_mode="rgb_array", max_episode_steps=120)
    env.reset(seed=0)
    env.render()
    renderer = env.unwrapped._renderer
    surface = renderer._surf
    made = []

    class CountingSurface(pygame.Surface):
        def __init__(self, *args, **kwargs):
            made.append(args)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(pygame, "Surface", CountingSurface)
    rng = np.random.default_rng(0)
    frames = 0
    for _ in range(300):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-0.3, 1.0, 2).astype(np.float32))
        if terminated or truncated:
            env.reset()
        frame = env.render()
        assert frame.shape == (renderer.height, renderer.width, 3)
        frames += 1
    assert env.unwrapped._renderer is renderer and renderer._surf is surface
    # The text background may grow a few times as the speed text widens; never per frame.
    assert len(made) <= 3, made
    assert pygame.display.get_surface() is None
    env.close()
    env.close()


def test_closed_env_can_be_used_again_and_closed_again():
    """close() twice, then the env resets, steps and renders again (a new renderer),
    and closes twice again."""
    pytest.importorskip("pygame")
    env = gym.make("BicyclePlanar-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    env.close()
    env.close()
    assert env.unwrapped._renderer is None
    env.reset(seed=0)
    obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    assert np.all(np.isfinite(obs)) and env.render().ndim == 3
    env.close()
    env.close()


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_vector_env_close_is_idempotent(render_mode):
    if render_mode is not None:
        pytest.importorskip("pygame")
    envs = BicyclePlanarVectorEnv(num_envs=2, render_mode=render_mode)
    envs.reset(seed=0)
    envs.step(np.zeros((2, 2), dtype=np.float32))
    if render_mode is not None:
        assert envs.render().ndim == 3
    envs.close()
    envs.close()
    assert envs.closed and envs._renderer is None


# ======================================================================================
# Reset options
# ======================================================================================

finite_number = st.floats(-50.0, 50.0)
state_key = st.sampled_from(STATE_NAMES)
#: Values a state entry must refuse, each with the word its message must contain.
non_finite_values = st.sampled_from([math.nan, math.inf, -math.inf, np.float64("nan"),
                                     np.float32("inf"), np.float16("-inf"), 10**400, -(10**400)])
non_number_values = st.one_of(
    st.booleans(), st.sampled_from([np.True_, np.False_]), st.none(),
    st.text(max_size=4), st.binary(max_size=3), st.complex_numbers(max_magnitude=5),
    st.lists(finite_number, max_size=2), st.dictionaries(state_key, finite_number, max_size=2),
    st.just(np.array([1.0, 2.0])),
)


@st.composite
def bad_options(draw):
    """(options, pattern): reset options the env must refuse, and what its message
    must say."""
    kind = draw(st.sampled_from(["not_dict", "unknown_option", "state_not_dict",
                                 "unknown_state_key", "non_finite", "not_number"]))
    good = draw(st.dictionaries(state_key, finite_number, max_size=3))
    if kind == "not_dict":
        return draw(st.one_of(st.lists(st.integers(), max_size=2), st.text(min_size=1, max_size=3),
                              st.integers(), st.just(("state", {})))), "options must be a dict"
    if kind == "unknown_option":
        key = draw(st.one_of(st.text(max_size=6), st.integers()).filter(lambda k: k != "state"))
        return {key: draw(st.none() | st.just({})), "state": good}, "unknown reset option"
    if kind == "state_not_dict":
        value = draw(st.one_of(st.lists(finite_number, max_size=3), st.text(max_size=3),
                               st.floats(), st.booleans(), st.just((("vx", 1.0),))))
        return {"state": value}, r"options\['state'\] must be a dict"
    if kind == "unknown_state_key":
        key = draw(st.one_of(st.text(max_size=8), st.integers()).filter(lambda k: k not in STATE_NAMES))
        return {"state": {**good, key: 1.0}}, "unknown state key"
    key = draw(state_key)
    if kind == "non_finite":
        return {"state": {**good, key: draw(non_finite_values)}}, rf"\['{key}'\] must be finite"
    return {"state": {**good, key: draw(non_number_values)}}, rf"\['{key}'\] must be a number"


def _started_env(tire="linear"):
    env = gym.make("BicyclePlanar-v0", tire=tire)
    env.reset(seed=5)
    env.step(np.array([0.2, 0.3], dtype=np.float32))
    return env


@_settings(BAD_OPTIONS_EXAMPLES)
@given(case=bad_options())
def test_bad_reset_options_refused_and_nothing_changes(case):
    """A bad options dict raises ValueError with a clear message, and changes
    nothing: the episode goes on exactly as an untouched twin's, and the next
    unseeded reset draws the same episode."""
    options, pattern = case
    env, twin = _started_env(), _started_env()
    with pytest.raises(ValueError, match=pattern):
        env.reset(options=options)
    with pytest.raises(ValueError, match=pattern):
        env.reset(seed=99, options=options)  # the seed must not be taken either
    action = np.array([-0.1, 0.5], dtype=np.float32)
    assert transition_bytes(*env.step(action)) == transition_bytes(*twin.step(action))
    a, b = env.reset(), twin.reset()
    assert a[0].tobytes() == b[0].tobytes() and a[1] == b[1]


numpy_numbers = st.one_of(
    finite_number.map(np.float64), finite_number.map(np.float32), finite_number.map(np.float16),
    st.integers(-50, 50).map(np.int64), st.integers(-50, 50).map(np.int8),
    st.integers(0, 50).map(np.uint16), finite_number.map(np.array),  # a 0-d array too
    st.integers(-50, 50), finite_number,
)


@_settings(GOOD_OPTIONS_EXAMPLES)
@given(state=st.dictionaries(state_key, numpy_numbers, max_size=6),
       road=st.sampled_from([None, "straight", "random"]))
def test_numeric_reset_state_accepted_as_given(state, road):
    """Python and numpy numbers (any float or int dtype, 0-d arrays) are accepted and
    the episode starts exactly at their float values."""
    env = BicyclePlanarEnv(road=road)
    obs, info = env.reset(seed=1, options={"state": state})
    check_observation(env, obs)
    check_info(info)
    for key, value in state.items():
        assert info[key] == float(value)


def test_numpy_float32_speed_accepted_and_bool_speed_refused():
    """{"vx": np.float32(3)} is a speed; {"vx": True} is not (float(True) would have
    made it 1 m/s, and "3" 3 m/s, before this was checked)."""
    env = BicyclePlanarEnv(road="straight")
    _, info = env.reset(options={"state": {"vx": np.float32(3)}})
    assert info["vx"] == 3.0 and type(info["vx"]) is float
    for value in (True, False, np.True_, "3", b"3"):
        with pytest.raises(ValueError, match=r"options\['state'\]\['vx'\] must be a number"):
            env.reset(options={"state": {"vx": value}})
    with pytest.raises(ValueError, match="must be finite"):
        env.reset(options={"state": {"vx": 10**400}})  # not OverflowError
    # empty or absent state: the documented start
    assert env.reset(seed=0, options={"state": {}})[1]["vx"] == env.target_speed
    env.reset(seed=0, options={"state": None})
    env.reset(seed=0, options={})


# ======================================================================================
# The native vector env
# ======================================================================================

@_settings(VECTOR_BAD_ACTION_EXAMPLES)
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


@_settings(VECTOR_ACTION_EXAMPLES)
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
            reason = str(infos["termination_reason"][i])
            assert reason == documented_reason(info, envs.road, task.max_sideslip)
            assert bool(terminated[i]) == (reason in DOCUMENTED_REASONS)
    envs.close()
