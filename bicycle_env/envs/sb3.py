"""stable-baselines3 from the native vector env: a ``VecEnv`` adapter and a factory.

SB3 does not accept a :class:`gymnasium.vector.VectorEnv`: it has its own
``VecEnv`` API (``step_async``/``step_wait``, a ``done`` flag, a list of info
dicts with ``terminal_observation`` and ``TimeLimit.truncated``, float32 rewards,
seeds set by ``seed()`` and used at the next ``reset()``).
:class:`SB3VecEnvAdapter` gives that API over a
:class:`~bicycle_env.envs.vector_env.BicyclePlanarVectorEnv` in SAME_STEP autoreset mode,
and gives the same observations, rewards, dones and infos as SB3's ``DummyVecEnv``
of ``Monitor``-wrapped single envs seeded alike (``episode`` included, bar its
wall-clock ``t``)::

    from bicycle_env.envs.sb3 import make_sb3_vec_env
    venv = make_sb3_vec_env("BicyclePlanar-v0", n_envs=16, seed=0, vector="native")
    model = stable_baselines3.PPO("MlpPolicy", venv).learn(100_000)

stable-baselines3 is imported here only: ``import bicycle_env`` works without it.
"""

from __future__ import annotations

import importlib
import time
from typing import Any, Iterable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from .spec import check_info_keys
from .registration import ENV_IDS, TASK_IDS
from .vector_env import BicyclePlanarVectorEnv

__all__ = ["ConcatVecEnv", "SB3VecEnvAdapter", "make_sb3_vec_env", "VECTOR_KINDS"]

#: The ``vector`` choices of :func:`make_sb3_vec_env`.
VECTOR_KINDS = ("native", "dummy", "subproc")
#: Decimals of Monitor's episode return and time, matched here.
_MONITOR_DECIMALS = 6


