"""A native batched :class:`gymnasium.vector.VectorEnv` of the bicycle-model envs.

All vehicles step in one compiled, multi-threaded call that runs the single
env's own per-vehicle kernels (``lane_keeping.step_record``) row by row, and the
roads and start states of resetting vehicles are drawn in one compiled call
(``road.random_road_knots``, ``lane_keeping.random_start_state``) from one episode
key per reset, taken from each sub-env's own ``np_random``. The equations,
road, reward and observation are therefore exactly the single env's, and sub-env
``i`` seeded with ``seed + i`` runs the same episodes as
``gymnasium.make_vec(..., vectorization_mode="sync")`` does, autoresets included.

Registered as the ``vector_entry_point`` of both ids::

    envs = gymnasium.make_vec("BicyclePlanar-v0", num_envs=4096,
                              vectorization_mode="vector_entry_point")
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit, prange

from .dynamics import N_STATE, N_STATE_ON_ROAD, STATE_NAMES
from .env import BicyclePlanarEnv
from .episode_rng import draw_episode_key
from .lane_keeping import (
    INFO_KEYS,
    REC_INFO,
    RECORD_SIZE,
    STATUS_INVALID_ACTION,
    TERMINATION_REASONS,
    random_start_state,
    reset_record,
    step_record,
)
from .road import fill_knot_headings, random_road_knots, random_road_max_knots

_REASONS = np.array(TERMINATION_REASONS)


@njit(cache=True)
def first_invalid_row(actions, n_action, skip):
    """Index of the first row of ``actions`` not flagged in ``skip`` with a
    non-finite entry, or -1."""
    for i in range(actions.shape[0]):
        if skip[i]:
            continue
        for k in range(n_action):
            if not np.isfinite(actions[i, k]):
                return i
    return -1


@njit(cache=True, parallel=True)
def step_batch(records, actions, params, task, profiles, n_knots, skip, obs, rewards, status):
    """Step every vehicle whose ``skip`` flag is False (the others are left as they
    are); ``rewards`` and ``status`` receive each one's reward and STATUS_* code."""
    for i in prange(records.shape[0]):
        if skip[i]:
            continue
        rewards[i], status[i] = step_record(records[i], actions[i], params, task,
                                            profiles[i, :, :n_knots[i]], obs[i])


