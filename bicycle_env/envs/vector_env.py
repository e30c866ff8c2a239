"""A native batched :class:`gymnasium.vector.VectorEnv` of the bicycle-model envs.

All vehicles step in one compiled, multi-threaded call (``run_batch`` of
:func:`batch_kernels`, made for the env's tire and slip models): blocks of
``block.BLOCK_SIZE`` vehicles, each run through the block kernels of
:mod:`bicycle_env.core.lane_keeping` (``step_block``, ``reset_block``), which the single
env runs on a block of one. Vehicles due for an autoreset are reset in the same
call: one episode key each, drawn from the sub-env's own generator (its
``seeding.np_random`` PCG64, compiled in ``episode_rng``), seeds the road
(``road.random_road_knots``) and the start (``lane_keeping.random_start_state``).
The equations, road, reward and observation are therefore exactly the single
env's, and sub-env ``i`` seeded with ``seed + i`` runs the same episodes as
``gymnasium.make_vec(..., vectorization_mode="sync")`` does, autoresets included.

Registered as the ``vector_entry_point`` of both ids::

    envs = gymnasium.make_vec("BicyclePlanar-v0", num_envs=4096,
                              vectorization_mode="vector_entry_point")
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Any, NamedTuple, Sequence

import numba
import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import literally, prange

from ..common.kernels import kernel
from ..core.block import BLOCK_SIZE, BUFFER_SIZE
from ..common.compile_notice import announce_cold_compile
from ..vehicle.distributions import VehicleDistribution, fields_rows
from ..vehicle.dynamics import N_STATE, S
from ..common.episode_rng import pcg64_episode_key, pcg64_words
from ..core.lane_keeping import (
    draw_episode,
    reset_block,
    step_block,
)
from ..vehicle.params import N_FIELDS, N_PARAMS, VehicleParams, from_mapping, vehicle_row
from .rendering import MAX_TRACE_POINTS, TopDownRenderer
from ..roads.road import Road
from ..core.layouts import (
    ALL_FEATURES,
    INFO_KEYS,
    N_INFO,
    ACTUATION_SIZE,
    RECORD_SIZE,
    START_SIZE,
    TERMINATION_REASONS,
    I,
    T,
    info_rows,
)
from .spec import (
    MAX_EPISODE_STEPS,
    LaneKeepingSpec,
    check_info_keys,
    check_numeric_info,
    check_reset_options,
    fields_features,
)

# numba's threading layer is its default (TBB, else OpenMP, else workqueue; set
# NUMBA_THREADING_LAYER to choose). workqueue's thread wake-ups are slow and erratic
# (docs/performance.md, "Many vehicles at once", has the measurements). Batches below
# PARALLEL_MIN_ENVS never start the threads.

# An object array, as Gymnasium's sync vector env batches string infos, so that the
# two give equal info dicts.
_REASONS = np.array(TERMINATION_REASONS, dtype=object)
#: The mask key beside each info key (SyncVectorEnv's ``_key``), made once.
_MASK_KEYS = tuple("_" + key for key in INFO_KEYS)
#: The keys ``reset(options=...)`` takes (a start state is the single env's option).
RESET_OPTIONS = ("reset_mask", "params")
#: Batches of at least this many vehicles step (and reset) on all numba threads by
#: default; smaller ones in the calling thread, where a parallel region would cost
#: more to start than a block or two take (benchmarks/vector_throughput.py).
PARALLEL_MIN_ENVS = 2 * BLOCK_SIZE


#: The shared renderer keeps the drawing arrays of this many sub-envs' roads (a few
#: hundred kB each on a generated road).
RENDER_ROADS_KEPT = 64


#: run_batch modes: step every row except those flagged, which are reset (a NEXT_STEP
#: autoreset step); step every row; reset the flagged rows only.
MODE_NEXT_STEP, MODE_STEP, MODE_RESET = range(3)


class Batch(NamedTuple):
    """The per-vehicle arrays of a batch, one row per sub-env, as run_batch takes
    them: ``records`` (n, RECORD_SIZE), ``actuations`` (n, ACTUATION_SIZE: the
    actuator and sensor state, core.layouts.ACT), ``params`` (n, N_PARAMS: each sub-env's
    vehicle; run_batch may get its first row alone, see there), ``status`` (n,)
    STATUS_* codes, ``elapsed`` (n,) steps, ``rng_words`` (n, 4) PCG64 states and
    ``fields`` (n, N_FIELDS: each vehicle's
    ``VehicleParams`` fields, of which ``params`` is the kernel row) and
    ``given_fields`` (n, N_FIELDS: the fields of a vehicle the row's next reset drives
    instead of its own or its drawn one, NaN in column 0 for none; that reset clears
    it; (0, N_FIELDS) until a vehicle is first given, so that a reset reads none of
    it: each reset's row would be a load that misses the cache). The roads are a separate core.road_kernels.RoadStack (numba's parallel loops take no tuple
    nested in a tuple)."""

    records: np.ndarray
    actuations: np.ndarray
    params: np.ndarray
    status: np.ndarray
    elapsed: np.ndarray
    rng_words: np.ndarray
    fields: np.ndarray
    given_fields: np.ndarray


class StepOutput(NamedTuple):
    """The arrays one run_batch call writes: ``obs`` (n, n_obs), ``rewards`` (n,),
    ``info`` (N_INFO, n), ``terminated`` and ``truncated`` (n,)."""

    obs: np.ndarray
    rewards: np.ndarray
    info: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray




@kernel()
def first_invalid_row(actions, n_action, mode, mask):
    """Index of the first row of ``actions`` that a ``mode`` step would step (see
    MODE_*) with a non-finite entry, or -1."""
    if mode == MODE_RESET:
        return -1
    for i in range(actions.shape[0]):
        if mode == MODE_NEXT_STEP and mask[i]:
            continue
        for k in range(n_action):
            if not np.isfinite(actions[i, k]):
                return i
    return -1


# --- batch drivers: blocks of BLOCK_SIZE vehicles, each run by the block kernels ---------

@kernel(inline="always")
def _collect_rows(mode, mask, lo, hi, step_rows, reset_rows):
    # Counters typed int64 from the start: a literal 0 would have numba compile the
    # block kernels they are passed to once more, for the literal type.
    n_step = np.int64(0)
    n_reset = np.int64(0)
    for i in range(lo, hi):
        if mode != MODE_STEP and mask[i]:
            reset_rows[n_reset] = i
            n_reset += 1
        elif mode != MODE_RESET:
            step_rows[n_step] = i
            n_step += 1
    return n_step, n_reset


#: The scratch of one block at a time, which a task of run_batch allocates once for
#: its blocks: floats, the block buffer and the start states; ints, the cursors and the
#: rows that step and that reset; and the episode stream's one word.
SCRATCH_FLOATS = BUFFER_SIZE + BLOCK_SIZE * START_SIZE
SCRATCH_INTS = 3 * BLOCK_SIZE
#: Tasks per numba thread in a parallel batch: enough for the threads to even out
#: blocks that take longer (more resets), few enough that each allocates its
#: scratch once for several blocks.
TASKS_PER_THREAD = 4


@kernel(inline="always")
def block_count(num_vehicles):
    """How many blocks of BLOCK_SIZE vehicles ``num_vehicles`` make (the last one
    partly filled)."""
    return (num_vehicles + BLOCK_SIZE - 1) // BLOCK_SIZE


def blocks_per_task(num_envs: int) -> int:
    """How many blocks each task of a parallel run_batch of ``num_envs`` vehicles
    steps: TASKS_PER_THREAD tasks for each of the most threads numba may run
    (``numba.config.NUMBA_NUM_THREADS``; fewer set by ``numba.set_num_threads`` take
    more tasks each). Not from ``numba.get_num_threads()``, which takes a lock on each
    call, nor inside run_batch, which numba then could not cache."""
    return max(1, block_count(num_envs) // (TASKS_PER_THREAD * numba.config.NUMBA_NUM_THREADS))


@kernel(inline="always")
def _run_blocks(first, last, mode, mask, actions, batch, roads, out, task, reset_config, nominal_state,
                max_episode_steps, distribution, tire_model, slip_model, on_lane_table, features):
    # Blocks first..last-1, in one scratch, zeroed: the phases that run on whole vectors
    # of slots (block.padded_slot_count) compute on slots no block has filled yet.
    floats = np.zeros(SCRATCH_FLOATS)
    ints = np.empty(SCRATCH_INTS, dtype=np.int64)
    stream = np.empty(1, dtype=np.uint64)
    for b in range(first, last):
        _run_block(b, mode, mask, actions, batch, roads, out, task, reset_config, nominal_state,
                   max_episode_steps, distribution, floats, ints, stream, tire_model, slip_model, on_lane_table,
                   features)


# Compiled without reference counting, as the block kernels are (lane_keeping): a block
# only borrows the batch's arrays and its task's scratch, and the threads would
# otherwise contend for the arrays' shared counts block after block.
@kernel(inner=True, error_model="numpy", _nrt=False)
def _run_block(b, mode, mask, actions, batch, roads, out, task, reset_config, nominal_state, max_episode_steps,
               distribution, floats, ints, stream, tire_model, slip_model, on_lane_table, features):
    literally(tire_model)
    literally(slip_model)
    literally(on_lane_table)
    literally(features)
    records = batch.records
    lo = b * BLOCK_SIZE
    hi = min(lo + BLOCK_SIZE, records.shape[0])
    buf = floats[:BUFFER_SIZE]
    cursors = ints[:BLOCK_SIZE]
    step_rows = ints[BLOCK_SIZE:2 * BLOCK_SIZE]
    reset_rows = ints[2 * BLOCK_SIZE:]
    n_step, n_reset = _collect_rows(mode, mask, lo, hi, step_rows, reset_rows)
    status = batch.status
    elapsed = batch.elapsed
    # Each array is bound to a name once: numba's parfor lowering drops a setitem on an
    # attribute of a tuple argument in a prange body (see docs/performance.md).
    rewards = out.rewards
    terminated = out.terminated
    truncated = out.truncated
    if n_step > 0:
        step_block(buf, n_step, step_rows, records, batch.actuations, batch.params, actions, task, roads, cursors,
                   out.obs, rewards, status, out.info, on_lane_table, tire_model, slip_model, features)
        for j in range(n_step):
            i = step_rows[j]
            elapsed[i] += 1
            terminated[i] = status[i] > 0
            truncated[i] = elapsed[i] >= max_episode_steps
    if n_reset > 0:
        # One episode key per reset from the sub-env's own generator, as the single env
        # draws it from np_random; the key seeds the episode's stream, which
        # lane_keeping.draw_episode draws from in the order both envs share (the road,
        # the vehicle, the start, the actuators and the noise; see episode_rng).
        states = floats[BUFFER_SIZE:].reshape((BLOCK_SIZE, START_SIZE))
        for j in range(n_reset):
            i = reset_rows[j]
            stream[0] = pcg64_episode_key(batch.rng_words[i])
            for k in range(START_SIZE):
                states[j, k] = nominal_state[k]
            draw_episode(stream, reset_config, task, roads, i, distribution, batch.fields[i], batch.params[i],
                         True, on_lane_table, features, states[j])
            if batch.given_fields.shape[0] > 0 and not math.isnan(batch.given_fields[i, 0]):
                given = batch.given_fields[i]
                # After the draw, which is made all the same: the start stays the same.
                fields = batch.fields[i]
                for k in range(N_FIELDS):
                    fields[k] = given[k]
                vehicle_row(fields, batch.params[i])
                given[0] = math.nan
            elapsed[i] = 0
            if mode == MODE_NEXT_STEP:
                # An autoreset step: no reward, not ended.
                rewards[i] = 0.0
                status[i] = 0
                terminated[i] = False
                truncated[i] = False
        reset_block(buf, n_reset, reset_rows, records, batch.actuations, batch.params, states, task, roads, cursors,
                    out.obs, out.info, on_lane_table, tire_model, slip_model, features)
    if mode == MODE_NEXT_STEP:
        for i in range(lo, hi):
            mask[i] = terminated[i] or truncated[i]


class BatchKernels(NamedTuple):
    """The vector env's compiled entry points for one pair of tire and slip models
    (:func:`batch_kernels`):

    * ``run_batch(mode, mask, actions, batch, roads, out, task, reset_config,
      nominal_state, max_episode_steps, distribution, blocks_per_task)``: one batched
      step on all numba threads (its docstring below);
    * ``run_batch_serial(...)``: the same without ``blocks_per_task``, in the calling
      thread (small batches: a parallel region costs more to start than they take)."""

    run_batch: Any
    run_batch_serial: Any


@functools.cache
def batch_kernels(tire_model: int, slip_model: int, on_lane_table: bool, features: int) -> BatchKernels:
    """The vector env's kernels for the ``TIRE_*`` and ``SLIP_*`` codes, the
    task's ``lane_table`` flag (which kind of start a reset draws) and its
    ``features`` code (``LaneKeepingSpec.kernel_features``), each combination
    compiled (and cached on disk, keyed by them) on its first use alone: an env on
    generated roads does not compile the lane table's start, nor one on real roads
    the generated roads'."""

    @kernel(error_model="numpy", parallel=True)
    def run_batch(mode, mask, actions, batch, roads, out, task, reset_config, nominal_state, max_episode_steps,
                  distribution, blocks_per_task):
        """One batched step of the vehicles of ``batch`` (a Batch) on their roads of
        ``roads`` (a RoadStack), in blocks of BLOCK_SIZE vehicles, ``blocks_per_task``
        blocks per task on all numba threads (blocks_per_task()), writing ``out`` (a
        StepOutput). ``batch.params`` may be the one row that every row drives (the
        kernels then read it for all; it must not be with a distribution or given
        vehicles, which write a row's own).

        ``mode`` (MODE_*) says which rows step and which reset (``mask`` flags the resets;
        in MODE_NEXT_STEP it is the autoreset flags and receives the next ones). A row that
        steps applies ``actions[i]`` to its vehicle ``batch.params[i]`` and gets its reward
        and STATUS_* code in ``out.rewards``/``batch.status``, one more step in
        ``batch.elapsed``, and ``out.terminated[i]`` (status > 0) and ``out.truncated[i]``
        (elapsed >= ``max_episode_steps``). A reset draws its episode key from
        ``batch.rng_words[i]`` (episode_rng.pcg64_words), on random roads the road into
        row i of ``roads``, with a road set the road's index, on any road the
        randomised start (``reset_config``, layout core.layouts.RC), otherwise starts at
        ``nominal_state``; with a ``distribution`` (VehicleDistribution.as_array; empty:
        none) it draws its vehicle into ``batch.fields[i]`` and ``batch.params[i]``, which
        ``batch.given_fields[i]`` then replaces where it holds a vehicle; its step count
        goes to 0.
        Every touched row gets its observation in ``out.obs`` and its info values in
        column ``i`` of ``out.info`` (N_INFO, num_envs).

        Returns -1, or the first row due to step whose action is not finite: then nothing
        was changed.
        """
        bad = first_invalid_row(actions, int(task[T.n_action]), mode, mask)
        if bad >= 0:
            return bad
        n_blocks = block_count(batch.records.shape[0])
        for t in prange((n_blocks + blocks_per_task - 1) // blocks_per_task):
            _run_blocks(t * blocks_per_task, min((t + 1) * blocks_per_task, n_blocks), mode, mask, actions, batch,
                        roads, out, task, reset_config, nominal_state, max_episode_steps, distribution,
                        tire_model, slip_model, on_lane_table, features)
        return -1

    @kernel(error_model="numpy")
    def run_batch_serial(mode, mask, actions, batch, roads, out, task, reset_config, nominal_state,
                         max_episode_steps, distribution):
        bad = first_invalid_row(actions, int(task[T.n_action]), mode, mask)
        if bad >= 0:
            return bad
        _run_blocks(0, block_count(batch.records.shape[0]), mode, mask, actions, batch, roads, out,
                    task, reset_config, nominal_state, max_episode_steps, distribution, tire_model, slip_model,
                    on_lane_table, features)
        return -1

    return BatchKernels(run_batch, run_batch_serial)


def _one_vehicle_batch(batch: Batch) -> Batch:
    """``batch`` with its first parameter row alone, which run_batch then reads for
    every row (a view: the other arrays are batch's own)."""
    return batch._replace(params=batch.params[:1])


def _autoreset_mode(mode) -> AutoresetMode | None:
    """An AutoresetMode from itself, its value ("NextStep") or its name ("next_step")."""
    if isinstance(mode, AutoresetMode):
        return mode
    if isinstance(mode, str):
        for member in AutoresetMode:
            if mode in (member.value, member.name, member.name.lower()):
                return member
    return None


class BicyclePlanarVectorEnv(VectorEnv):
    """``num_envs`` :class:`BicyclePlanarEnv` vehicles stepped as one batch.

    Arguments are those of :class:`BicyclePlanarEnv` (``tire``, ``road``,
    ``target_speed``, ...; one value shared by all sub-envs, validated by
    :class:`LaneKeepingSpec`, which is ``self.task``; its ``params`` is sub-env 0's
    vehicle) and ``params``: one
    :class:`VehicleParams` for every sub-env, or a sequence of them, one per sub-env
    (``self.vehicles``), each sub-env then driving its own vehicle exactly as a single
    env made with that vehicle would, or a VehicleDistribution, from which every
    sub-env draws its own vehicle at each reset (in the compiled reset, from its
    episode stream: the single env's draw, so sub-env ``i`` drives the vehicles its
    single env would; ``self.vehicles`` holds the current ones). With a road set
    (``road=[r0, r1, ...]``) each sub-env's reset draws its road, inside the compiled
    step as the single env draws it; ``road_of(i)`` is sub-env ``i``'s road this
    episode. ``context_obs``, ``actuators``, ``observation_noise`` and
    ``friction_profile`` are the single env's too. Plus:

    | Argument            | Default     | Meaning                                          |
    |---------------------|-------------|--------------------------------------------------|
    | ``num_envs``        | 1           | vehicles in the batch                            |
    | ``max_episode_steps`` | 1000      | truncation, as the registered ids' TimeLimit     |
    | ``autoreset_mode``  | NEXT_STEP   | ``AutoresetMode`` NEXT_STEP, SAME_STEP, DISABLED |
    | ``parallel``        | None        | step on all numba threads; None: from 128 envs   |
    | ``numeric_info``    | True        | numbers only; False adds ``termination_reason``  |
    | ``info_keys``       | None (all)  | the info keys to return (as the single env's)    |

    Spaces: ``single_action_space`` and ``single_observation_space`` are the single
    env's; the batched spaces stack them. ``step`` returns float32 observations
    (num_envs, n_obs), float64 rewards and bool terminations/truncations, and an
    ``info`` dict of arrays (every single-env key, each with a ``_key`` mask as
    Gymnasium's vector envs give). In NEXT_STEP mode a sub-env that ended on the
    previous step is reset and its action ignored (reward 0, not terminated or
    truncated); in SAME_STEP mode it is reset in the same step, the returned
    observation is the reset one, and ``info`` carries ``final_obs`` (an object array,
    None where not done) and ``final_info`` (a batched info dict of the final steps)
    for it, each masked by ``_final_obs``/``_final_info``: the layout of
    :class:`gymnasium.vector.SyncVectorEnv`, so that the two give equal info dicts. In
    DISABLED mode nothing resets by itself: ``reset(options={"reset_mask": mask})``
    resets the flagged sub-envs (as in every mode), and stepping a sub-env that ended
    without resetting it raises ``ValueError`` naming it. The mask arrays are shared
    and read-only. A non-finite action raises ``ValueError`` naming the row, and no
    sub-env changes.

    Sub-env ``i`` seeded with ``seed + i`` (or ``seed[i]`` for a list) draws the same
    episodes as a single env reset with that seed; ``np_random_seed`` is the tuple of
    the sub-envs' seeds, as SyncVectorEnv gives it. ``render()`` returns one frame per
    sub-env (a tuple of (H, W, 3) uint8 arrays, each the frame its single env draws,
    trail included), all drawn by one shared renderer.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": 20,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(self, num_envs: int = 1, max_episode_steps: int = MAX_EPISODE_STEPS,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, parallel: bool | None = None, **env_kwargs: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)) \
                or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be an integer >= 1, got {max_episode_steps!r}")
        mode = _autoreset_mode(autoreset_mode)
        if mode is None:
            raise ValueError(f"autoreset_mode must be NEXT_STEP, SAME_STEP or DISABLED, got {autoreset_mode!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        if parallel is not None and not isinstance(parallel, bool):
            raise ValueError(f"parallel must be True, False or None, got {parallel!r}")
        # A sequence of vehicles gives each sub-env its own; the spec validates the
        # other arguments, and every vehicle against them.
        # (Each vehicle may be a mapping of its fields, as spec JSON and rl-zoo3 give it.)
        vehicles = env_kwargs.pop("params", None)
        self.numeric_info = check_numeric_info(env_kwargs.pop("numeric_info", True))
        self.info_keys = check_info_keys(env_kwargs.pop("info_keys", None))
        # (key, its mask key, its row of the info array) of each key returned
        self._info_layout = tuple((key, "_" + key, row) for key, row in zip(self.info_keys, info_rows(self.info_keys)))
        if vehicles is None or isinstance(vehicles, (VehicleParams, Mapping, VehicleDistribution)):
            self.task = LaneKeepingSpec(params=vehicles, **env_kwargs)
            vehicles = None
        else:
            try:
                vehicles = tuple(vehicles)
            except TypeError:
                raise TypeError(f"params must be a VehicleParams, a mapping of its fields, or a sequence "
                                f"of them (one per sub-env), got {type(vehicles).__name__}") from None
            if len(vehicles) != num_envs:
                raise ValueError(f"params must be one VehicleParams or one per sub-env ({num_envs}), "
                                 f"got {len(vehicles)}")
            # substeps=None: the count every sub-env's vehicle needs.
            self.task = LaneKeepingSpec(params=vehicles[0], **env_kwargs).covering(vehicles)
            checked = []
            for i, vehicle in enumerate(vehicles):
                try:
                    vehicle = from_mapping(VehicleParams, vehicle, f"params[{i}]")
                    self.task.check_vehicle(vehicle)
                except (TypeError, ValueError) as error:
                    raise type(error)(f"params[{i}]: {error}") from None
                checked.append(vehicle)
            vehicles = tuple(checked)
        task = self.task
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps)
        self.autoreset_mode = mode
        self.parallel = self.num_envs >= PARALLEL_MIN_ENVS if parallel is None else parallel
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "autoreset_mode": mode, "render_fps": int(round(1.0 / task.dt))}
        self.single_action_space = task.action_space()
        self.single_observation_space = task.observation_space()
        #: One sub-env's observation parts in order and their sizes (``LaneKeepingSpec.observation_structure``).
        self.observation_structure = task.observation_structure()
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        distribution = task.distribution
        #: The flat distribution the resets draw from (empty: the vehicles are fixed).
        self._distribution = np.zeros(0) if distribution is None else distribution.as_array()
        vehicles = vehicles if vehicles is not None else (task.first_vehicle,) * self.num_envs
        self._one_vehicle = distribution is None and all(vehicle == vehicles[0] for vehicle in vehicles)
        #: The fixed vehicles (None with a distribution: batch.fields has the drawn ones).
        self._fixed_vehicles = tuple(vehicles) if distribution is None else None
        #: Whether a reset option has given a vehicle (batch.fields then says which
        #: vehicle each sub-env drives, and ``params`` is per sub-env).
        self._given_vehicles = False
        self.dt = task.dt
        self._n_action = task.n_action
        #: The fixed road shared by every sub-env (None without a road; with random
        #: roads, the stand-in straight: each row's road is in its profile; with a road
        #: set, the first road: each row's is ``road_of(i)``).
        self.road = task.fixed_road()
        roads = task.road_stack(self.num_envs, self.road)
        params = np.array([vehicle.to_array() for vehicle in vehicles]).reshape(self.num_envs, N_PARAMS)
        fields = fields_rows(vehicles)
        self._bind_kernels(task.kernel_features | fields_features(fields))
        #: The fixed vehicles' fields, which a reset after a given vehicle puts back
        #: (None with a distribution).
        self._fixed_fields = fields.copy() if distribution is None else None
        # Each sub-env's Gymnasium generator (seeding.np_random), held as PCG64 words so
        # that resets draw from it in compiled code (episode_rng.pcg64_next), and the
        # seed it was made from.
        generators = [seeding.np_random() for _ in range(self.num_envs)]
        rng_words = np.stack([pcg64_words(rng) for rng, _ in generators])
        self._seeds = [seed for _, seed in generators]
        #: The roads (a RoadStack; each sub-env's in ``road_index``).
        self._roads = roads
        self._batch = Batch(records=np.zeros((self.num_envs, RECORD_SIZE)),
                            actuations=np.zeros((self.num_envs, ACTUATION_SIZE)), params=params,
                            status=np.zeros(self.num_envs, dtype=np.int64),
                            elapsed=np.zeros(self.num_envs, dtype=np.int64), rng_words=rng_words,
                            fields=fields.reshape(self.num_envs, N_FIELDS),
                            given_fields=np.full((0, N_FIELDS), math.nan))
        self._one_vehicle_batch = _one_vehicle_batch(self._batch)
        self._blocks_per_task = blocks_per_task(self.num_envs)
        self._task = task.task_array(self.road)
        self._reset_config = task.reset_config(self.road)
        self._nominal_state = task.nominal_state(self.road)
        self._obs = np.zeros((self.num_envs,) + self.single_observation_space.shape, dtype=np.float32)
        self._rewards = np.zeros(self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)
        #: DISABLED mode: the sub-envs that ended and have not been reset since.
        self._ended = np.zeros(self.num_envs, dtype=np.bool_)
        self._no_actions = np.zeros((self.num_envs, self._n_action))
        self._all_rows = np.ones(self.num_envs, dtype=np.bool_)
        self._mask = np.ones(self.num_envs, dtype=np.bool_)
        self._mask.setflags(write=False)
        self._renderer = None
        # rgb_array: each sub-env's trail, as the single env keeps it (x, y after the
        # reset and after every step), in a ring of the last TRACE points the renderer
        # draws; and each sub-env's Road, built when first drawn.
        self._trace = None
        if render_mode is not None:
            self._trace = np.zeros((self.num_envs, min(self.max_episode_steps + 1, MAX_TRACE_POINTS), 2))
        #: rgb_array: each sub-env's applied steer angle [rad] after its last step or reset.
        self._drawn_steer = np.zeros(self.num_envs)
        self._render_roads: list[Road | None] = [None] * self.num_envs
        self._needs_reset = True

    @classmethod
    def from_task(cls, task: LaneKeepingSpec, num_envs: int = 1,
                  vehicles: Sequence[VehicleParams] | None = None, **kwargs: Any) -> "BicyclePlanarVectorEnv":
        """``num_envs`` sub-envs of a LaneKeepingSpec, each driving ``task.params`` or its
        own of ``vehicles``; ``kwargs`` are the vector env's own arguments
        (``max_episode_steps``, ``autoreset_mode``, ``render_mode``, ``parallel``)."""
        if not isinstance(task, LaneKeepingSpec):
            raise TypeError(f"task must be a LaneKeepingSpec, got {type(task).__name__}")
        env_kwargs = task.as_kwargs()
        if vehicles is not None:
            env_kwargs["params"] = list(vehicles)
        return cls(num_envs=num_envs, **kwargs, **env_kwargs)

    @property
    def np_random_seed(self) -> tuple[int, ...]:
        """Each sub-env's seed (the one its last seeded reset was given, or the random
        one its generator was made from), as ``SyncVectorEnv.np_random_seed``."""
        return tuple(self._seeds)

    @property
    def vehicles(self) -> tuple[VehicleParams, ...]:
        """Each sub-env's vehicle this episode (drawn at each reset from a distribution,
        or given by ``reset(options={"params": ...})``)."""
        if self._fixed_vehicles is not None and not self._given_vehicles:
            return self._fixed_vehicles
        return tuple(VehicleParams(*row) for row in self._batch.fields)

    @property
    def params(self) -> VehicleParams | tuple[VehicleParams, ...]:
        """The vehicle: one VehicleParams when all sub-envs share it for good, else
        ``vehicles`` (always with a distribution, and once a reset option gave one)."""
        vehicles = self.vehicles
        return vehicles[0] if self._shares_one_vehicle else vehicles

    @property
    def _shares_one_vehicle(self) -> bool:
        # Every sub-env drives the first one's vehicle, for good: no distribution draws
        # and no reset option has given one (either makes params per sub-env).
        return self._one_vehicle and not self._given_vehicles

    # --- helpers ------------------------------------------------------------
    def _run(self, mode: int, mask: np.ndarray, actions: np.ndarray, out: StepOutput) -> int:
        """One compiled batched call (run_batch); returns its invalid-row index."""
        batch = self._batch
        if self._shares_one_vehicle and self.num_envs > 1:
            # The kernels read the first row alone (no draws or given vehicles write
            # params in this call), which keeps the other rows out of the caches.
            batch = self._one_vehicle_batch
        if not self.parallel:
            return self._kernels.run_batch_serial(mode, mask, actions, batch, self._roads, out, self._task,
                                                  self._reset_config, self._nominal_state, self.max_episode_steps,
                                                  self._distribution)
        return self._kernels.run_batch(mode, mask, actions, batch, self._roads, out, self._task, self._reset_config,
                                       self._nominal_state, self.max_episode_steps, self._distribution,
                                       self._blocks_per_task)

    def _info_dict(self, values: np.ndarray, status: np.ndarray, rows: np.ndarray | None = None) -> dict[str, Any]:
        """The batched info of ``values`` (N_INFO, num_envs) and STATUS_* codes
        ``status`` of the sub-envs flagged by ``rows`` (default: every one), laid out
        as :class:`gymnasium.vector.SyncVectorEnv` lays out the single envs' infos: a
        ``_key`` mask beside every key, and zeros (None for the string) where a sub-env
        gave no info."""
        if rows is None:
            mask = self._mask
            codes = status.copy()
            reasons = None if self.numeric_info else _REASONS[status]
        else:
            mask = rows.copy()
            mask.setflags(write=False)
            values = np.where(rows, values, 0.0)
            codes = np.where(rows, status, 0)
            reasons = None
            if not self.numeric_info:
                reasons = np.full(self.num_envs, None, dtype=object)
                reasons[rows] = _REASONS[status[rows]]
        infos: dict[str, Any] = {}
        if self.info_keys is INFO_KEYS:
            for key, mask_key, row in zip(INFO_KEYS, _MASK_KEYS, values, strict=True):
                infos[key] = row
                infos[mask_key] = mask
        else:
            for key, mask_key, row in self._info_layout:
                infos[key] = values[row]
                infos[mask_key] = mask
        infos["termination_code"] = codes
        infos["_termination_code"] = mask
        if reasons is not None:
            infos["termination_reason"] = reasons
            infos["_termination_reason"] = mask
        return infos

    def _reset_rows(self, options: dict[str, Any]) -> np.ndarray | None:
        """The rows ``reset(options=...)`` resets (``options`` as check_reset_options
        accepted them): None for all, else the validated ``options["reset_mask"]``
        (refused as SyncVectorEnv refuses it)."""
        if "reset_mask" not in options:
            return None
        mask = options["reset_mask"]
        if not isinstance(mask, np.ndarray):
            raise TypeError(f"options['reset_mask'] must be a numpy array, got {type(mask).__name__}")
        if mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must have shape ({self.num_envs},), got {mask.shape}")
        if mask.dtype != np.bool_:
            raise TypeError(f"options['reset_mask'] must have dtype bool, got {mask.dtype}")
        if not mask.any():
            raise ValueError("options['reset_mask'] must flag at least one sub-env")
        return mask.copy()

    def _given_vehicles_option(self, options: dict[str, Any]) -> np.ndarray | None:
        """The fields rows (num_envs, N_FIELDS) of the vehicles ``options["params"]``
        gives, one per sub-env (None: none): one VehicleParams for every reset sub-env,
        as SyncVectorEnv passes it to each, or a sequence of num_envs of them; each
        checked as the single env checks it."""
        given = options.get("params")
        if given is None:
            return None
        if isinstance(given, VehicleParams):
            row = fields_rows((self.task.checked_params_option(given),))
            return np.broadcast_to(row, (self.num_envs, N_FIELDS))
        if isinstance(given, (str, bytes, Mapping)) or not isinstance(given, Sequence):
            raise ValueError(f"options['params'] must be a VehicleParams or a sequence of {self.num_envs} "
                             f"(one per sub-env), got {type(given).__name__}")
        if len(given) != self.num_envs:
            raise ValueError(f"options['params'] must be one VehicleParams or one per sub-env "
                             f"({self.num_envs}), got {len(given)}")
        return fields_rows([self.task.checked_params_option(vehicle, f"options['params'][{i}]")
                            for i, vehicle in enumerate(given)])

    def _after_run(self, reset_rows: np.ndarray | None, values: np.ndarray,
                   touched: np.ndarray | None = None) -> None:
        """Bookkeeping of rendering after a kernel call that wrote the info ``values``
        of the rows flagged by ``touched`` (None: all) and reset those flagged by
        ``reset_rows`` (None: none): each trail gets its vehicle's position, each
        touched sub-env's drawn steer angle its info's, and a reset sub-env's road is
        built anew when next drawn."""
        if self._trace is None:
            return
        if touched is None:
            self._drawn_steer = values[I.steer].copy()
        else:
            self._drawn_steer[touched] = values[I.steer, touched]
        rows = np.arange(self.num_envs)
        positions = self._batch.records[:, [S.x, S.y]]
        self._trace[rows, self._batch.elapsed % self._trace.shape[1]] = positions
        if reset_rows is not None:
            for i in np.flatnonzero(reset_rows):
                self._render_roads[i] = None

    def _check_actions(self, actions) -> np.ndarray:
        try:
            actions = np.asarray(actions)
        except (TypeError, ValueError):
            raise ValueError(f"actions must be an array of shape {(self.num_envs, self._n_action)}, "
                             f"got {actions!r}") from None
        if actions.shape != (self.num_envs, self._n_action):
            raise ValueError(f"actions must have shape {(self.num_envs, self._n_action)}, got {actions.shape}")
        # One float64 layout for the kernels (one compiled specialisation, not one per
        # dtype). The per-vehicle kernel widens a float32 command to float64 before any
        # arithmetic, and the widening is exact, so results equal a single env's
        # stepped with the float32 row.
        try:
            return np.ascontiguousarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"actions must be numbers, got {actions!r}") from None

    # --- VectorEnv API ------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset every sub-env, or with ``options={"reset_mask": mask}`` (a bool array,
        one per sub-env) the flagged ones only; the others keep their state, and the
        info holds the reset ones (masked as SyncVectorEnv masks it). ``seed``: None
        (each sub-env goes on with its own random stream, as a single env reset without
        a seed does), an int (sub-env ``i`` is seeded with ``seed + i``) or one
        int-or-None per sub-env; a masked reset uses the seeds of the flagged rows.
        ``options={"params": VehicleParams(...)}`` drives that vehicle in every reset
        sub-env this episode, as the single env's option (its vehicle draw is still
        made, and a fixed sub-env's own vehicle comes back at its next reset); a
        sequence of num_envs VehicleParams gives each sub-env its own."""
        options = check_reset_options(options, RESET_OPTIONS, " (use the single env to start from a given state)")
        rows = self._reset_rows(options)
        given = self._given_vehicles_option(options)
        if rows is not None and self._needs_reset:
            raise ResetNeeded("reset() every sub-env once before a masked reset")
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"got {len(seeds)} seeds for {self.num_envs} envs")
        for i, s in enumerate(seeds):
            if s is not None and (rows is None or rows[i]):
                rng, self._seeds[i] = seeding.np_random(s)
                self._batch.rng_words[i] = pcg64_words(rng)
        # A masked reset keeps the other rows' observations; its info holds the reset
        # rows' values alone (_info_dict zeroes the others).
        values = np.empty((N_INFO, self.num_envs))
        obs = np.empty_like(self._obs) if rows is None else self._obs.copy()
        no_flags = np.zeros(self.num_envs, dtype=np.bool_)
        if given is not None:
            self._give_vehicles(given, self._all_rows if rows is None else rows)
        self._run(MODE_RESET, self._all_rows if rows is None else rows, self._no_actions,
                  StepOutput(obs, self._rewards, values, no_flags, no_flags))
        resetting = slice(None) if rows is None else rows
        self._autoreset[resetting] = False
        self._ended[resetting] = False
        self._batch.status[resetting] = 0
        self._after_run(self._all_rows if rows is None else rows, values, rows)
        self._needs_reset = False
        if given is not None and self._fixed_fields is not None:
            # A given vehicle lasts one episode: each fixed sub-env's next reset (an
            # autoreset included) brings its own back, as the single env's does.
            self._give_vehicles(self._fixed_fields, self._all_rows if rows is None else rows)
        self._obs = obs
        return obs.copy(), self._info_dict(values, self._batch.status, rows)

    def _give_vehicles(self, fields: np.ndarray, rows: np.ndarray) -> None:
        # The next reset of each flagged row drives the vehicle of its row of ``fields``
        # (num_envs, N_FIELDS).
        self._given_vehicles = True
        needed = fields_features(fields[rows])
        if needed & ~self._features:  # its kernels from now on: they drive the other vehicles bit for bit too
            self._bind_kernels(self._features | needed)
        if self._batch.given_fields.shape[0] == 0:
            self._batch = self._batch._replace(given_fields=np.full((self.num_envs, N_FIELDS), math.nan))
            self._one_vehicle_batch = _one_vehicle_batch(self._batch)
        self._batch.given_fields[rows] = fields[rows]

    def step(self, actions):
        """Step every sub-env (see the class docstring for the autoreset modes)."""
        if self._needs_reset:
            raise ResetNeeded("call reset() before step()")
        actions = self._check_actions(actions)
        next_step = self.autoreset_mode == AutoresetMode.NEXT_STEP
        disabled = self.autoreset_mode == AutoresetMode.DISABLED
        if disabled and self._ended.any():
            raise ValueError(f"sub-env(s) {np.flatnonzero(self._ended).tolist()} ended and were not reset: "
                             f"with AutoresetMode.DISABLED, reset them with "
                             f"reset(options={{'reset_mask': mask}}) before the next step")
        n = self.num_envs
        # Fresh arrays each step, written by the kernel: what was handed out before is
        # never written again.
        obs = np.empty_like(self._obs)
        rewards = np.empty(n)
        values = np.empty((N_INFO, n))
        terminated = np.empty(n, dtype=np.bool_)
        truncated = np.empty(n, dtype=np.bool_)
        # NEXT_STEP: the rows that ended on the last step are reset in the same call, and
        # their actions ignored (so only the others must be finite).
        autoresetting = self._autoreset.copy() if next_step and self._trace is not None else None
        bad = self._run(MODE_NEXT_STEP if next_step else MODE_STEP, self._autoreset, actions,
                        StepOutput(obs, rewards, values, terminated, truncated))
        if bad >= 0:
            raise ValueError(f"actions[{bad}] must be finite, got {actions[bad]!r}; no env was stepped")
        # The info array is not kept: once the caller drops it, the next step's comes
        # from the same memory, still in the cache (measured: see docs/performance.md).
        self._obs = obs
        if next_step or disabled:
            self._after_run(autoresetting, values)
            if disabled:
                self._ended = terminated | truncated
            return obs, rewards, terminated, truncated, self._info_dict(values, self._batch.status)

        done = np.flatnonzero(terminated | truncated)
        if not len(done):
            self._after_run(None, values)
            return obs, rewards, terminated, truncated, self._info_dict(values, self._batch.status)
        # As SyncVectorEnv: final_obs an object array (None where not done), final_info
        # the batched info of the final steps (zeros and None where not done), both masked.
        done_mask = np.zeros(self.num_envs, dtype=np.bool_)
        done_mask[done] = True
        done_mask.setflags(write=False)
        final_obs = np.full(self.num_envs, None, dtype=object)
        rows = self._obs[done]
        for j, i in enumerate(done):
            final_obs[i] = rows[j]
        final_info = self._info_dict(values, self._batch.status, done_mask)

        resetting = np.zeros(self.num_envs, dtype=np.bool_)
        resetting[done] = True
        self._run(MODE_RESET, resetting, self._no_actions, StepOutput(obs, rewards, values, terminated, truncated))
        self._after_run(resetting, values)
        status = self._batch.status.copy()
        status[done] = 0
        infos = self._info_dict(values, status)
        infos["final_obs"] = final_obs
        infos["_final_obs"] = done_mask
        infos["final_info"] = final_info
        infos["_final_info"] = done_mask
        return obs, rewards, terminated, truncated, infos

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One frame per sub-env (``render_mode="rgb_array"``), as SyncVectorEnv gives
        them: a tuple of (H, W, 3) uint8 arrays, sub-env ``i``'s equal to the frame its
        single env would draw."""
        if self.render_mode is None:
            return None
        if self._needs_reset:
            raise ResetNeeded("call reset() before render()")
        if self._renderer is None:
            self._renderer = TopDownRenderer("rgb_array", self.metadata["render_fps"],
                                             roads_kept=min(self.num_envs, RENDER_ROADS_KEPT))
        vehicles = self.vehicles
        return tuple(self._renderer.render(self._road_of(i), self._batch.records[i, :N_STATE], vehicles[i],
                                           float(self._drawn_steer[i]), self._trail_of(i))
                     for i in range(self.num_envs))

    def _road_of(self, i: int) -> Road | None:
        """Sub-env ``i``'s road this episode: kept from frame to frame while the env
        renders (``_after_run`` forgets it at the sub-env's reset), built anew from
        the reset's draw otherwise."""
        if not (self.task.random_road or self.task.road_set):
            return self.road
        if self._trace is None:
            return self.task.drawn_road(self._roads, i)
        if self._render_roads[i] is None:
            self._render_roads[i] = self.task.drawn_road(self._roads, i)
        return self._render_roads[i]

    def road_of(self, i: int) -> Road | None:
        """Sub-env ``i``'s road this episode (the one a road set drew for it, say)."""
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < self.num_envs:
            raise ValueError(f"i must be a sub-env index in [0, {self.num_envs}), got {i!r}")
        return self._road_of(int(i))

    def _trail_of(self, i: int) -> np.ndarray:
        """Sub-env ``i``'s positions since its reset (the last ring-length of them)."""
        ring = self._trace[i]
        count = int(self._batch.elapsed[i]) + 1
        if count <= len(ring):
            return ring[:count]
        start = count % len(ring)
        return np.concatenate([ring[start:], ring[:start]])

    def __getstate__(self):
        # As the single env: the renderer's pygame objects cannot be pickled or copied;
        # a copy rebuilds its own at its first render().
        state = self.__dict__.copy()
        state["_renderer"] = None
        state.pop("_one_vehicle_batch", None)  # a view of _batch's arrays, made anew on loading
        state.pop("_kernels", None)  # compiled functions: found again from the task's models
        return state

    def __setstate__(self, state):
        # The kernels index the records and actuation rows without bounds checks: rows
        # of another version's layout would be read past their ends.
        batch = state["_batch"]
        if batch.records.shape[1] != RECORD_SIZE or batch.actuations.shape[1] != ACTUATION_SIZE:
            raise ValueError(f"this env was pickled by a bicycle_env whose vehicle records have "
                             f"{batch.records.shape[1]} + {batch.actuations.shape[1]} entries; this version's "
                             f"have {RECORD_SIZE} + {ACTUATION_SIZE}: make the env anew")
        state["task"].check_pickled_layout()
        self.__dict__.update(state)
        self._one_vehicle_batch = _one_vehicle_batch(batch)
        self._blocks_per_task = blocks_per_task(self.num_envs)  # for this machine's threads
        self._bind_kernels(state.get("_features", ALL_FEATURES))  # a pickle from before features: all of them

    def _bind_kernels(self, features: int) -> None:
        # The compiled kernels of the task's models and lane table for the kernel
        # ``features`` (core.layouts.FEATURE_*): the task's and its vehicles', and those
        # of vehicles that reset options gave.
        task = self.task
        self._features = features
        self._kernels = batch_kernels(task.tire_model, task.slip_model, task.lane_table, features)
        kernels = self._kernels
        announce_cold_compile("vector env", kernels.run_batch if self.parallel else kernels.run_batch_serial)

    def close_extras(self, **kwargs):
        # Also called (by VectorEnv.__del__) on an instance whose __init__ refused its
        # arguments, before these attributes exist.
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None
