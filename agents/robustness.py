"""The robustness study: does training on a distribution of vehicles, grips and
actuators give a lane keeper that survives them? (issue 13, item 7)

    python -m agents.robustness                         # the study (its time: docs/robustness.md)
    python -m agents.robustness --timesteps 2000 --roads 1 --out /tmp/rb   # a smoke run

It trains through the PPO machinery that ``python train.py`` runs
(:mod:`agents.training`: ``PPOSettings``, ``train``, ``make_training_env``). It

1. trains three PPO agents with the same budget (``--timesteps`` each) and the same
   settings (``agents.training.PPOSettings``, 8 native envs):

   * **nominal**: the report's vehicle (``VehicleParams()``, mu 1.0), ideal actuators;
   * **distribution**: :data:`TRAINING_DISTRIBUTION`, a vehicle drawn at every reset
     (one of the five presets of ``bicycle_env.vehicle.presets``, a payload of 0-300 kg
     0.8 m either side of the CG, mu uniform in [0.25, 1.05]). A distribution does
     not draw actuators (``Actuators`` is one setting per env), so the actuators are
     fixed per sub-env: the 8 training envs are 4 native batches of 2, one per
     setting of :data:`TRAINING_ACTUATORS` (ideal, and three lags and rate limits
     around the held-out one), joined by ``bicycle_env.envs.sb3.ConcatVecEnv``;
   * **context**: the distribution agent's envs with ``context_obs=True``: the
     informed agent, which sees the drawn vehicle's parameters (mu included) in its
     observation. The other two are blind to the vehicle;

2. evaluates all three, the LQR driver tuned for the nominal vehicle and the LQR driver
   given each vehicle's true parameters (``agents.controllers.BaselineDriver``: LQR
   steering and PI speed control), on the held-out grid :func:`held_out_grid`: every
   preset x mu {1.0, 0.6, 0.3} x actuators {ideal, lagged} (:data:`GRID_ACTUATORS`)
   x ``--roads`` roads (seeds 10000 on, which no training env resets with), one
   episode per cell, on ``BicyclePlanarNonlinear-v0`` (the linear tire has no grip
   limit). The PPO agents run batched in the native vector env (one batch per
   actuator setting, a vehicle per sub-env), the LQRs in single envs;

3. prints the table (completion rate and RMS lateral error of every agent: all
   cells, then per preset, per mu, per actuator setting), the goal's numbers and the
   wall time, and writes the JSON (``--json``) and the plot (``--plot``).

**Speed.** The roads are the envs' default random roads (designed for 0.3 g at 20
m/s: the same geometry for every seed as ``gym.make`` gives), driven at
:data:`TARGET_SPEED` = 22 m/s, so the tightest bends ask for 0.3 g (22/20)^2 = 0.36
g: more than mu 0.3 gives, less than mu 0.6. On 10 roads the true-parameter LQR,
which holds the target speed, completes 4-5 of 10 per preset at mu 0.3 (ideal
actuators) and every road at mu 0.6 and 1.0 (how the speed was chosen: see
docs/performance.md); to complete the rest a driver must slow down for the bends.

**Substeps.** The study runs 6 RK4 substeps per 50 ms period (the ids' default is
4): the CommonRoad cars' lateral dynamics below the slip speed floor are too fast
for 4 (the env refuses them), and one integrator for every cell keeps them alike.

**Goal** (the issue's): PPO on the distribution completes at least 95% of the cells
that the true-parameter LQR completes, and beats nominal PPO on the low-grip (mu 0.3)
and on the lagged cells ("beats": a higher completion rate, or the same and a lower
RMS lateral error). The command prints whether it holds, and by how much, for each
agent trained on the distribution (blind and informed); it is met when one meets all
three.

RMS lateral error of a group is pooled over every step of its episodes, completed or
not (``agents.evaluate.summarise``), so an agent that leaves the lane early is
measured on its shorter episode.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import gymnasium as gym
import numpy as np

import bicycle_env  # noqa: F401  (registers the env ids)
from bicycle_env.vehicle.actuators import Actuators
from bicycle_env.common.cli import (
    HelpFormatter,
    nonnegative_int,
    output_dir,
    output_file,
    positive_int,
    require_extras,
)
from bicycle_env.vehicle.distributions import PointLoad, VehicleDistribution
from bicycle_env.vehicle.params import GRAVITY, VehicleParams
from bicycle_env.core.layouts import TERMINATION_REASONS
from bicycle_env.vehicle.presets import PRESETS, preset

PROG = "python -m agents.robustness"
#: What the command needs beyond the core install (module -> the extra that brings it):
#: the LQR drivers (scipy), training (SB3, torch, TensorBoard logs), the plot.
COMMAND_EXTRAS = {"scipy": "train", "stable_baselines3": "train", "torch": "train", "tensorboard": "train",
                  "matplotlib": "train"}
if __name__ == "__main__":  # before the imports below, which need scipy
    require_extras(PROG, COMMAND_EXTRAS)

from . import training  # noqa: E402
from .controllers import BaselineDriver, LQRLaneKeeper, SpeedController  # noqa: E402
from .evaluate import (COMPLETED_REASONS, HELD_OUT_SEED_START, TIME_LIMIT, PPOPolicy, run_episode,  # noqa: E402
                       summarise)

ENV_ID = "BicyclePlanarNonlinear-v0"
#: Speed [m/s] the roads are designed for at ROAD_LATERAL_ACCELERATION: the envs'
#: default road geometry (``road_max_lateral_acceleration`` 0.3 g at 20 m/s).
ROAD_DESIGN_SPEED = 20.0
ROAD_LATERAL_ACCELERATION = 0.3 * GRAVITY
#: Target speed of the study [m/s] (see the module docstring).
TARGET_SPEED = 22.0
#: RK4 substeps per control period (see the module docstring).
SUBSTEPS = 6
#: The grid's vehicles: every preset.
GRID_PRESETS = tuple(PRESETS)
GRID_MU = (1.0, 0.6, 0.3)
#: The held-out actuators: a 0.1 s steer lag, 0.4 rad/s steer rate limit (road wheel;
#: 6.4 rad/s at a 16:1 steering wheel), 0.25 s torque lag, one period (50 ms) of delay.
GRID_ACTUATORS = {
    "ideal": Actuators(),
    "lagged": Actuators(steer_lag=0.1, steer_rate_limit=0.4, torque_lag=0.25, delay_steps=1),
}
#: Actuators of the distribution agent's training envs, one per pair of sub-envs.
TRAINING_ACTUATORS = (
    Actuators(),
    Actuators(steer_lag=0.05, steer_rate_limit=0.8, torque_lag=0.1, delay_steps=0),
    Actuators(steer_lag=0.12, steer_rate_limit=0.35, torque_lag=0.3, delay_steps=1),
    Actuators(steer_lag=0.2, steer_rate_limit=0.25, torque_lag=0.4, delay_steps=2),
)
#: The distribution agent's vehicles (the payload's position range stays inside the
#: shortest CG-to-axle distance of the presets, the Ford Escort's a = 0.88 m).
TRAINING_DISTRIBUTION = VehicleDistribution(
    vehicles=GRID_PRESETS, load=PointLoad(mass=(0.0, 300.0), position=(-0.8, 0.8)), mu=(0.25, 1.05))
NOMINAL_VEHICLE = VehicleParams()
N_TRAINING_ENVS = 8
DEFAULT_TIMESTEPS = 2_000_000
DEFAULT_ROADS = 10
DEFAULT_OUT = Path("runs/robustness")
#: The agents, in the table's order.
AGENTS = ("ppo_nominal", "ppo_distribution", "ppo_context", "lqr_nominal", "lqr_true")
PPO_RUNS = {"ppo_nominal": "nominal", "ppo_distribution": "distribution", "ppo_context": "context"}
#: The agents trained on the distribution, whose goal the study measures.
DISTRIBUTION_AGENTS = ("ppo_distribution", "ppo_context")
#: The group kinds of the table, in order, and the cell field each groups by.
GROUP_FIELDS = (("preset", "preset"), ("mu", "mu"), ("actuators", "actuators"))
LOW_GRIP_MU = 0.3
LAGGED = "lagged"
GOAL_SHARE = 0.95


def study_env_kwargs(params: VehicleParams | VehicleDistribution, actuators: Actuators,
                     context_obs: bool = False) -> dict[str, Any]:
    """``gymnasium.make(ENV_ID, **kwargs)`` arguments of the study's envs."""
    return {"params": params, "actuators": actuators, "target_speed": TARGET_SPEED, "substeps": SUBSTEPS,
            "road_max_lateral_acceleration": road_max_lateral_acceleration(), "context_obs": context_obs}


