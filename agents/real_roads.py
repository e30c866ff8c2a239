"""Lane keepers on real roads: the MPC, the LQR, pure pursuit (and a saved PPO agent)
on shipped OpenDRIVE roads and race circuits, and on the generated held-out roads.

    python -m agents.real_roads [--ppo DIR] [--tire linear|nonlinear] [--held-out N] [--roads report|task]
                                [--speed-lead-time S] [--json FILE] [--workers N]
    python -m agents.real_roads --spread runs/seed0 runs/seed1 runs/seed2 [--mpc-rows FILE] [--table FILE]

``--roads task`` drives the roads task's own set (its OpenDRIVE lanes, its 12
training circuits, its 6 held-out ones, generated roads), as ``python train.py
--task roads`` does after training; ``--spread`` evaluates nothing and tabulates
PPO's results per seed from the runs' ``real_roads.json`` (with ``--mpc-rows``,
against the MPC rows of another ``--json`` file of the same roads and tire).

Each real road is one episode from its start (``reset(seed=0)``: the env's small
random offset, heading and speed), to its end or, on a circuit, to the end of one
lap: the env wraps s at the lap and counts ``info["lap"]``, and the episode stops
when the first lap is complete, which counts as completed (:class:`LapLimit`). The
time limit is twice the profile's lap time.

**Speed.** The classical agents drive with ``target_speed="road"``: the env's
target (its reward and ``info["target_speed"]``) is the road's speed profile
(:mod:`bicycle_env.roads.speed_profile`, limits :data:`SPEED_LIMITS`), which they hold
with the PI speed controller aimed ``--speed-lead-time`` ahead, 1 s by default
(:class:`agents.road_speed.ProfileSpeedController`); the MPC also plans its horizon
at the profile's speeds. A PPO agent of the roads task drives with the task's
observation (the road's speed and its preview, :data:`ROADS_OBSERVATION_KWARGS`); one
trained on the lanes task's generated roads takes the observation it was trained on,
without the road-speed preview, so it drives with the constant ``target_speed`` of the
profile's speed at the road's start (which sets the start speed, as "road" does) and
holds it everywhere.

**Steer.** The env keeps its default max_steer of 0.3 rad, below the
L kappa = 0.4 rad that the circuits' tightest hairpins (curvature to 0.13 1/m) need
on their centreline: there the steer saturates and the car runs wide, inside the
circuits' 7-9 m wide track (the env's lane is the track's own edges). Shanghai's
turn 14 reaches 0.17 1/m (a 5.8 m radius, against the car's 9.8 m at full steer):
every agent runs 5.5-6.0 m wide there, which sets its RMS on that circuit.

Columns: ``completed`` (the episode reached the road end, or the time limit on a
generated road, as :mod:`agents.evaluate` counts it), RMS and max lateral error [m]
over the steps driven, the max after the first 5 s (the start offset left out),
mean speed [m/s] (arc length driven / time), the policy's wall time per step [ms]
(for the MPC mostly building and solving its QP; measured on this machine), and how
failed episodes ended.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np

from bicycle_env import GRAVITY, Road, VehicleParams, preset
from bicycle_env.common.cli import (HelpFormatter, existing_dir, existing_file, float_in, nonnegative_int,
                                   output_file, positive_int, require_extras)
from bicycle_env.envs.roads_task import ROADS_OBSERVATION_KWARGS
from bicycle_env.roads import sets
from bicycle_env.roads.speed_profile import SpeedLimits, speed_profile

PROG = "python -m agents.real_roads"
#: What the command needs beyond the core install (module -> the extra that brings it):
#: the controllers and the circuits' fits (scipy), the MPC (osqp); --ppo adds PPO_EXTRAS.
COMMAND_EXTRAS = {"scipy": "train", "osqp": "train"}
PPO_EXTRAS = {"stable_baselines3": "train", "torch": "train"}
if __name__ == "__main__":  # before the imports below, which need scipy
    require_extras(PROG, COMMAND_EXTRAS)

from .controllers import BaselineDriver, LQRLaneKeeper, PurePursuit  # noqa: E402
from .evaluate import (COMPLETED_REASONS, HELD_OUT_SEEDS, MODEL_FILE, TIRE_ENV_IDS, PPOPolicy,  # noqa: E402
                       make_eval_env, run_episode)
from .mpc import MPCLaneKeeper  # noqa: E402
from .road_speed import DEFAULT_SPEED_LEAD_TIME, ProfileSpeedController, RoadSpeed  # noqa: E402
from .training import ROADS_ENV_ID, run_observation_kwargs, run_task  # noqa: E402

#: The target-speed limits of every agent's speed controller: 20 m/s (the speed the
#: generated roads are designed for and PPO trained at), 0.3 g in a bend (the
#: generated roads' design lateral acceleration, so their profile is 20 m/s
#: throughout), and longitudinal limits inside the 2.5 m/s^2 that the front-wheel
#: torque limit (2500 N m / 0.32 m / 3090 kg) gives, with margin for the PI loop.
SPEED_LIMITS = SpeedLimits(max_speed=20.0, max_lateral_acceleration=0.3 * GRAVITY,
                           max_acceleration=1.5, max_deceleration=2.0)
#: Time limit on a real road, as a multiple of the profile's lap time.
TIME_LIMIT_FACTOR = 2.0
#: The start transient [s] (the env's random start offset of up to 0.3 m) that
#: the "settled" maximum leaves out.
SETTLE_TIME = 5.0
#: The frictions of :func:`friction_rows` (a dry road's, a wet one's).
FRICTION_MUS = (1.0, 0.6)
#: Processes that drive the table's rows by default: one per core of the project's
#: 2-core machine (fewer where there are fewer CPUs).
EVAL_WORKERS = 2
#: The classical agents, in table order.
AGENTS = ("mpc", "lqr", "pure_pursuit")
LATERAL = {"mpc": MPCLaneKeeper, "lqr": LQRLaneKeeper, "pure_pursuit": PurePursuit}
PPO = "ppo"


def lane_name(file: str, road_id: str, lane: int, road: Road) -> str:
    """A shipped OpenDRIVE lane's row name: the map, and road and lane, or "(closed)"."""
    return f"{file} (closed)" if road.closed else f"{file} road {road_id} lane {lane}"