@njit(cache=True, parallel=True)
def reset_batch(indices, keys, given_states, records, params, task, profiles, n_knots, obs,
                random_road, road_length, max_curvature, start_x, start_y, on_road, target_speed):
    """Reset the vehicles ``indices``: a new random road (if ``random_road``) and a
    randomised start (if ``on_road``) from each one's episode key, otherwise the start
    state in ``given_states`` (rows aligned with ``indices``)."""
    for j in prange(indices.shape[0]):
        i = indices[j]
        stream = np.empty(1, dtype=np.uint64)
        stream[0] = keys[j]
        if random_road:
            n = random_road_knots(stream, road_length, max_curvature, profiles[i, 0], profiles[i, 1])
            fill_knot_headings(profiles[i], n, 0.0)
            n_knots[i] = n
        profile = profiles[i, :, :n_knots[i]]
        state = given_states[j].copy()
        if on_road:
            random_start_state(stream, profile, start_x, start_y, target_speed, state)
        reset_record(records[i], state, params, task, profile, obs[i])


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

    Spaces: ``single_action_space`` and ``single_observation_space`` are the single
    env's; the batched spaces stack them. ``step`` returns float32 observations
    (num_envs, n_obs), float64 rewards and bool terminations/truncations, and an
    ``info`` dict of arrays (every single-env key, each with a ``_key`` mask as
    Gymnasium's vector envs give). In NEXT_STEP mode a sub-env that ended on the
    previous step is reset and its action ignored (reward 0, not terminated or
    truncated); in SAME_STEP mode it is reset in the same step and ``info`` carries
    ``final_obs`` and ``final_info`` for it. A non-finite action raises
    ``ValueError`` naming the row, and no sub-env changes.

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
                 render_mode: str | None = None, **env_kwargs: Any):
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
        # The single env validates the arguments and builds the shared constants.
        self.template = BicyclePlanarEnv(**env_kwargs)
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps)
        self.autoreset_mode = mode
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
        self._rngs: list[np.random.Generator] = [seeding.np_random()[0] for _ in range(self.num_envs)]
        self._mask = np.ones(self.num_envs, dtype=np.bool_)
        self._mask.setflags(write=False)
        self._renderer = None

    # --- helpers ------------------------------------------------------------
    def _reset_envs(self, indices: np.ndarray) -> None:
        keys = np.array([draw_episode_key(self._rngs[i]) for i in indices], dtype=np.uint64)
        given = np.broadcast_to(self._nominal_state, (len(indices), N_STATE_ON_ROAD))
        t = self.template
        reset_batch(indices, keys, given, self._records, self._params_array, self._task,
                    self._profiles, self._n_knots, self._obs, self._random_road, t.road_length,
                    t._random_road_max_curvature, t.road.start_x if t.road is not None else 0.0,
                    t.road.start_y if t.road is not None else 0.0, self._on_road, t.target_speed)
        self._elapsed[indices] = 0

    def _infos(self, status: np.ndarray) -> dict[str, Any]:
        values = self._records[:, REC_INFO:].T.copy()
        infos: dict[str, Any] = {}
        for k, key in enumerate(INFO_KEYS):
            infos[key] = values[k]
            infos["_" + key] = self._mask
        infos["termination_reason"] = _REASONS[status]
        infos["_termination_reason"] = self._mask
        return infos

    # --- VectorEnv API ------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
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
            if s is not None or seed is None:
                self._rngs[i] = seeding.np_random(s)[0]
        self._reset_envs(np.arange(self.num_envs))
        self._autoreset[:] = False
        return self._obs.copy(), self._infos(np.zeros(self.num_envs, dtype=np.int64))

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, self._n_action):
            raise ValueError(f"actions must have shape {(self.num_envs, self._n_action)}, got {actions.shape}")
        if actions.dtype.kind != "f":
            actions = actions.astype(np.float64)
        skip = self._autoreset if self.autoreset_mode == AutoresetMode.NEXT_STEP else \
            np.zeros(self.num_envs, dtype=np.bool_)
        # Rows about to be autoreset ignore their action, so only the others must be finite.
        bad = first_invalid_row(actions, self._n_action, skip)
        if bad >= 0:
            raise ValueError(f"actions[{bad}] must be finite, got {actions[bad]!r}; no env was stepped")

        self._status[:] = 0
        self._rewards[:] = 0.0
        step_batch(self._records, actions, self._params_array, self._task, self._profiles,
                   self._n_knots, skip, self._obs, self._rewards, self._status)
        self._elapsed += 1
        terminated = self._status > 0
        truncated = self._elapsed >= self.max_episode_steps
        status = self._status.copy()
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            resetting = np.flatnonzero(skip)
            if len(resetting):
                self._reset_envs(resetting)
                terminated[resetting] = False
                truncated[resetting] = False
            self._autoreset = terminated | truncated
            infos = self._infos(status)
            return self._obs.copy(), self._rewards.copy(), terminated, truncated, infos

        done = np.flatnonzero(terminated | truncated)
        infos = self._infos(status)
        if len(done):
            final_obs = np.empty(self.num_envs, dtype=object)
            final_info = np.empty(self.num_envs, dtype=object)
            for i in done:
                final_obs[i] = self._obs[i].copy()
                final_info[i] = {key: float(infos[key][i]) for key in INFO_KEYS}
                final_info[i]["termination_reason"] = str(infos["termination_reason"][i])
            done_mask = np.zeros(self.num_envs, dtype=np.bool_)
            done_mask[done] = True
            self._reset_envs(done)
            infos = self._infos(np.where(done_mask, 0, status))
            infos["final_obs"] = final_obs
            infos["_final_obs"] = done_mask
            infos["final_info"] = final_info
            infos["_final_info"] = done_mask
        return self._obs.copy(), self._rewards.copy(), terminated, truncated, infos

    def render(self):
        """Frame of sub-env 0 (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        if self._renderer is None:
            from .rendering import TopDownRenderer
            self._renderer = TopDownRenderer("rgb_array", self.metadata["render_fps"])
        road = self.template.road
        if self._random_road:
            from .road import Road
            n = int(self._n_knots[0])
            road = Road(self._profiles[0, 0, :n].copy(), self._profiles[0, 1, :n].copy(),
                        lane_width=self.template.lane_width, name="random")
        rec = self._records[0]
        return self._renderer.render(road, rec[:N_STATE], self.params,
                                     rec[REC_INFO + INFO_KEYS.index("steer")], [])

    def close_extras(self, **kwargs):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.template.close()