class SB3VecEnvAdapter(VecEnv):
    """An SB3 ``VecEnv`` over a :class:`BicyclePlanarVectorEnv` in SAME_STEP mode.

    Args:
        venv: the native vector env; its ``autoreset_mode`` must be SAME_STEP (SB3
            expects the observation returned for a finished env to be the first of
            its next episode).
        info_keys: the physical info keys (SI floats, see
            :data:`bicycle_env.INFO_KEYS`) copied into each env's info dict, each
            once and among those the vector env was made with; default those (all of
            them unless it was made with ``info_keys``), which the handling-metrics
            callback needs (``ay``,
            ``yaw_rate``, ``steer``, ``vx``, ...). Fewer keys make each step cheaper;
            ``termination_code``, ``TimeLimit.truncated`` and, where the env was
            made with ``numeric_info=False``, ``termination_reason`` are always there.
        monitor: add Monitor's ``info["episode"] = {"r", "l", "t"}`` to finished envs
            (return rounded to 6 decimals, length in steps, seconds since the adapter
            was made), so that SB3's ``ep_rew_mean`` logging and ``evaluate_policy``
            work without a Monitor wrapper; ``env_is_wrapped(Monitor)`` is then True.

    Each step returns float32 observations (n_envs, n_obs), float32 rewards, bool
    dones (terminated or truncated) and a list of info dicts. A finished env's info
    is that of its final step, with ``terminal_observation`` (its final
    observation) and ``TimeLimit.truncated`` (truncated and not terminated, as
    ``DummyVecEnv`` sets it on every step); its reset info goes to ``reset_infos``.

    All sub-envs share one configuration compiled into the batch's kernels:
    ``get_attr`` returns it for each index, ``set_attr`` and ``env_method`` are not
    supported (build a new env instead, or call ``adapter.venv``).
    """

    def __init__(self, venv: BicyclePlanarVectorEnv, info_keys: Iterable[str] | None = None,
                 monitor: bool = True):
        inner = getattr(venv, "unwrapped", venv)
        if not isinstance(inner, BicyclePlanarVectorEnv):
            raise TypeError(f"venv must be a BicyclePlanarVectorEnv, got {type(venv).__name__}")
        if inner.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError("SB3VecEnvAdapter needs autoreset_mode='same_step' (SB3 resets a "
                             f"finished env within the step); got {inner.autoreset_mode}")
        keys = inner.info_keys if info_keys is None else check_info_keys(info_keys)
        missing = [k for k in keys if k not in inner.info_keys]
        if missing:
            raise ValueError(f"info key(s) {missing} are not in the vector env's info (made with "
                             f"info_keys={list(inner.info_keys)})")
        self.venv = venv
        self.info_keys = keys
        self.monitor = bool(monitor)
        # get_attr("render_mode") in VecEnv.__init__ needs self.venv.
        super().__init__(inner.num_envs, inner.single_observation_space, inner.single_action_space)
        self._actions: np.ndarray | None = None
        self._episode_returns = np.zeros(self.num_envs)
        self._episode_lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._t_start = time.time()

    # --- info construction ----------------------------------------------------
    def _info_list(self, info: dict[str, Any], rows: np.ndarray | None = None) -> list[dict[str, Any]]:
        """One dict per env (or per index in ``rows``) from a batched info dict, with
        the single env's value types (numpy scalars, and the string reason where the
        env was made with ``numeric_info=False``).

        The values are gathered in one (n, n_keys) array; building the dicts is then
        the only per-env work.
        """
        keys = self.info_keys
        index = slice(None) if rows is None else rows
        n = self.num_envs if rows is None else len(rows)
        table = np.stack([info[k][index] for k in keys], axis=1) if keys else np.empty((n, 0))
        infos = [dict(zip(keys, values)) for values in table]
        for one, code in zip(infos, info["termination_code"][index]):
            one["termination_code"] = code
        if "termination_reason" in info:
            for one, reason in zip(infos, info["termination_reason"][index].tolist()):
                one["termination_reason"] = reason
        return infos

    # --- VecEnv API -----------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Reset every env with the seeds set by ``seed()`` (then forgotten, as in
        SB3); without them each env goes on with its own random stream."""
        if any(self._options):
            raise ValueError("the native vector env takes no reset options")
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, info = self.venv.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = self._info_list(info)
        self._episode_returns[:] = 0.0
        self._episode_lengths[:] = 0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        dones = terminated | truncated
        done = np.flatnonzero(dones)
        # A finished env reports its final step (as DummyVecEnv does), not its reset.
        infos = self._info_list(info)
        if len(done):
            final = self._info_list(info["final_info"], done)
            final_obs = info["final_obs"]
            for j, i in enumerate(done):
                self.reset_infos[i] = infos[i]
                final[j]["terminal_observation"] = final_obs[i]
                infos[i] = final[j]
        time_limit = (truncated & ~terminated).tolist()
        for item, flag in zip(infos, time_limit):
            item["TimeLimit.truncated"] = flag
        if self.monitor:
            self._episode_returns += rewards
            self._episode_lengths += 1
            if len(done):
                elapsed = round(time.time() - self._t_start, _MONITOR_DECIMALS)
                for i in done:
                    infos[i]["episode"] = {"r": round(float(self._episode_returns[i]), _MONITOR_DECIMALS),
                                           "l": int(self._episode_lengths[i]), "t": elapsed}
                self._episode_returns[done] = 0.0
                self._episode_lengths[done] = 0
        # SB3 keeps float32 rewards (DummyVecEnv's buffer); the env computes float64.
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return list(indices)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The attribute of the vector env (``dt``, ``render_mode``,
        ``max_episode_steps``, ...) or else of its task (:class:`LaneKeepingSpec`:
        ``tire``, ``target_speed``, ...), once per index: the sub-envs share it. For
        ``params``, each index's own vehicle."""
        inner = self.venv.unwrapped
        rows = self._indices(indices)
        if attr_name == "params":
            vehicles = inner.vehicles
            return [vehicles[i] for i in rows]
        if hasattr(inner, attr_name):
            value = getattr(inner, attr_name)
        elif hasattr(inner.task, attr_name):
            value = getattr(inner.task, attr_name)
        else:
            raise AttributeError(f"the native vector env has no attribute {attr_name!r}")
        return [value] * len(rows)

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise NotImplementedError(
            "the native vector env's sub-envs share one configuration compiled into its kernels; "
            f"cannot set {attr_name!r} per env: make a new env with the new arguments")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise NotImplementedError(
            f"the native vector env's sub-envs are rows of one batch, not objects: cannot call "
            f"{method_name!r} on them; call it on adapter.venv (the whole batch)")

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> list[bool]:
        """True for ``Monitor`` when ``monitor`` is on (the adapter gives its episode
        info), False otherwise: there are no per-env wrappers."""
        wrapped = self.monitor and issubclass(wrapper_class, Monitor)
        return [wrapped] * len(self._indices(indices))

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One frame per env (``render_mode="rgb_array"``), as ``DummyVecEnv`` gives
        them; SB3's ``render()`` tiles them."""
        if self.render_mode is None:
            return [None] * self.num_envs
        return list(self.venv.render())