def real_roads() -> list[tuple[str, Road]]:
    """The shipped roads evaluated (``--roads report``): the OpenDRIVE lanes (name,
    Road) and Monza, Spa and Norisring."""
    roads = [(lane_name(*lane, road), road) for lane, road in zip(sets.OPENDRIVE_LANES, sets.opendrive_lanes())]
    return roads + [(f"{name} (closed)", sets.circuit(name)) for name in ("Monza", "Spa", "Norisring")]


def lap_time(road: Road, limits: SpeedLimits = SPEED_LIMITS) -> float:
    """Time [s] to drive ``road`` at its speed profile."""
    profile = speed_profile(road, limits)
    v = profile.speed
    return float(np.sum(2.0 * np.diff(profile.s) / (v[1:] + v[:-1])))


class LapLimit(gym.Wrapper):
    """Ends an episode on a closed road (truncated) when ``laps`` laps are complete."""

    def __init__(self, env, laps: int = 1):
        super().__init__(env)
        self.laps = laps

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated or info["lap"] >= self.laps, info


def make_agent(name: str, env, limits: SpeedLimits = SPEED_LIMITS, ppo_dir: Path | None = None,
               speed_lead_time: float = DEFAULT_SPEED_LEAD_TIME):
    """The named agent for ``env``: a classical lateral controller with the road-speed
    PI controller (which aims for the profile's speed ``speed_lead_time`` [s] ahead),
    or the PPO agent saved in ``ppo_dir``."""
    if name == PPO:
        if ppo_dir is None:
            raise ValueError("the PPO agent needs its run folder (--ppo DIR)")
        # The statistics' observation space is the trained task's, with the observation
        # arguments its run recorded (other preview distances give another shape).
        env_id = ROADS_ENV_ID if run_task(ppo_dir) == "roads" else (env.spec.id if env.spec is not None else None)
        return PPOPolicy.load(ppo_dir, env_id, env_kwargs=run_observation_kwargs(ppo_dir))
    if name not in LATERAL:
        raise ValueError(f"unknown agent {name!r}; expected one of {list(AGENTS) + [PPO]}")
    kwargs = {"road_speed": RoadSpeed.from_env(env, limits)} if name == "mpc" else {}
    return BaselineDriver(LATERAL[name].from_env(env, **kwargs),
                          ProfileSpeedController.from_env(env, limits, lead_time=speed_lead_time))


