"""A native batched :class:`gymnasium.vector.VectorEnv` of the bicycle-model envs.

All vehicles step in one compiled, multi-threaded call (:func:`run_batch`): blocks of
``lanes.LANES`` vehicles, each run through the lane kernels of
:mod:`bicycle_env.lane_keeping` (``step_lanes``, ``reset_lanes``), which the single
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

from typing import Any

import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit, prange

from .compile_notice import announce_cold_compile
from .dynamics import N_STATE, N_STATE_ON_ROAD, STATE_NAMES
from .env import BicyclePlanarEnv
from .episode_rng import pcg64_episode_key, pcg64_words
from .lane_keeping import (
    I_STEER,
    INFO_KEYS,
    N_INFO,
    RECORD_SIZE,
    T_N_ACTION,
    T_TARGET_SPEED,
    TERMINATION_REASONS,
    random_start_state,
    reset_lanes,
    step_lanes,
)
from .lanes import BUFFER_SIZE, LANES, params_tuple
from .road import fill_knot_headings, random_road_knots, random_road_max_knots

# numba's threading layer is its default (TBB, else OpenMP, else workqueue; set
# NUMBA_THREADING_LAYER to choose). On 2 cores OpenMP steps 4,096 envs in a mean
# 0.63 ms against workqueue's 1.4 ms, whose thread wake-ups are slow and erratic.
# OpenMP's workers spin for a while after each region, but stable-baselines3 PPO on
# 256, 512 and 1,024 native envs (torch's default threads; n_steps 32, 3 updates)
# took the same wall time with either layer (0.3, 0.5 and 1.0 s, the numba cache
# filled: a first run that compiles takes about 7 s longer, which is easily mistaken
# for contention). Batches below PARALLEL_MIN_ENVS never start the threads.

# An object array, as Gymnasium's sync vector env batches string infos, so that the
# two give equal info dicts.
_REASONS = np.array(TERMINATION_REASONS, dtype=object)
#: Batches of at least this many vehicles step (and reset) on all numba threads by
#: default; smaller ones in the calling thread. Median step on 2 cores with OpenMP:
#: 64 envs (one block) 36 us serial, 38 us parallel; 128 envs 58 vs 40 us; 256 envs
#: 105 vs 45 us.
PARALLEL_MIN_ENVS = 2 * LANES


#: run_batch modes: step every row except those flagged, which are reset (a NEXT_STEP
#: autoreset step); step every row; reset the flagged rows only.
MODE_NEXT_STEP, MODE_STEP, MODE_RESET = range(3)
#: Entries of run_batch's ``reset_config``: the road's start point [m], whether roads are
#: random and whether there is one (0 or 1), the random roads' length [m] and their
#: largest curvature [1/m].
RC_START_X, RC_START_Y, RC_RANDOM_ROAD, RC_ON_ROAD, RC_ROAD_LENGTH, RC_MAX_CURVATURE = range(6)

_NO_DRAWN_ROADS = np.zeros((1, 3, 2))


@njit(cache=True)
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


# --- batch drivers: blocks of LANES vehicles, each run by the lane kernels ---------

@njit(cache=True, inline="always")
def _collect_rows(mode, mask, lo, hi, step_rows, reset_rows):
    n_step = 0
    n_reset = 0
    for i in range(lo, hi):
        if mode != MODE_STEP and mask[i]:
            reset_rows[n_reset] = i
            n_reset += 1
        elif mode != MODE_RESET:
            step_rows[n_step] = i
            n_step += 1
    return n_step, n_reset


@njit(cache=True, error_model="numpy", inline="always")
def _run_block(b, mode, mask, records, actions, params, task, profiles, n_knots, obs, rewards, status, info,
               elapsed, terminated, truncated, max_episode_steps, rng_words, nominal_state, reset_config,
               drawn_roads):
    lo = b * LANES
    hi = min(lo + LANES, records.shape[0])
    buf = np.empty(BUFFER_SIZE)
    cursors = np.empty(LANES, dtype=np.int64)
    step_rows = np.empty(LANES, dtype=np.int64)
    reset_rows = np.empty(LANES, dtype=np.int64)
    n_step, n_reset = _collect_rows(mode, mask, lo, hi, step_rows, reset_rows)
    if n_step > 0:
        step_lanes(buf, n_step, step_rows, records, actions, params, task, profiles, n_knots, cursors, obs,
                   rewards, status, info)
        for j in range(n_step):
            i = step_rows[j]
            elapsed[i] += 1
            terminated[i] = status[i] > 0
            truncated[i] = elapsed[i] >= max_episode_steps
    if n_reset > 0:
        # One episode key per reset from the sub-env's own generator, as the single env
        # draws it from np_random; the key seeds the episode's stream: the road first,
        # then the start state (see episode_rng).
        states = np.empty((LANES, N_STATE_ON_ROAD))
        stream = np.empty(1, dtype=np.uint64)
        target_speed = task[T_TARGET_SPEED]
        for j in range(n_reset):
            i = reset_rows[j]
            stream[0] = pcg64_episode_key(rng_words[i])
            if reset_config[RC_RANDOM_ROAD] != 0.0:
                n_knots[i] = random_road_knots(stream, reset_config[RC_ROAD_LENGTH],
                                               reset_config[RC_MAX_CURVATURE], drawn_roads[i, 0],
                                               drawn_roads[i, 1])
                fill_knot_headings(drawn_roads[i], n_knots[i], 0.0)
            states[j] = nominal_state
            if reset_config[RC_ON_ROAD] != 0.0:
                random_start_state(stream, profiles[i, :, :n_knots[i]], reset_config[RC_START_X],
                                   reset_config[RC_START_Y], target_speed, states[j])
            elapsed[i] = 0
            if mode == MODE_NEXT_STEP:
                # An autoreset step: no reward, not ended.
                rewards[i] = 0.0
                status[i] = 0
                terminated[i] = False
                truncated[i] = False
        reset_lanes(buf, n_reset, reset_rows, states, records, params, task, profiles, n_knots, cursors, obs,
                    info)
    if mode == MODE_NEXT_STEP:
        for i in range(lo, hi):
            mask[i] = terminated[i] or truncated[i]


@njit(cache=True, error_model="numpy", parallel=True)
def run_batch(mode, mask, records, actions, params, task, profiles, n_knots, obs, rewards, status, info,
              elapsed, terminated, truncated, max_episode_steps, rng_words, nominal_state, reset_config,
              drawn_roads):
    """One batched step, a block of LANES vehicles per task on all numba threads.

    ``mode`` (MODE_*) says which rows step and which reset (``mask`` flags the resets;
    in MODE_NEXT_STEP it is the autoreset flags and receives the next ones). A row that
    steps applies ``actions[i]`` and gets its reward and STATUS_* code in
    ``rewards``/``status``, ``elapsed[i]`` one more step, and ``terminated[i]``
    (status > 0) and ``truncated[i]`` (elapsed >= ``max_episode_steps``). A reset draws
    its episode key from ``rng_words[i]`` (episode_rng.pcg64_words), on random roads
    the road into ``drawn_roads[i]`` (the array ``profiles`` itself; a fixed road's
    ``profiles`` is one read-only view shared by all rows, and ``drawn_roads`` then an
    unused placeholder), on any road the randomised start, otherwise starts at
    ``nominal_state``; its step count goes to 0. Every touched row gets its
    observation in ``obs`` and its info values in column ``i`` of ``info`` (N_INFO,
    num_envs).

    Returns -1, or the first row due to step whose action is not finite: then nothing
    was changed.
    """
    bad = first_invalid_row(actions, int(task[T_N_ACTION]), mode, mask)
    if bad >= 0:
        return bad
    params_t = params_tuple(params)
    for b in prange((records.shape[0] + LANES - 1) // LANES):
        _run_block(b, mode, mask, records, actions, params_t, task, profiles, n_knots, obs, rewards, status,
                   info, elapsed, terminated, truncated, max_episode_steps, rng_words, nominal_state,
                   reset_config, drawn_roads)
    return -1


@njit(cache=True, error_model="numpy")
def run_batch_serial(mode, mask, records, actions, params, task, profiles, n_knots, obs, rewards, status,
                     info, elapsed, terminated, truncated, max_episode_steps, rng_words, nominal_state,
                     reset_config, drawn_roads):
    """:func:`run_batch` in the calling thread (small batches: a parallel region costs
    more to start than they take)."""
    bad = first_invalid_row(actions, int(task[T_N_ACTION]), mode, mask)
    if bad >= 0:
        return bad
    params_t = params_tuple(params)
    for b in range((records.shape[0] + LANES - 1) // LANES):
        _run_block(b, mode, mask, records, actions, params_t, task, profiles, n_knots, obs, rewards, status,
                   info, elapsed, terminated, truncated, max_episode_steps, rng_words, nominal_state,
                   reset_config, drawn_roads)
    return -1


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

    Arguments are those of :class:`BicyclePlanarEnv` (``params``, ``tire``,
    ``road``, ``target_speed``, ...; one value shared by all sub-envs), plus:

    | Argument            | Default     | Meaning                                          |
    |---------------------|-------------|--------------------------------------------------|
    | ``num_envs``        | 1           | vehicles in the batch                            |
    | ``max_episode_steps`` | 1000      | truncation, as the registered ids' TimeLimit     |
    | ``autoreset_mode``  | NEXT_STEP   | ``AutoresetMode.NEXT_STEP`` or ``SAME_STEP``     |
    | ``parallel``        | None        | step on all numba threads; None: from 128 envs   |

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
    :class:`gymnasium.vector.SyncVectorEnv`, so that the two give equal info dicts. The
    mask arrays are shared and read-only. A non-finite action raises ``ValueError``
    naming the row, and no sub-env changes.

    Sub-env ``i`` seeded with ``seed + i`` (or ``seed[i]`` for a list) draws the same
    episodes as a single env reset with that seed.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": 20,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(self, num_envs: int = 1, max_episode_steps: int = 1000,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, parallel: bool | None = None, **env_kwargs: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)) \
                or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be an integer >= 1, got {max_episode_steps!r}")
        mode = _autoreset_mode(autoreset_mode)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode must be NEXT_STEP or SAME_STEP, got {autoreset_mode!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        if parallel is not None and not isinstance(parallel, bool):
            raise ValueError(f"parallel must be True, False or None, got {parallel!r}")
        # The single env validates the arguments and builds the shared constants.
        self.template = BicyclePlanarEnv(**env_kwargs)
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps)
        self.autoreset_mode = mode
        self.parallel = self.num_envs >= PARALLEL_MIN_ENVS if parallel is None else parallel
        announce_cold_compile("vector env", run_batch if self.parallel else run_batch_serial)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "autoreset_mode": mode,
                         "render_fps": self.template.metadata["render_fps"]}
        self.single_action_space = self.template.action_space
        self.single_observation_space = self.template.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

        t = self.template
        self.params = t.params
        self.dt = t.dt
        self._n_action = t.action_space.shape[0]
        self._params_array = t._params_array
        self._task = t._task
        self._random_road = t._road_spec == "random"
        self._on_road = t._road_spec is not None
        if self._random_road:
            self._profiles = np.zeros((self.num_envs, 3, random_road_max_knots(t.road_length)))
            self._n_knots = np.full(self.num_envs, 2, dtype=np.int64)
        else:
            # One fixed road (or none) shared by every vehicle: a broadcast view.
            profile = t._profile
            self._profiles = np.broadcast_to(profile, (self.num_envs,) + profile.shape)
            self._n_knots = np.full(self.num_envs, profile.shape[1], dtype=np.int64)
        self._records = np.zeros((self.num_envs, RECORD_SIZE))
        self._obs = np.zeros((self.num_envs,) + t.observation_space.shape, dtype=np.float32)
        self._rewards = np.zeros(self.num_envs)
        self._status = np.zeros(self.num_envs, dtype=np.int64)
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)
        self._nominal_state = np.zeros(N_STATE_ON_ROAD)
        self._nominal_state[:N_STATE] = [t._nominal_start()[k] for k in STATE_NAMES]
        # Each sub-env's Gymnasium generator (seeding.np_random), held as PCG64 words so
        # that resets draw from it in compiled code (episode_rng.pcg64_next).
        self._rng_words = np.stack([pcg64_words(seeding.np_random()[0]) for _ in range(self.num_envs)])
        self._no_actions = np.zeros((self.num_envs, self._n_action))
        self._all_rows = np.ones(self.num_envs, dtype=np.bool_)
        road = t.road
        self._reset_config = np.zeros(6)
        self._reset_config[RC_START_X] = road.start_x if road is not None else 0.0
        self._reset_config[RC_START_Y] = road.start_y if road is not None else 0.0
        self._reset_config[RC_RANDOM_ROAD] = self._random_road
        self._reset_config[RC_ON_ROAD] = self._on_road
        self._reset_config[RC_ROAD_LENGTH] = t.road_length
        self._reset_config[RC_MAX_CURVATURE] = t._random_road_max_curvature
        self._mask = np.ones(self.num_envs, dtype=np.bool_)
        self._mask.setflags(write=False)
        self._renderer = None
        self._needs_reset = True

    # --- helpers ------------------------------------------------------------
    def _run(self, mode: int, mask: np.ndarray, actions: np.ndarray, obs: np.ndarray, rewards: np.ndarray,
             info: np.ndarray, terminated: np.ndarray, truncated: np.ndarray) -> int:
        """One compiled batched call (run_batch); returns its invalid-row index."""
        return (run_batch if self.parallel else run_batch_serial)(
            mode, mask, self._records, actions, self._params_array, self._task, self._profiles, self._n_knots,
            obs, rewards, self._status, info, self._elapsed, terminated, truncated, self.max_episode_steps,
            self._rng_words, self._nominal_state, self._reset_config,
            self._profiles if self._random_road else _NO_DRAWN_ROADS)

    def _info_dict(self, values: np.ndarray, reasons: np.ndarray,
                   mask: np.ndarray | None = None) -> dict[str, Any]:
        """The batched info of ``values`` (N_INFO, num_envs) and termination
        ``reasons``, each key masked by ``mask`` (default: every env), laid out as
        :class:`gymnasium.vector.SyncVectorEnv` lays out the single envs' infos."""
        mask = self._mask if mask is None else mask
        infos: dict[str, Any] = {}
        for k, key in enumerate(INFO_KEYS):
            infos[key] = values[k]
            infos["_" + key] = mask
        infos["termination_reason"] = reasons
        infos["_termination_reason"] = mask
        return infos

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
        """Reset every sub-env. ``seed``: None (each sub-env goes on with its own random
        stream, as a single env reset without a seed does), an int (sub-env ``i`` is
        seeded with ``seed + i``) or one int-or-None per sub-env."""
        if options:
            raise ValueError("the vector env takes no reset options; use the single env to "
                             "start from a given state")
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"got {len(seeds)} seeds for {self.num_envs} envs")
        for i, s in enumerate(seeds):
            if s is not None:
                self._rng_words[i] = pcg64_words(seeding.np_random(s)[0])
        values = np.empty((N_INFO, self.num_envs))
        self._obs = np.empty_like(self._obs)
        no_flags = np.zeros(self.num_envs, dtype=np.bool_)
        self._run(MODE_RESET, self._all_rows, self._no_actions, self._obs, self._rewards, values, no_flags,
                  no_flags)
        self._autoreset[:] = False
        self._needs_reset = False
        self._last_info = values
        return self._obs.copy(), self._info_dict(values, _REASONS[np.zeros(self.num_envs, dtype=np.int64)])

    def step(self, actions):
        """Step every sub-env (see the class docstring for the autoreset modes)."""
        if self._needs_reset:
            raise ResetNeeded("call reset() before step()")
        actions = self._check_actions(actions)
        next_step = self.autoreset_mode == AutoresetMode.NEXT_STEP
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
        bad = self._run(MODE_NEXT_STEP if next_step else MODE_STEP, self._autoreset, actions, obs, rewards,
                        values, terminated, truncated)
        if bad >= 0:
            raise ValueError(f"actions[{bad}] must be finite, got {actions[bad]!r}; no env was stepped")
        self._obs = obs
        self._last_info = values
        if next_step:
            return obs, rewards, terminated, truncated, self._info_dict(values, _REASONS[self._status])

        done = np.flatnonzero(terminated | truncated)
        if not len(done):
            return obs, rewards, terminated, truncated, self._info_dict(values, _REASONS[self._status])
        # As SyncVectorEnv: final_obs an object array (None where not done), final_info
        # the batched info of the final steps (zeros and None where not done), both masked.
        done_mask = np.zeros(self.num_envs, dtype=np.bool_)
        done_mask[done] = True
        done_mask.setflags(write=False)
        final_obs = np.full(self.num_envs, None, dtype=object)
        rows = self._obs[done]
        for j, i in enumerate(done):
            final_obs[i] = rows[j]
        final_values = np.zeros_like(values)
        final_values[:, done] = values[:, done]
        final_reasons = np.full(self.num_envs, None, dtype=object)
        final_reasons[done] = _REASONS[self._status[done]]
        final_info = self._info_dict(final_values, final_reasons, done_mask)

        resetting = np.zeros(self.num_envs, dtype=np.bool_)
        resetting[done] = True
        self._run(MODE_RESET, resetting, self._no_actions, obs, rewards, values, terminated, truncated)
        status = self._status.copy()
        status[done] = 0
        infos = self._info_dict(values, _REASONS[status])
        infos["final_obs"] = final_obs
        infos["_final_obs"] = done_mask
        infos["final_info"] = final_info
        infos["_final_info"] = done_mask
        return obs, rewards, terminated, truncated, infos

    def render(self):
        """Frame of sub-env 0 (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        if self._needs_reset:
            raise ResetNeeded("call reset() before render()")
        if self._renderer is None:
            from .rendering import TopDownRenderer
            self._renderer = TopDownRenderer("rgb_array", self.metadata["render_fps"])
        road = self.template.road
        if self._random_road:
            from .road import Road
            n = int(self._n_knots[0])
            road = Road(self._profiles[0, 0, :n].copy(), self._profiles[0, 1, :n].copy(),
                        lane_width=self.template.lane_width, name="random")
        return self._renderer.render(road, self._records[0, :N_STATE], self.params,
                                     float(self._last_info[I_STEER, 0]), [])

    def __getstate__(self):
        # As the single env: the renderer's pygame objects cannot be pickled or copied;
        # a copy rebuilds its own at its first render().
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    def close_extras(self, **kwargs):
        # Also called (by VectorEnv.__del__) on an instance whose __init__ refused its
        # arguments, before these attributes exist.
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None
        if getattr(self, "template", None) is not None:
            self.template.close()
