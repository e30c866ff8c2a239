"""Reliability across copies and processes: pickling, deep copies and subprocesses
give bit-identical continuations, and the envs run under Gymnasium's AsyncVectorEnv
and Stable-Baselines3's SubprocVecEnv with the spawn and forkserver start methods."""

from __future__ import annotations

import copy
import functools
import hashlib
import os
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from bicycle_env import BicyclePlanarVectorEnv, Road
from bicycle_env.core.layouts import INFO_KEYS

from reliability import (  # the shared checks and settings
    N_WORKERS,
    assert_vector_infos_equal,
    transition_bytes,
)
from reliability import one_numba_thread  # noqa: F401  (a fixture)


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
@pytest.mark.parametrize("road", ["random", "circuit"])
def test_a_copy_shares_nothing_with_the_original_and_keeps_its_own_views(road, dumper):
    """The single env keeps its record, vehicle, task array and road profile as views
    of one work array: a copy's views are of its own work array (stepping the original
    leaves the copy alone), and the copy's road is the one its episode drives: the
    random road drawn before the copy, or the circuit's (a lane-table task)."""
    kwargs = {"road": Road.circle(60.0, 2 * np.pi * 60.0, closed=True), "random_start": True} \
        if road == "circuit" else {}
    env = gym.make("BicyclePlanar-v0", max_episode_steps=150, **kwargs)
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    for _ in range(20):
        env.step(rng.uniform(-0.2, 0.2, 2).astype(np.float32))
    clone = DUMPERS[dumper](env)
    assert np.array_equal(clone.unwrapped.road.knot_curvature, env.unwrapped.road.knot_curvature)
    # Bit-identical through terminations and resets (a random road's draws included).
    assert step_both(env, clone, rng.uniform(-1, 1, (300, 2)).astype(np.float32)) >= 1
    assert np.array_equal(clone.unwrapped.road.knot_curvature, env.unwrapped.road.knot_curvature)
    state = clone.unwrapped.state
    for _ in range(5):
        env.step(rng.uniform(-1, 1, 2).astype(np.float32))
    assert np.array_equal(clone.unwrapped.state, state)
    assert not np.array_equal(env.unwrapped.state, state)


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
            digest.update(np.ascontiguousarray(infos["termination_code"]).tobytes())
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
        "import sys; sys.path.insert(0, sys.argv[1]); import test_reliability_processes as t\n"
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
                assert pi["termination_code"] == di["termination_code"]
            done_count += int(p_done.sum())
        assert done_count >= 2
    finally:
        subproc.close()
        dummy.close()