class TimedPolicy:
    """A policy that sums the wall time of its calls."""

    def __init__(self, policy: Callable[..., Any]):
        self.policy = policy
        self.seconds = 0.0
        self.calls = 0

    def reset(self) -> None:
        if callable(getattr(self.policy, "reset", None)):
            self.policy.reset()

    def __call__(self, obs, info):
        start = time.perf_counter()
        action = self.policy(obs, info)
        self.seconds += time.perf_counter() - start
        self.calls += 1
        return action


def episodes_of(agent: str, seeds: Sequence[int], tire: str, env_kwargs: dict[str, Any],
                ppo_dir: Path | None = None, speed_lead_time: float = DEFAULT_SPEED_LEAD_TIME
                ) -> tuple[list[dict[str, Any]], TimedPolicy, float]:
    """Episodes of ``agent`` (:func:`make_agent`) on the env of ``env_kwargs``, one per
    seed, each kept with its trajectory, a closed road's for one lap: (episodes, the
    timed policy, the env's dt [s])."""
    env = make_eval_env(TIRE_ENV_IDS[tire], None, env_kwargs)
    road = env.unwrapped.road
    if road is not None and road.closed:
        env = LapLimit(env)
    try:
        policy = TimedPolicy(make_agent(agent, env, ppo_dir=ppo_dir, speed_lead_time=speed_lead_time))
        episodes = [run_episode(env, policy, seed, keep_trajectory=True) for seed in seeds]
        return episodes, policy, env.unwrapped.dt
    finally:
        env.close()


def drive(agent: str, seeds: Sequence[int], tire: str, env_kwargs: dict[str, Any],
          ppo_dir: Path | None = None, speed_lead_time: float = DEFAULT_SPEED_LEAD_TIME) -> dict[str, Any]:
    """Episodes of ``agent`` on the env of ``env_kwargs``, one per seed: the pooled row
    (``speed_lead_time``: :func:`make_agent`'s)."""
    episodes, policy, dt = episodes_of(agent, seeds, tire, env_kwargs, ppo_dir, speed_lead_time)
    lateral_sq = sum(e["rms_lateral_error"] ** 2 * e["steps"] for e in episodes)
    steps = sum(e["steps"] for e in episodes)
    distance = sum(_distance(e["trajectory"]["s"], e["road"]) for e in episodes)
    ended = [(e["termination_reason"], float(e["trajectory"]["s"][-1])) for e in episodes]
    settle = int(round(SETTLE_TIME / dt))
    settled = [np.abs(e["trajectory"]["lateral_error"][1 + settle:]) for e in episodes]
    return {"completed": float(np.mean([e["completed"] for e in episodes])),
            "episodes": len(episodes), "steps": steps, "distance": distance,
            "failures": [(r, s) for r, s in ended if r not in COMPLETED_REASONS],
            "rms_lateral_error": math.sqrt(lateral_sq / steps),
            "max_lateral_error": max(e["max_lateral_error"] for e in episodes),
            "settled_max_lateral_error": max((float(a.max()) for a in settled if len(a)), default=math.nan),
            "mean_speed": distance / (steps * dt),
            "ms_per_step": 1e3 * policy.seconds / policy.calls}


def _distance(s: np.ndarray, road: Road) -> float:
    """Arc length [m] driven along ``s`` (wrapped at a closed road's lap)."""
    if not road.closed:
        return float(s[-1] - s[0])
    return float(np.sum(np.mod(np.diff(s) + 0.5 * road.lap_length, road.lap_length) - 0.5 * road.lap_length))