def road_max_lateral_acceleration() -> float:
    """The ``road_max_lateral_acceleration`` [m/s^2] at TARGET_SPEED that gives the
    roads designed for ROAD_LATERAL_ACCELERATION at ROAD_DESIGN_SPEED (the same
    curvature): a_y = v^2 kappa."""
    return ROAD_LATERAL_ACCELERATION * (TARGET_SPEED / ROAD_DESIGN_SPEED) ** 2


# --- the grid ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Cell:
    """One episode of the grid: a preset at a friction, an actuator setting, a road."""

    preset: str
    mu: float
    actuators: str
    seed: int

    @property
    def params(self) -> VehicleParams:
        return preset(self.preset).replace(mu=self.mu)

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return study_env_kwargs(self.params, GRID_ACTUATORS[self.actuators])


def road_seeds(n_roads: int) -> tuple[int, ...]:
    """The held-out road seeds: ``n_roads`` from agents.evaluate's HELD_OUT_SEED_START."""
    if isinstance(n_roads, bool) or not isinstance(n_roads, int) or n_roads < 1:
        raise ValueError(f"n_roads must be an integer >= 1, got {n_roads!r}")
    return tuple(range(HELD_OUT_SEED_START, HELD_OUT_SEED_START + n_roads))


def held_out_grid(n_roads: int = DEFAULT_ROADS, presets: Sequence[str] = GRID_PRESETS,
                  mus: Sequence[float] = GRID_MU, actuators: Sequence[str] = tuple(GRID_ACTUATORS)
                  ) -> list[Cell]:
    """Every preset x mu x actuator setting x road, in that nesting order."""
    for name in presets:
        preset(name)
    unknown = [a for a in actuators if a not in GRID_ACTUATORS]
    if unknown:
        raise ValueError(f"unknown actuator settings {unknown}; expected some of {list(GRID_ACTUATORS)}")
    return [Cell(p, float(mu), a, seed) for p in presets for mu in mus for a in actuators
            for seed in road_seeds(n_roads)]


