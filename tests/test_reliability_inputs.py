"""Reliability under what a user configures: arbitrary vehicles run full episodes
finite, invalid vehicles and bad reset options are refused naming the bad thing and
changing nothing."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit
from hypothesis import assume, given
from hypothesis import strategies as st

from bicycle_env import BicyclePlanarEnv, VehicleParams
from bicycle_env.envs.spec import MIN_DEFAULT_SUBSTEPS
from bicycle_env.vehicle.dynamics import (
    RK4_REAL_STABILITY_LIMIT,
    STATE_NAMES,
    low_speed_lateral_rate,
)
from bicycle_env.vehicle.params import FIELD_MAXIMA, GRAVITY, NONNEGATIVE_FIELDS, SIGNED_FIELDS

from reliability import (  # the shared checks and settings
    BAD_OPTIONS_EXAMPLES,
    DEFAULT_DT,
    EPISODE_STEPS,
    GOOD_OPTIONS_EXAMPLES,
    INVALID_VEHICLE_EXAMPLES,
    MAX_START_SPEED,
    SLIPS,
    TIRES,
    VEHICLE_EXAMPLES,
    hypothesis_settings,
    check_info,
    check_observation,
    run_episode,
    transition_bytes,
)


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
        # (from 1e-6: below about 1e-300 a derived Magic Formula B overflows, refused)
        shape_factor=draw(st.floats(1e-6, 2.0)),
        slip_speed_floor=draw(st.sampled_from((0.5, 1.0, 2.0))),
        # the Magic Formula's factors: 0 (derived) or a value of their range
        mf_b_front=draw(st.one_of(st.just(0.0), st.floats(2.0, 30.0))),
        mf_c_rear=draw(st.one_of(st.just(0.0), st.floats(0.5, 2.0))),
        mf_e_front=draw(st.floats(-3.0, 1.0)),
    )


def _stable_env(params, **kwargs):
    """The env for ``params`` at the default substeps: 4, or for a vehicle too stiff
    for that RK4 step the tight even count that integrates it stably, which is also
    the count the refusal of a given 4 names."""
    env = BicyclePlanarEnv(params=params, **kwargs)
    dt = DEFAULT_DT
    rate = low_speed_lateral_rate(params)
    assert env.substeps % 2 == 0 and env.substeps >= MIN_DEFAULT_SUBSTEPS
    assert rate * dt / env.substeps <= RK4_REAL_STABILITY_LIMIT
    if env.substeps > MIN_DEFAULT_SUBSTEPS:
        needed = env.substeps
        assert RK4_REAL_STABILITY_LIMIT < rate * dt / (needed - 2)
        with pytest.raises(ValueError, match=rf"substeps >= {needed}\b"):
            BicyclePlanarEnv(params=params, substeps=MIN_DEFAULT_SUBSTEPS, **kwargs)
        with pytest.raises(ValueError, match="substeps"):
            BicyclePlanarEnv(params=params, substeps=needed - 2, **kwargs)
    return env


@hypothesis_settings(VEHICLE_EXAMPLES)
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
        BicyclePlanarEnv(params=params, road=None, substeps=4)
    assert BicyclePlanarEnv(params=params, road=None).substeps == 10  # the default: what it needs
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


def _is_real(value) -> bool:
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, float, np.integer, np.floating))


def _is_real_zero(value) -> bool:
    return (not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, float, np.integer, np.floating))
            and value == 0)


@pytest.mark.parametrize("field", NONNEGATIVE_FIELDS)
def test_fields_that_may_be_absent_accept_zero_and_refuse_negatives(field):
    assert getattr(VehicleParams().replace(**{field: 0.0}), field) == 0.0
    assert getattr(VehicleParams().replace(**{field: -0.0}), field) == 0.0
    with pytest.raises(ValueError, match=rf"VehicleParams\.{field} must be >= 0"):
        VehicleParams().replace(**{field: -1e-9})


@hypothesis_settings(INVALID_VEHICLE_EXAMPLES)
@given(params=vehicles(), field=st.sampled_from(_PARAM_FIELDS), bad=bad_field_values)
def test_invalid_vehicle_refused_naming_the_field(params, field, bad):
    """One bad field in an otherwise valid vehicle, at construction and through
    ``replace``: ValueError naming the field."""
    # Zero is a valid value of the fields that may be absent (no drag, a CG on the ground).
    assume(not (field in NONNEGATIVE_FIELDS and _is_real_zero(bad)))
    # The Magic Formula's E takes any finite real up to its maximum.
    assume(not (field in SIGNED_FIELDS and _is_real(bad) and math.isfinite(bad) and bad <= FIELD_MAXIMA[field]))
    kwargs = {f: getattr(params, f) for f in _PARAM_FIELDS}
    with pytest.raises(ValueError, match=rf"VehicleParams\.{field}\b"):
        VehicleParams(**{**kwargs, field: bad})
    with pytest.raises(ValueError, match=rf"VehicleParams\.{field}\b"):
        params.replace(**{field: bad})


@hypothesis_settings(INVALID_VEHICLE_EXAMPLES // 3)
@given(params=vehicles(), field=st.sampled_from(_PARAM_FIELDS),
       dtype=st.sampled_from([np.float16, np.float32, np.float64, np.int64]))
def test_numpy_scalar_fields_accepted_as_plain_floats(params, field, dtype):
    """Numpy scalars are real numbers: accepted, stored as float, equal vehicle."""
    with np.errstate(over="ignore"):  # a float16 beyond 65504 becomes inf: assumed away
        value = dtype(getattr(params, field))
    # Rounding to the dtype may leave the valid range (an int of 0.3 m, a float16
    # beyond 65504): those are invalid values, tested above.
    assume(math.isfinite(float(value)) and float(value) > 0)
    assume(float(value) <= FIELD_MAXIMA.get(field, math.inf))
    other = params.replace(**{field: value})
    assert type(getattr(other, field)) is float
    assert getattr(other, field) == float(value)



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


@hypothesis_settings(BAD_OPTIONS_EXAMPLES)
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


@hypothesis_settings(GOOD_OPTIONS_EXAMPLES)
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
    assert info["vx"] == 3.0 and type(info["vx"]) is np.float64
    for value in (True, False, np.True_, "3", b"3"):
        with pytest.raises(ValueError, match=r"options\['state'\]\['vx'\] must be a number"):
            env.reset(options={"state": {"vx": value}})
    with pytest.raises(ValueError, match="must be finite"):
        env.reset(options={"state": {"vx": 10**400}})  # not OverflowError
    # empty or absent state: the documented start
    assert env.reset(seed=0, options={"state": {}})[1]["vx"] == env.target_speed
    env.reset(seed=0, options={"state": None})
    env.reset(seed=0, options={})