def task_roads(held_out_seeds: Sequence[int] = HELD_OUT_SEEDS) -> list[tuple[str, list[Road]]]:
    """The roads task's evaluation (``--roads task``): (row name, roads) for the
    OpenDRIVE lanes, each circuit (those of its training set, then the held-out ones,
    marked so), and one row of generated roads (:func:`bicycle_env.roads.sets.generated_roads`
    from the held-out seeds, clear of the task's own generated roads)."""
    table = [(name, [road]) for name, road in real_roads()[:len(sets.OPENDRIVE_LANES)]]
    table += [(f"{name} (closed)", [sets.circuit(name)]) for name in sets.TRAINING_CIRCUITS]
    table += [(f"{name} (closed, held out)", [sets.circuit(name)]) for name in sets.HELD_OUT_CIRCUITS]
    if held_out_seeds:
        generated = sets.generated_roads(len(held_out_seeds), held_out_seeds[0])
        table.append((f"generated roads, seeds {held_out_seeds[0]}-{held_out_seeds[-1]}", list(generated)))
    return table


def pooled(results: Sequence[dict[str, Any]], dt: float) -> dict[str, Any]:
    """One row from the rows of several roads (completion over episodes, RMS over steps)."""
    steps = sum(r["steps"] for r in results)
    episodes = sum(r["episodes"] for r in results)
    return {"completed": sum(r["completed"] * r["episodes"] for r in results) / episodes,
            "episodes": episodes, "steps": steps, "distance": sum(r["distance"] for r in results),
            "failures": [f for r in results for f in r["failures"]],
            "rms_lateral_error": math.sqrt(sum(r["rms_lateral_error"] ** 2 * r["steps"] for r in results) / steps),
            "max_lateral_error": max(r["max_lateral_error"] for r in results),
            "settled_max_lateral_error": max(r["settled_max_lateral_error"] for r in results),
            "mean_speed": sum(r["distance"] for r in results) / (steps * dt),
            "ms_per_step": sum(r["ms_per_step"] * r["steps"] for r in results) / steps}


def road_kwargs(agent: str, road: Road, task: str, params: VehicleParams | None = None,
                observation: dict[str, Any] | None = None) -> dict[str, Any]:
    """The env arguments ``agent`` drives ``road`` with (in the vehicle ``params``, or
    the env's default): the classical agents and a roads-task PPO agent at the road's
    speed profile (the PPO agent with the roads task's observation), a lanes-task PPO
    agent at the profile's start speed held; a PPO agent with the ``observation``
    arguments its run trained with too (``training.run_observation_kwargs``)."""
    steps = int(math.ceil(TIME_LIMIT_FACTOR * lap_time(road) / 0.05))
    kwargs = {"road": road, "max_episode_steps": steps}
    if params is not None:
        kwargs["params"] = params
    if agent == PPO and task == "roads":
        kwargs.update(ROADS_OBSERVATION_KWARGS)
    elif agent == PPO:
        kwargs["target_speed"] = float(speed_profile(road, SPEED_LIMITS).speed_at(0.0))
    else:
        kwargs.update(target_speed="road", speed_limits=SPEED_LIMITS)
    if agent == PPO and observation:
        kwargs.update(observation)
    return kwargs


def drive_roads(agent: str, roads: Sequence[Road], tire: str, task: str, ppo_dir: Path | None,
                vehicles: Sequence[VehicleParams | None] = (None,),
                speed_lead_time: float = DEFAULT_SPEED_LEAD_TIME) -> dict[str, Any]:
    """One episode of ``agent`` on each road in each vehicle (None: the env's default),
    as :func:`road_kwargs` sets it up, pooled into one row, with ``profile_speed``: the
    speed profile's mean speed over the roads (a lap of a circuit)."""
    observation = run_observation_kwargs(ppo_dir)
    results = [drive(agent, [0], tire, road_kwargs(agent, road, task, params, observation), ppo_dir,
                     speed_lead_time=speed_lead_time)
               for road in roads for params in vehicles]
    row = results[0] if len(results) == 1 else pooled(results, 0.05)
    row["profile_speed"] = sum(r.length for r in roads) / sum(lap_time(r) for r in roads)
    return row


def default_workers() -> int:
    """:data:`EVAL_WORKERS`, at most one per CPU."""
    return max(1, min(EVAL_WORKERS, os.cpu_count() or 1))