def training_reset_seeds(seed: int, n_envs: int = N_TRAINING_ENVS) -> set[int]:
    """The seeds the training runs reset envs with: ``seed + i`` for each training
    env, and the run's periodic-evaluation env. Later episodes draw their roads from
    each env's stream."""
    return set(range(seed, seed + n_envs)) | {seed + training.PERIODIC_EVAL_SEED_OFFSET}


# --- training ---------------------------------------------------------------------------

def split_envs(n_envs: int, n_settings: int) -> list[int]:
    """Sub-envs per setting: ``n_envs`` shared as evenly as possible, the first
    settings taking the remainder; settings left without an env are dropped."""
    counts = [n_envs // n_settings + (k < n_envs % n_settings) for k in range(n_settings)]
    return [c for c in counts if c > 0]


def training_env_factory(params: VehicleParams | VehicleDistribution, actuators: Sequence[Actuators],
                         context_obs: bool = False) -> Callable[[int, int, str], Any]:
    """``make_env(n_envs, seed, vector)`` for ``agents.training.train``: the envs shared among
    the ``actuators`` settings (:func:`split_envs`), one VecEnv per setting (env ``i``
    of the whole seeded ``seed + i``), joined by ConcatVecEnv when more than one."""
    # bicycle_env.envs.sb3 imports stable_baselines3 at its top: loaded on first use.
    from bicycle_env.envs.sb3 import ConcatVecEnv

    def make_env(n_envs: int, seed: int, vector: str):
        parts, offset = [], 0
        for setting, count in zip(actuators, split_envs(n_envs, len(actuators))):
            parts.append(training.make_training_env(ENV_ID, count, seed + offset, vector,
                                           **study_env_kwargs(params, setting, context_obs)))
            offset += count
        return parts[0] if len(parts) == 1 else ConcatVecEnv(parts)

    return make_env


def training_setups() -> dict[str, tuple[VehicleParams | VehicleDistribution, tuple[Actuators, ...], bool]]:
    """Run name -> (vehicle or distribution, actuator settings of its envs, whether
    its observation holds the vehicle's context)."""
    return {"nominal": (NOMINAL_VEHICLE, (GRID_ACTUATORS["ideal"],), False),
            "distribution": (TRAINING_DISTRIBUTION, TRAINING_ACTUATORS, False),
            "context": (TRAINING_DISTRIBUTION, TRAINING_ACTUATORS, True)}


def train_agents(out: Path, timesteps: int, seed: int, threads: int) -> dict[str, dict]:
    """Train the PPO agents into ``out/<run>``; returns run name -> agents.training.train's timing."""
    timings = {}
    for name, (params, actuators, context_obs) in training_setups().items():
        args = training.parse_args([
            "--timesteps", str(timesteps), "--tire", "nonlinear", "--seed", str(seed),
            "--n-envs", str(N_TRAINING_ENVS), "--vector", "native", "--out", str(out / name), "--force",
            # No periodic evaluation or intermediate checkpoints: the study evaluates at the end.
            "--eval-every", str(timesteps + 1), "--checkpoint-every", str(timesteps + 1),
            "--threads", str(threads), "--no-progress"])
        config = {"id": ENV_ID, "params": repr(params), "actuators": [asdict(a) for a in actuators],
                  **{k: v for k, v in study_env_kwargs(params, actuators[0], context_obs).items()
                     if k not in ("params", "actuators")}}
        print(f"training ppo_{name}: {timesteps:,} steps", flush=True)
        timings[name] = training.train(args, make_env=training_env_factory(params, actuators, context_obs),
                                    env_config=config)
        print(f"  {timings[name]['train_seconds']:.0f} s ({timings[name]['steps_per_second']:,.0f} steps/s)",
              flush=True)
    return timings


# --- evaluation -------------------------------------------------------------------------

BatchPolicy = Callable[[np.ndarray], np.ndarray]


def ppo_batch_policy(policy: PPOPolicy) -> BatchPolicy:
    """A saved PPO agent acting on a batch of observations (deterministic actions)."""

    def act(obs: np.ndarray) -> np.ndarray:
        action, _ = policy.model.predict(policy.normalise(obs), deterministic=policy.deterministic)
        return action

    return act


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def evaluate_batched(policy: BatchPolicy, cells: Sequence[Cell], context_obs: bool = False) -> list[dict[str, Any]]:
    """One episode per cell of a policy of the observation (with the vehicle's context
    appended if ``context_obs``), all cells of an actuator setting in one native vector
    env (a vehicle and a seed per sub-env); the metrics of
    ``agents.evaluate.run_episode``, in the order of ``cells``."""
    results: dict[int, dict[str, Any]] = {}
    for setting in dict.fromkeys(c.actuators for c in cells):
        rows = [k for k, c in enumerate(cells) if c.actuators == setting]
        group = [cells[k] for k in rows]
        kwargs = study_env_kwargs([c.params for c in group], GRID_ACTUATORS[setting], context_obs)
        venv = gym.make_vec(ENV_ID, num_envs=len(group), vectorization_mode="vector_entry_point",
                            numeric_info=True, **kwargs)
        try:
            episodes = _run_batch(venv, policy, [c.seed for c in group])
        finally:
            venv.close()
        results.update(zip(rows, episodes))
    return [results[k] for k in range(len(cells))]


def _run_batch(venv, policy: BatchPolicy, seeds: Sequence[int]) -> list[dict[str, Any]]:
    task = venv.unwrapped.task
    n = venv.num_envs
    low, high = venv.single_action_space.low, venv.single_action_space.high
    obs, _ = venv.reset(seed=list(seeds))
    running = np.ones(n, dtype=bool)
    columns = {k: [] for k in ("lateral", "heading", "speed", "steer_change", "reward", "running")}
    previous_steer = np.zeros(n)
    reasons = [""] * n
    while running.any():
        action = np.clip(np.asarray(policy(obs), dtype=np.float32).reshape(n, -1), low, high)
        obs, reward, terminated, truncated, info = venv.step(action)
        steer = action[:, 0].astype(np.float64)
        columns["lateral"].append(info["lateral_error"])
        columns["heading"].append(info["heading_error"])
        columns["speed"].append(info["vx"] - TARGET_SPEED)
        columns["steer_change"].append(steer - previous_steer)
        columns["reward"].append(reward)
        columns["running"].append(running.copy())
        previous_steer = steer
        for i in np.flatnonzero(running & (terminated | truncated)):
            reasons[i] = TERMINATION_REASONS[int(info["termination_code"][i])] if terminated[i] else TIME_LIMIT
        running &= ~(terminated | truncated)
    arrays = {k: np.array(v) for k, v in columns.items()}  # (steps, n)
    episodes = []
    for i in range(n):
        mask = arrays["running"][:, i]
        lateral = arrays["lateral"][mask, i]
        steer_change = arrays["steer_change"][mask, i]
        episodes.append({
            "seed": int(seeds[i]), "completed": reasons[i] in COMPLETED_REASONS,
            "termination_reason": reasons[i], "steps": int(mask.sum()),
            "return": float(arrays["reward"][mask, i].sum()),
            "rms_lateral_error": _rms(lateral), "max_lateral_error": float(np.max(np.abs(lateral))),
            "rms_heading_error": _rms(arrays["heading"][mask, i]),
            "rms_speed_error": _rms(arrays["speed"][mask, i]),
            "rms_steer_change": _rms(steer_change),
            "rms_steer_rate": _rms(steer_change) * task.max_steer / task.dt,
        })
    return episodes


def true_lqr(env) -> BaselineDriver:
    """The LQR driver of the env's own vehicle (its true parameters)."""
    return BaselineDriver.from_env(env, lateral="lqr")


def nominal_lqr(env) -> BaselineDriver:
    """The LQR driver tuned for NOMINAL_VEHICLE, whatever vehicle the env has."""
    base = env.unwrapped
    task = base.task
    return BaselineDriver(LQRLaneKeeper(NOMINAL_VEHICLE, task.dt, task.max_steer, road=lambda: base.road),
                          SpeedController(NOMINAL_VEHICLE, task.dt, task.max_torque, task.target_speed))


def evaluate_driver(make_driver: Callable[[Any], Any], cells: Sequence[Cell]) -> list[dict[str, Any]]:
    """One episode per cell of a driver built for each cell's env (``make_driver(env)``),
    in single envs (``agents.evaluate.run_episode``), in the order of ``cells``."""
    episodes = []
    env, env_key = None, None
    try:
        for cell in cells:
            key = (cell.preset, cell.mu, cell.actuators)
            if key != env_key:
                if env is not None:
                    env.close()
                env, env_key = gym.make(ENV_ID, **cell.env_kwargs), key
                driver = make_driver(env)
            episodes.append(run_episode(env, driver, cell.seed))
    finally:
        if env is not None:
            env.close()
    return episodes


# --- summaries --------------------------------------------------------------------------

def groups(cells: Sequence[Cell]) -> dict[str, list[int]]:
    """Group label -> indices of its cells: ``all``, then one group per preset, mu and
    actuator setting (labels ``preset=...``, ``mu=...``, ``actuators=...``)."""
    table = {"all": list(range(len(cells)))}
    for label, attr in GROUP_FIELDS:
        for value in dict.fromkeys(getattr(c, attr) for c in cells):
            table[f"{label}={value:g}" if isinstance(value, float) else f"{label}={value}"] = [
                k for k, c in enumerate(cells) if getattr(c, attr) == value]
    return table


def group_summaries(cells: Sequence[Cell], episodes: Mapping[str, Sequence[Mapping]]
                    ) -> dict[str, dict[str, dict[str, float]]]:
    """Group label -> agent -> ``agents.evaluate.summarise`` of its episodes there."""
    return {label: {agent: summarise([runs[k] for k in index]) for agent, runs in episodes.items()}
            for label, index in groups(cells).items()}


def beats(summary: Mapping[str, float], other: Mapping[str, float]) -> bool:
    """A higher completion rate, or the same and a lower RMS lateral error."""
    if summary["completion_rate"] != other["completion_rate"]:
        return summary["completion_rate"] > other["completion_rate"]
    return summary["rms_lateral_error"] < other["rms_lateral_error"]


def agent_goal(cells: Sequence[Cell], episodes: Mapping[str, Sequence[Mapping]],
               summaries: Mapping[str, Mapping[str, Mapping[str, float]]], agent: str) -> dict[str, Any]:
    """The issue's goal for one agent trained on the distribution (module docstring)."""
    lqr_done = [k for k in range(len(cells)) if episodes["lqr_true"][k]["completed"]]
    both = [k for k in lqr_done if episodes[agent][k]["completed"]]
    share = len(both) / len(lqr_done) if lqr_done else float("nan")
    low, lagged = summaries[f"mu={LOW_GRIP_MU:g}"], summaries[f"actuators={LAGGED}"]
    result = {
        "lqr_true_completed": len(lqr_done), "completed_of_those": len(both),
        "share": share, "share_met": bool(share >= GOAL_SHARE),
        "beats_nominal_low_grip": beats(low[agent], low["ppo_nominal"]),
        "beats_nominal_lagged": beats(lagged[agent], lagged["ppo_nominal"]),
    }
    result["met"] = result["share_met"] and result["beats_nominal_low_grip"] and result["beats_nominal_lagged"]
    return result


def goal(cells: Sequence[Cell], episodes: Mapping[str, Sequence[Mapping]],
         summaries: Mapping[str, Mapping[str, Mapping[str, float]]]) -> dict[str, Any]:
    """The goal per distribution agent (:func:`agent_goal`, those of
    DISTRIBUTION_AGENTS that were evaluated), and ``met``: whether one meets it."""
    result: dict[str, Any] = {agent: agent_goal(cells, episodes, summaries, agent)
                              for agent in DISTRIBUTION_AGENTS if agent in episodes}
    result["met"] = any(r["met"] for r in result.values())
    return result


def format_table(summaries: Mapping[str, Mapping[str, Mapping[str, float]]], agents: Sequence[str] = AGENTS
                 ) -> str:
    """The Markdown table: a row per group, ``completion / RMS lateral error [m]`` per agent."""
    header = ["group", "cells"] + list(agents)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for label, by_agent in summaries.items():
        cells = int(next(iter(by_agent.values()))["episodes"])
        entries = [f"{by_agent[a]['completion_rate']:.0%} / {by_agent[a]['rms_lateral_error']:.3f}" for a in agents]
        lines.append("| " + " | ".join([label, str(cells)] + entries) + " |")
    return "\n".join(lines)


def format_goal(result: Mapping[str, Any], summaries: Mapping[str, Mapping[str, Mapping[str, float]]]) -> str:
    """The goal's lines under the table."""
    low, lagged = summaries[f"mu={LOW_GRIP_MU:g}"], summaries[f"actuators={LAGGED}"]

    def versus(group, agent) -> str:
        d, n = group[agent], group["ppo_nominal"]
        return (f"{d['completion_rate']:.0%} / {d['rms_lateral_error']:.3f} m against "
                f"{n['completion_rate']:.0%} / {n['rms_lateral_error']:.3f} m")

    yes = {True: "yes", False: "NO"}
    lines = []
    for agent in DISTRIBUTION_AGENTS:
        if agent not in result:
            continue
        r = result[agent]
        lines += [
            f"goal: {agent} completes {r['completed_of_those']} of the {r['lqr_true_completed']} cells "
            f"lqr_true completes ({r['share']:.1%}; needs {GOAL_SHARE:.0%}): {yes[r['share_met']]}",
            f"goal: {agent} beats ppo_nominal at mu {LOW_GRIP_MU:g}: {versus(low, agent)}: "
            f"{yes[r['beats_nominal_low_grip']]}",
            f"goal: {agent} beats ppo_nominal with {LAGGED} actuators: {versus(lagged, agent)}: "
            f"{yes[r['beats_nominal_lagged']]}",
        ]
    return "\n".join(lines + [f"goal met: {yes[result['met']]}"])


def timing_line(report: Mapping[str, Any]) -> str:
    """The closing line of a run, from its JSON contents (docs/robustness.md quotes it)."""
    training = report["training"]
    # In training order (the JSON's keys are sorted).
    seconds = [training["timings"][name]["train_seconds"] for name in training_setups() if name in training["timings"]]
    return (f"wall time {report['wall_seconds']:.0f} s: training "
            f"{' + '.join(f'{s:.0f} s' for s in seconds)} ({training['timesteps']:,} steps each), "
            f"evaluation {report['eval_seconds']:.0f} s")


def plot_summaries(summaries: Mapping[str, Mapping[str, Mapping[str, float]]], path: Path,
                   agents: Sequence[str] = AGENTS) -> Path:
    """Bars of completion rate (top) and RMS lateral error (bottom) per agent, for the
    groups of each kind (columns: preset, mu, actuators)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = [label for label, _ in GROUP_FIELDS]
    fig, axes = plt.subplots(2, len(kinds), figsize=(15, 7.5), squeeze=False,
                             gridspec_kw={"width_ratios": [max(1, sum(g.startswith(k + "=") for g in summaries))
                                                           for k in kinds]})
    width = 0.8 / len(agents)
    for column, kind in enumerate(kinds):
        labels = [g for g in summaries if g.startswith(kind + "=")]
        x = np.arange(len(labels))
        for j, agent in enumerate(agents):
            offset = (j - (len(agents) - 1) / 2) * width
            axes[0, column].bar(x + offset, [summaries[g][agent]["completion_rate"] for g in labels], width,
                                label=agent)
            axes[1, column].bar(x + offset, [summaries[g][agent]["rms_lateral_error"] for g in labels], width)
        for row in (0, 1):
            axes[row, column].set_xticks(x, [g.split("=", 1)[1] for g in labels],
                                         rotation=20 if kind == "preset" else 0)
            axes[row, column].set_xlabel(kind)
        axes[0, column].set_ylim(0.0, 1.05)
        axes[1, column].set_yscale("log")
    axes[0, 0].set_ylabel("completion rate")
    axes[1, 0].set_ylabel("RMS lateral error [m]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(agents), bbox_to_anchor=(0.5, 0.955))
    fig.suptitle(f"{ENV_ID} at {TARGET_SPEED:g} m/s, held-out roads: completion and RMS lateral error per group")
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.92))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --- the command ------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__,
                                     formatter_class=HelpFormatter)
    parser.add_argument("--timesteps", type=positive_int, default=DEFAULT_TIMESTEPS,
                        help="PPO environment steps per agent (each gets the same)")
    parser.add_argument("--roads", type=positive_int, default=DEFAULT_ROADS, help="held-out roads per grid cell")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the training envs and PPO")
    parser.add_argument("--out", type=output_dir, default=DEFAULT_OUT,
                        help="folder of the trained agents (out/nominal, out/distribution, out/context)")
    parser.add_argument("--force", action="store_true", help="replace agents already trained in --out")
    parser.add_argument("--json", type=output_file, default=None, help="results file (default: OUT/robustness.json)")
    parser.add_argument("--plot", type=output_file, default=None, help="figure (default: OUT/robustness.png)")
    parser.add_argument("--threads", type=positive_int, default=1, help="torch threads")
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.force:
        held = [str(args.out / run / f) for run in training_setups() for f in training.RUN_FILES
                if (args.out / run / f).exists()]
        if held:
            parser.error(f"{args.out} already holds trained agents ({', '.join(held[:2])}, ...); "
                         "pass --force to replace them, or another --out")
    args.json = args.json or args.out / "robustness.json"
    args.plot = args.plot or args.out / "robustness.png"
    return args


def run_study(args: argparse.Namespace) -> dict[str, Any]:
    start = time.perf_counter()
    timings = train_agents(args.out, args.timesteps, args.seed, args.threads)
    eval_start = time.perf_counter()
    cells = held_out_grid(args.roads)
    overlap = set(road_seeds(args.roads)) & training_reset_seeds(args.seed)
    if overlap:
        raise ValueError(f"held-out road seeds {sorted(overlap)} are training reset seeds; use another --seed")
    episodes = {}
    for agent, run in PPO_RUNS.items():
        context_obs = training_setups()[run][2]
        policy = PPOPolicy.load(args.out / run, ENV_ID, env_kwargs={"context_obs": context_obs})
        episodes[agent] = evaluate_batched(ppo_batch_policy(policy), cells, context_obs=context_obs)
    episodes["lqr_nominal"] = evaluate_driver(nominal_lqr, cells)
    episodes["lqr_true"] = evaluate_driver(true_lqr, cells)
    eval_seconds = time.perf_counter() - eval_start
    summaries = group_summaries(cells, episodes)
    result = goal(cells, episodes, summaries)
    wall = time.perf_counter() - start
    print(f"\n{ENV_ID}, {TARGET_SPEED:g} m/s, {len(cells)} held-out cells ({len(GRID_PRESETS)} presets x "
          f"mu {'/'.join(f'{m:g}' for m in GRID_MU)} x actuators {'/'.join(GRID_ACTUATORS)} x {args.roads} "
          f"roads, seeds {cells[0].seed}-{cells[-1].seed}); completion / RMS lateral error [m]:\n")
    table = format_table(summaries)
    print(table)
    print("\n" + format_goal(result, summaries))
    report = {
        "env_id": ENV_ID, "target_speed": TARGET_SPEED, "substeps": SUBSTEPS,
        "road_max_lateral_acceleration": road_max_lateral_acceleration(),
        "grid": {"presets": list(GRID_PRESETS), "mu": list(GRID_MU),
                 "actuators": {k: asdict(v) for k, v in GRID_ACTUATORS.items()},
                 "road_seeds": list(road_seeds(args.roads))},
        "training": {"timesteps": args.timesteps, "seed": args.seed, "n_envs": N_TRAINING_ENVS,
                     "nominal_vehicle": asdict(NOMINAL_VEHICLE), "distribution": repr(TRAINING_DISTRIBUTION),
                     "distribution_actuators": [asdict(a) for a in TRAINING_ACTUATORS],
                     "context_runs": [run for run, setup in training_setups().items() if setup[2]],
                     "reset_seeds": sorted(training_reset_seeds(args.seed)), "timings": timings},
        "eval_seconds": eval_seconds, "wall_seconds": wall,
        "table": table, "goal": result, "groups": summaries,
        "cells": [{**asdict(c), **{agent: episodes[agent][k] for agent in AGENTS}} for k, c in enumerate(cells)],
    }
    print(timing_line(report))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    plot_summaries(summaries, args.plot)
    print(f"wrote {args.json}, {args.plot}")
    return report


def main(argv=None) -> int:
    require_extras(PROG, COMMAND_EXTRAS)
    # Keep numpy/BLAS from oversubscribing the two cores PPO and the envs share.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    run_study(parse_args(argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