class ConcatVecEnv(VecEnv):
    """Several SB3 ``VecEnv`` s with the same spaces as one: env ``i`` of the whole is
    env ``i - offset`` of the part it falls in (parts in the given order).

    For batches that differ in what is compiled into each (a native vector env
    shares one configuration, e.g. its ``Actuators``, over its sub-envs): a
    :func:`make_sb3_vec_env` per configuration, joined, trains one policy on all.
    ``seed(s)`` seeds the whole's env ``i`` with ``s + i``, as a single ``VecEnv`` of
    the same envs would; ``reset_infos`` are the parts' in order.
    """

    def __init__(self, parts: Sequence[VecEnv]):
        parts = list(parts)
        if not parts or not all(isinstance(p, VecEnv) for p in parts):
            raise ValueError(f"parts must be a non-empty sequence of VecEnvs, got {parts!r}")
        first = parts[0]
        for k, part in enumerate(parts[1:], 1):
            if part.observation_space != first.observation_space or part.action_space != first.action_space:
                raise ValueError(f"parts[{k}] has other spaces than parts[0]: {part.observation_space}, "
                                 f"{part.action_space} against {first.observation_space}, {first.action_space}")
        self.parts = parts
        self.offsets = np.cumsum([0] + [p.num_envs for p in parts])
        super().__init__(int(self.offsets[-1]), first.observation_space, first.action_space)

    def _split(self, indices) -> list[tuple[VecEnv, list[int]]]:
        """(part, its local indices) for the whole's ``indices`` (default: all)."""
        if indices is None:
            indices = range(self.num_envs)
        elif isinstance(indices, (int, np.integer)):
            indices = [int(indices)]
        chosen = []
        for k, part in enumerate(self.parts):
            local = [i - self.offsets[k] for i in indices if self.offsets[k] <= i < self.offsets[k + 1]]
            if local:
                chosen.append((part, [int(i) for i in local]))
        return chosen

    def seed(self, seed: int | None = None):
        if seed is None:
            return [s for part in self.parts for s in part.seed(None)]
        return [s for k, part in enumerate(self.parts) for s in part.seed(seed + int(self.offsets[k]))]

    def reset(self) -> np.ndarray:
        obs = [part.reset() for part in self.parts]
        self.reset_infos = [info for part in self.parts for info in part.reset_infos]
        return np.concatenate(obs)

    def step_async(self, actions: np.ndarray) -> None:
        for k, part in enumerate(self.parts):
            part.step_async(actions[self.offsets[k]:self.offsets[k + 1]])

    def step_wait(self):
        results = [part.step_wait() for part in self.parts]
        self.reset_infos = [info for part in self.parts for info in part.reset_infos]
        obs, rewards, dones, infos = zip(*results)
        return (np.concatenate(obs), np.concatenate(rewards), np.concatenate(dones),
                [info for part_infos in infos for info in part_infos])

    def close(self) -> None:
        for part in self.parts:
            part.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [value for part, local in self._split(indices) for value in part.get_attr(attr_name, local)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for part, local in self._split(indices):
            part.set_attr(attr_name, value, local)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return [value for part, local in self._split(indices)
                for value in part.env_method(method_name, *method_args, indices=local, **method_kwargs)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> list[bool]:
        return [flag for part, local in self._split(indices) for flag in part.env_is_wrapped(wrapper_class, local)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [image for part in self.parts for image in part.get_images()]


def _qualified(env_id: str) -> str:
    # "bicycle_env:ID" makes gym.make import the package first, so that subprocess
    # workers (forkserver/spawn) find the ids without an import of their own.
    return f"bicycle_env:{env_id}" if env_id in ENV_IDS or env_id in TASK_IDS else env_id


def make_sb3_vec_env(env_id: str, n_envs: int, seed: int | None = None, vector: str = "native",
                     info_keys: Iterable[str] | None = None, **env_kwargs: Any) -> VecEnv:
    """An SB3 ``VecEnv`` of ``n_envs`` copies of ``env_id``, seeded ``seed + i``.

    ``vector``: ``"native"`` (one :class:`BicyclePlanarVectorEnv` batch through
    :class:`SB3VecEnvAdapter`), ``"dummy"`` (SB3's ``DummyVecEnv`` of
    ``Monitor(gym.make(env_id))``, a Python loop in this process) or ``"subproc"``
    (``SubprocVecEnv``, one process per env; the caller needs a ``__main__``
    guard). All three give the same episodes for the same seed. ``env_kwargs`` go
    to the env (``road=``, ``tire=``, ``max_episode_steps=``, ``render_mode=``,
    ...); ``info_keys`` to the adapter (native only).
    """
    if vector not in VECTOR_KINDS:
        raise ValueError(f"vector must be one of {VECTOR_KINDS}, got {vector!r}")
    if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
        raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
    # SB3's make_vec_env defaults render_mode to "rgb_array"; keep the envs alike
    # (and the step free of trace keeping) unless a render mode is asked for.
    env_kwargs.setdefault("render_mode", None)
    if vector == "native":
        module, _, name = env_id.rpartition(":")
        if module:
            importlib.import_module(module)
        if gym.spec(name).vector_entry_point is None:
            raise ValueError(f"{env_id} has no native vector env; use vector='dummy'")
        venv = gym.make_vec(name, num_envs=int(n_envs), vectorization_mode="vector_entry_point",
                            autoreset_mode=AutoresetMode.SAME_STEP, **env_kwargs)
        adapter = SB3VecEnvAdapter(venv, info_keys=info_keys)
        adapter.seed(seed)
        return adapter
    if info_keys is not None:
        raise ValueError("info_keys applies to vector='native' only")
    cls = DummyVecEnv if vector == "dummy" else SubprocVecEnv
    return make_vec_env(_qualified(env_id), n_envs=int(n_envs), seed=seed, vec_env_cls=cls, env_kwargs=env_kwargs)