def _row_jobs(agents: Sequence[str], tire: str, ppo_dir: Path | None, held_out_seeds: Sequence[int],
              roads: str, speed_lead_time: float) -> list[tuple[str, str, Callable[..., dict[str, Any]], tuple]]:
    """The table :func:`rows` yields, as (road, agent, the drive function, its arguments)."""
    task = run_task(ppo_dir)
    observation = run_observation_kwargs(ppo_dir)
    if roads == "task":
        return [(row_name, agent, drive_roads, (agent, row_roads, tire, task, ppo_dir, (None,), speed_lead_time))
                for row_name, row_roads in task_roads(held_out_seeds) for agent in agents]
    jobs = [(road_name, agent, drive, (agent, [0], tire, road_kwargs(agent, road, task, observation=observation),
                                       ppo_dir, speed_lead_time))
            for road_name, road in real_roads() for agent in agents]
    if not held_out_seeds:
        return jobs
    held_out = f"generated, seeds {held_out_seeds[0]}-{held_out_seeds[-1]}"
    if task == "roads":
        # A roads-task agent's observation needs a road's speed profile, which the
        # env's seeded random roads lack: the same roads, generated and fixed.
        generated = sets.generated_roads(len(held_out_seeds), held_out_seeds[0])
        return jobs + [(held_out, agent, drive_roads, (agent, generated, tire, task, ppo_dir, (None,), speed_lead_time))
                       for agent in agents]
    return jobs + [(held_out, agent, drive, (agent, list(held_out_seeds), tire, {}, ppo_dir, speed_lead_time))
                   for agent in agents]


def _run_job(job: tuple[str, str, Callable[..., dict[str, Any]], tuple]) -> dict[str, Any]:
    _, _, function, arguments = job
    return function(*arguments)


def _start_worker() -> None:
    # Each process drives one episode at a time: a second torch thread would only
    # take the other process's core (and the main process sets one, so the PPO rows
    # come out the same in either).
    try:
        import torch
    except ImportError:
        return
    torch.set_num_threads(1)


def rows(agents: Sequence[str], tire: str, ppo_dir: Path | None,
         held_out_seeds: Sequence[int] = HELD_OUT_SEEDS, roads: str = "report",
         speed_lead_time: float = DEFAULT_SPEED_LEAD_TIME, workers: int = 1):
    """(road, agent, result) for every real road and the generated held-out roads, in
    table order; ``roads="task"``: the roads of :func:`task_roads`; ``speed_lead_time``:
    the classical agents' (:func:`make_agent`). ``workers`` > 1 drives the rows in that
    many processes (spawned: each loads the kernels from numba's cache, so fill it
    first, as any env made in this process has); the rows are the same but for
    ``ms_per_step``, a wall time."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    jobs = _row_jobs(agents, tire, ppo_dir, held_out_seeds, roads, speed_lead_time)
    if workers == 1 or len(jobs) <= 1:
        for job in jobs:
            yield job[0], job[1], _run_job(job)
        return
    with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=multiprocessing.get_context("spawn"),
                             initializer=_start_worker) as pool:
        for job, result in zip(jobs, pool.map(_run_job, jobs)):
            yield job[0], job[1], result


def friction_rows(agents: Sequence[str], tire: str, ppo_dir: Path | None, presets: Sequence[str],
                  mus: Sequence[float] = FRICTION_MUS, speed_lead_time: float = DEFAULT_SPEED_LEAD_TIME):
    """(mu, agent, result) on the roads task's held-out circuits, one lap of each in
    each preset at each friction ``mus``, pooled per mu; the classical agents are built
    from the env, so they know the true vehicle and its mu (``speed_lead_time``:
    :func:`make_agent`'s)."""
    task = run_task(ppo_dir)
    circuits = sets.held_out_circuits()
    for mu in mus:
        vehicles = [preset(name).replace(mu=float(mu)) for name in presets]
        for agent in agents:
            yield mu, agent, drive_roads(agent, circuits, tire, task, ppo_dir, vehicles,
                                         speed_lead_time=speed_lead_time)


def _ended(failures: Sequence[tuple[str, float]]) -> str:
    """The "ended" cell: how the first three failed episodes ended, and how many more."""
    ended = ", ".join(f"{reason} at s={s:.0f} m" for reason, s in failures[:3])
    return ended + (f" (+{len(failures) - 3})" if len(failures) > 3 else "")


FRICTION_HEADER = ("| mu | agent | laps | completed | RMS lat [m] | max lat [m] | mean speed [m/s] | ended |\n"
                   "|---:|---|---:|---:|---:|---:|---:|---|")


def format_friction_row(mu: float, agent: str, r: dict[str, Any]) -> str:
    """One Markdown row of the per-mu table (:data:`FRICTION_HEADER`)."""
    ended = _ended(r["failures"])
    return (f"| {mu:.1f} | {agent} | {r['episodes']} | {r['completed']:.0%} | {r['rms_lateral_error']:.3f} | "
            f"{r['max_lateral_error']:.3f} | {r['mean_speed']:.1f} | {ended} |")


TABLE_HEADER = ("| road | agent | completed | RMS lat [m] | max lat [m] | max lat after 5 s [m] | "
                "mean speed [m/s] | ms/step | ended |\n|---|---|---:|---:|---:|---:|---:|---:|---|")


def format_row(road_name: str, agent: str, r: dict[str, Any]) -> str:
    """One Markdown row of the table (:data:`TABLE_HEADER`)."""
    ended = _ended(r["failures"])
    return (f"| {road_name} | {agent} | {r['completed']:.0%} | {r['rms_lateral_error']:.3f} | "
            f"{r['max_lateral_error']:.3f} | {r['settled_max_lateral_error']:.3f} | "
            f"{r['mean_speed']:.1f} | {r['ms_per_step']:.2f} | {ended} |")


def lap_trajectories(agents: Sequence[str], road: Road, tire: str, ppo_dir: Path | None,
                     speed_lead_time: float = DEFAULT_SPEED_LEAD_TIME) -> dict[str, dict]:
    """Each agent's one episode on ``road`` (as the table drives it): agent -> its
    trajectory (x, y, s, lateral_error, vx, ...), for :func:`agents.plotting.plot_lap`."""
    task = run_task(ppo_dir)
    observation = run_observation_kwargs(ppo_dir)
    return {agent: episodes_of(agent, [0], tire, road_kwargs(agent, road, task, observation=observation), ppo_dir,
                               speed_lead_time)[0][0]["trajectory"]
            for agent in agents}


SPREAD_HEADER = ("| seed | training [s] | steps/s | trained and generated roads completed | held-out laps completed | "
                 "RMS lat on real roads, PPO (MPC) [m] | PPO / MPC RMS, median | worst | "
                 "mean speed / profile, lowest |\n|---:|---:|---:|---:|---:|---:|---:|---|---:|")


@dataclass(frozen=True)
class TaskFigures:
    """PPO on a roads-task table (the rows of :func:`rows` with ``roads="task"``): the
    row names by kind, the trained rows it did not complete, its completion of the
    held-out circuits' laps, its RMS lateral error over the MPC's per real road, and
    its mean speed over the profile's per real road it completed (a road it left has
    no lap's mean speed; the completion counts it)."""

    trained: tuple[str, ...]
    real: tuple[str, ...]
    missed: tuple[str, ...]
    held_out_laps: float
    mpc_ratios: dict[str, float]
    profile_ratios: dict[str, float]

    @classmethod
    def of(cls, table: Sequence[dict[str, Any]]) -> "TaskFigures":
        rows = {(r["road"], r["agent"]): r for r in table}
        roads = list(dict.fromkeys(r["road"] for r in table))
        trained = tuple(name for name in roads if "held out" not in name)
        held_out = [name for name in roads if "held out" in name]
        real = tuple(name for name in roads if not name.startswith("generated"))
        ppo = {name: rows[(name, PPO)] for name in roads}
        return cls(trained=trained, real=real,
                   missed=tuple(name for name in trained if ppo[name]["completed"] < 1.0),
                   held_out_laps=sum(ppo[name]["completed"] for name in held_out) / max(len(held_out), 1),
                   mpc_ratios={name: ppo[name]["rms_lateral_error"] / rows[(name, "mpc")]["rms_lateral_error"]
                               for name in real},
                   profile_ratios={name: ppo[name]["mean_speed"] / ppo[name]["profile_speed"] for name in real
                                   if ppo[name]["completed"] == 1.0})


def with_mpc_rows(table: Sequence[dict[str, Any]], mpc_rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """``table`` (rows of :func:`rows`) with its MPC rows replaced by those of
    ``mpc_rows`` (another run of the same roads and tire, e.g. ``--speed-lead-time 0``)."""
    others: dict[str, dict[str, Any]] = {}
    for row in mpc_rows:
        if row["agent"] == "mpc":
            if row["road"] in others:
                raise ValueError(f"the MPC rows given hold {row['road']} twice")
            others[row["road"]] = row
    missing = [r["road"] for r in table if r["agent"] == "mpc" and r["road"] not in others]
    if missing:
        raise ValueError(f"the MPC rows given have no row for {', '.join(missing)}")
    return [others[r["road"]] if r["agent"] == "mpc" else r for r in table]


def spread_row(seed: int, report: dict[str, Any], mpc_rows: Sequence[dict[str, Any]] | None = None) -> str:
    """One row of :data:`SPREAD_HEADER` from a roads run's real_roads.json contents:
    PPO's completion (trained roads, held-out circuits), its RMS lateral error pooled
    over the real roads' steps, its ratio to the MPC's per real road, and its speed;
    with ``mpc_rows``, the MPC's figures are those rows' (:func:`with_mpc_rows`)."""
    table = report["rows"] if mpc_rows is None else with_mpc_rows(report["rows"], mpc_rows)
    figures = TaskFigures.of(table)
    rows = {(r["road"], r["agent"]): r for r in table}

    def pooled_rms(agent: str) -> float:
        runs = [rows[(name, agent)] for name in figures.real]
        return math.sqrt(sum(r["rms_lateral_error"] ** 2 * r["steps"] for r in runs) / sum(r["steps"] for r in runs))

    ratios = figures.mpc_ratios
    worst = max(ratios, key=ratios.get)
    speed = min(figures.profile_ratios.values(), default=0.0)
    completed = len(figures.trained) - len(figures.missed)
    return (f"| {seed} | {report['train_seconds']:.0f} | {report['steps_per_second']:,.0f} | "
            f"{completed} of {len(figures.trained)} | {figures.held_out_laps:.0%} | "
            f"{pooled_rms(PPO):.3f} ({pooled_rms('mpc'):.3f}) | "
            f"{float(np.median(list(ratios.values()))):.1f}x | {worst.split(' (')[0]} {ratios[worst]:.1f}x | "
            f"{speed:.0%} |")


def spread_table(run_dirs: Sequence[Path], mpc_report: dict[str, Any] | None = None) -> str:
    """The per-seed table of roads runs (each a train.py --task roads folder); with
    ``mpc_report`` (the contents of a ``--roads task --json`` file on the runs' tire),
    against its MPC rows (:func:`spread_row`)."""
    lines = [SPREAD_HEADER]
    for run in run_dirs:
        seed = json.loads((run / "config.json").read_text())["args"]["seed"]
        report = json.loads((run / "real_roads.json").read_text())
        mpc_rows = None
        if mpc_report is not None:
            if mpc_report.get("roads") != "task" or mpc_report.get("tire") != report.get("tire"):
                raise ValueError(f"it drove --roads {mpc_report.get('roads')} on the {mpc_report.get('tire')} tire, "
                                 f"{run} the roads task on the {report.get('tire')} tire")
            mpc_rows = mpc_report["rows"]
        lines.append(spread_row(seed, report, mpc_rows))
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    require_extras(PROG, COMMAND_EXTRAS)
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0],
                                     formatter_class=HelpFormatter)
    parser.add_argument("--ppo", type=existing_dir, default=None, metavar="DIR",
                        help="a train.py run folder (model.zip, vecnormalize.pkl) to evaluate too")
    parser.add_argument("--tire", choices=sorted(TIRE_ENV_IDS), default="linear", help="tire model to drive on")
    parser.add_argument("--held-out", type=nonnegative_int, default=len(HELD_OUT_SEEDS), metavar="N",
                        help="generated held-out roads, seeds %d.." % HELD_OUT_SEEDS[0])
    parser.add_argument("--roads", choices=["report", "task"], default="report",
                        help="report: 3 OpenDRIVE lanes, Monza, Spa, Norisring; task: the roads task's lanes, "
                             "its training and held-out circuits, generated roads (BicycleRoads-v0)")
    parser.add_argument("--speed-lead-time", type=float_in(0.0, 10.0, low_open=False, unit="s"),
                        default=None, metavar="S",
                        help=f"the classical agents' speed controller aims for the profile's speed this far "
                             f"ahead [s] ({DEFAULT_SPEED_LEAD_TIME:g} s without it; 0: the speed at s, which the "
                             "roads task's reward asks PPO for)")
    parser.add_argument("--json", type=output_file, default=None, help="also write the rows to this JSON file")
    parser.add_argument("--workers", type=positive_int, default=default_workers(), metavar="N",
                        help="processes that drive the rows (the rows are the same for any number, but for the "
                             "policy's ms per step)")
    parser.add_argument("--spread", type=existing_dir, nargs="+", default=None, metavar="DIR",
                        help="evaluate nothing: print the per-seed table of these train.py --task roads runs "
                             "(from each one's real_roads.json)")
    parser.add_argument("--mpc-rows", type=existing_file, default=None, metavar="JSON",
                        help="--spread: the MPC's figures from this --json file of the same roads (e.g. one with "
                             "--speed-lead-time 0) instead of each run's own")
    parser.add_argument("--table", type=output_file, default=None, help="--spread: also write the table here")
    args = parser.parse_args(argv)
    if args.mpc_rows is not None and args.spread is None:
        parser.error("argument --mpc-rows: it goes with --spread")
    if args.spread is not None and (args.ppo is not None or args.speed_lead_time is not None):
        parser.error("argument --spread: it evaluates nothing, so --ppo and --speed-lead-time do not go with it")
    lead = DEFAULT_SPEED_LEAD_TIME if args.speed_lead_time is None else args.speed_lead_time
    if args.spread is not None:
        missing = [str(run) for run in args.spread if not (run / "real_roads.json").is_file()]
        if missing:
            parser.error(f"argument --spread: no real_roads.json in {', '.join(missing)}")
        if args.mpc_rows is None:
            table = spread_table(args.spread)
        else:
            try:
                table = spread_table(args.spread, json.loads(args.mpc_rows.read_text()))
            except (ValueError, KeyError, TypeError) as error:
                parser.error(f"argument --mpc-rows: {args.mpc_rows} is not an agents.real_roads --json file "
                             f"of the runs' roads ({error})")
        print(table, end="")
        if args.table is not None:
            args.table.write_text(table)
        return 0
    if args.ppo is not None:
        require_extras(PROG, PPO_EXTRAS)
    if args.ppo is not None and not (args.ppo / MODEL_FILE).is_file():
        parser.error(f"argument --ppo: no {MODEL_FILE} in {args.ppo}")
    agents = list(AGENTS)
    if args.ppo is not None:
        agents.append(PPO)
    else:
        print("no --ppo DIR: the PPO agent is not evaluated", file=sys.stderr)
    if args.ppo is not None:
        import torch
        torch.set_num_threads(1)  # one small MLP per step: more threads only contend
    limits = SPEED_LIMITS
    print(f"tire {args.tire}; speed profile: max {limits.max_speed:g} m/s, lateral "
          f"{limits.max_lateral_acceleration:.2f} m/s^2, accel {limits.max_acceleration:g} m/s^2, "
          f"braking {limits.max_deceleration:g} m/s^2")
    print(TABLE_HEADER)
    seeds = list(range(HELD_OUT_SEEDS[0], HELD_OUT_SEEDS[0] + args.held_out))
    table = []
    for road_name, agent, r in rows(agents, args.tire, args.ppo, seeds, roads=args.roads,
                                    speed_lead_time=lead, workers=args.workers):
        table.append({"road": road_name, "agent": agent, **r})
        print(format_row(road_name, agent, r), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps({"tire": args.tire, "roads": args.roads, "ppo_task": run_task(args.ppo),
                                         "speed_lead_time": lead, "rows": table}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
