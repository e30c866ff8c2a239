"""Evaluate lane-keeping agents on seeded roads: one episode per seed, the same
roads for every agent, the metrics as a table and as JSON.

A *policy* is any callable ``policy(obs, info) -> action`` (an env action, shape
(2,), in [-1, 1]); if it has ``reset()`` that is called after every
``env.reset``. The classical baselines are named: ``"lqr"`` and
``"pure_pursuit"`` (:class:`agents.controllers.BaselineDriver` with that lateral
controller and the PI speed controller), built for each evaluation env.

Road and start state of an episode come from ``env.reset(seed=seed)`` alone, so an
agent evaluated on seeds 10000-10019 meets exactly the roads and starts another
agent met there, and a deterministic policy gives identical numbers run after run.

Metrics (per episode; over the states after each step, so ``steps`` samples):

* ``completed``: the episode ran to the time limit (truncated) or reached the road
  end, i.e. it was not ended by ``off_lane`` or ``spin_out``;
* ``rms_lateral_error``, ``max_lateral_error`` [m]: of the CG's distance from the
  centreline (max of the absolute value);
* ``rms_heading_error`` [rad]: yaw minus road heading;
* ``rms_speed_error`` [m/s]: vx minus the target speed;
* ``rms_steer_change`` [-]: RMS of the change in the (saturated) normalized steer
  command from one step to the next, the first step measured from the zero
  command the env starts with (what the reward's steer-rate term penalises);
* ``rms_steer_rate`` [rad/s]: the same for the applied steer angle, divided by dt;
* ``return``: the sum of rewards; ``steps``; ``termination_reason`` ("time_limit"
  when truncated).

The summary pools the RMS metrics over all steps of all episodes, takes the max of
the max, the fraction of completed episodes and the mean return.

Command line, for an agent saved by ``train.py`` in DIR (``model.zip``, and
``vecnormalize.pkl`` when it normalises observations)::

    python -m agents.evaluate DIR [--tire linear|nonlinear] [--episodes N] [--video]

evaluates it and the baselines on the held-out roads, prints the table, writes
``DIR/eval_<tire>.json``, a frame strip ``DIR/frames_<tire>.png`` and a lap plot
``DIR/lap_<tire>.png``; with ``--video`` also ``DIR/episode_<tire>.mp4`` (or
``.gif``) when imageio, or failing that Pillow, is installed. Without a model in
DIR it evaluates the baselines only.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import gymnasium as gym
import numpy as np

import bicycle_env  # noqa: F401  (registers the env ids)
from bicycle_env import TERMINATION_REASONS
from bicycle_env.common.cli import HelpFormatter, existing_dir, nonnegative_int, positive_int, require_extras

PROG = "python -m agents.evaluate"
#: What the command needs beyond the core install (module -> the extra that brings it):
#: the baselines (scipy), the saved agent (SB3, torch), the lap plot and frame strip.
COMMAND_EXTRAS = {"scipy": "train", "stable_baselines3": "train", "torch": "train", "matplotlib": "train",
                  "pygame": "train"}
if __name__ == "__main__":  # before the imports below, which need scipy
    require_extras(PROG, COMMAND_EXTRAS)

from .controllers import LATERAL_CONTROLLERS, BaselineDriver  # noqa: E402
from .plotting import plot_lap, save_frame_strip  # noqa: E402
from .training import MODEL_FILE, TIRE_ENV_IDS, VECNORMALIZE_FILE, run_task  # noqa: E402

#: Held-out evaluation roads: seeds no training run should use for its resets.
HELD_OUT_SEED_START = 10_000
N_HELD_OUT = 20
HELD_OUT_SEEDS = tuple(range(HELD_OUT_SEED_START, HELD_OUT_SEED_START + N_HELD_OUT))
DEFAULT_TIRE = "linear"
#: Named baseline agents (see :func:`make_baseline`).
BASELINES = tuple(LATERAL_CONTROLLERS)
#: Reason recorded for an episode ended by the time limit.
TIME_LIMIT = "time_limit"
#: Termination reasons that count as a completed lap.
COMPLETED_REASONS = (TIME_LIMIT, "road_end")

PPO_NAME = "ppo"
#: Frames in the frame strip, and columns it is tiled in.
STRIP_FRAMES = 6
STRIP_COLUMNS = 3
#: The video keeps every n-th step and plays in real time at 1 / (n dt) frames/s
#: (10 fps at the default dt): half the frames to encode, motion still smooth.
VIDEO_STEP_STRIDE = 2

#: Table columns: (summary key, header, format).
TABLE_COLUMNS = (
    ("completion_rate", "completion", "{:.0%}"),
    ("rms_lateral_error", "RMS lat [m]", "{:.4f}"),
    ("max_lateral_error", "max lat [m]", "{:.3f}"),
    ("rms_heading_error", "RMS head [rad]", "{:.4f}"),
    ("rms_speed_error", "RMS speed [m/s]", "{:.3f}"),
    ("rms_steer_change", "RMS d(steer cmd)", "{:.4f}"),
    ("rms_steer_rate", "RMS steer rate [rad/s]", "{:.4f}"),
    ("mean_return", "mean return", "{:.1f}"),
)

Policy = Callable[[np.ndarray, Mapping[str, Any]], np.ndarray]


# --- environments and policies ------------------------------------------------------

def resolve_env_id(env_id: str | None, tire: str | None) -> str:
    """The env id to evaluate on: ``env_id`` if given, else the id of ``tire``."""
    if tire is not None and tire not in TIRE_ENV_IDS:
        raise ValueError(f"tire must be one of {sorted(TIRE_ENV_IDS)} or None, got {tire!r}")
    if env_id is None:
        return TIRE_ENV_IDS[tire or DEFAULT_TIRE]
    if not isinstance(env_id, str) or env_id not in gym.registry:
        raise ValueError(f"unknown env id {env_id!r}; registered bicycle ids: {sorted(TIRE_ENV_IDS.values())}")
    return env_id


def make_eval_env(env_id: str | None = None, tire: str | None = None,
                  env_kwargs: Mapping[str, Any] | None = None, render_mode: str | None = None):
    """``gymnasium.make(env_id, **env_kwargs)``, the tire model overridden by ``tire``
    when given (so ``BicyclePlanar-v0`` can be evaluated on nonlinear tires)."""
    kwargs = dict(env_kwargs or {})
    if tire is not None:
        kwargs["tire"] = tire
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    return gym.make(resolve_env_id(env_id, tire), **kwargs)


def make_baseline(name: str, env) -> BaselineDriver:
    """The named baseline driver (``"lqr"`` or ``"pure_pursuit"``) for ``env``."""
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; expected one of {list(BASELINES)}")
    return BaselineDriver.from_env(env, lateral=name)


def _bind_policy(policy, make_policy, env):
    if (policy is None) == (make_policy is None):
        raise ValueError("give exactly one of policy_fn and make_policy")
    if make_policy is not None:
        if not callable(make_policy):
            raise ValueError("make_policy must be a callable env -> policy")
        policy = make_policy(env)
    elif isinstance(policy, str):
        policy = make_baseline(policy, env)
    if not callable(policy):
        raise ValueError(f"a policy must be a callable (obs, info) -> action, got {policy!r}")
    return policy


def _as_action(action, shape) -> np.ndarray:
    action = np.asarray(action, dtype=np.float32)
    if action.size != math.prod(shape):
        raise ValueError(f"the policy returned an action of shape {action.shape}, expected {shape}")
    # SB3's predict and some policies return (1, n): accept any shape of the right size.
    return action.reshape(shape)


# --- episodes -------------------------------------------------------------------------

def run_episode(env, policy: Policy, seed: int, keep_trajectory: bool = False,
                on_step: Callable[[Any, int], None] | None = None) -> dict[str, Any]:
    """One seeded episode of ``policy`` on ``env``; returns its metrics (see the module
    docstring) and, with ``keep_trajectory``, the arrays ``t, x, y, s,
    lateral_error, heading_error, vx, steer, torque_front`` under ``"trajectory"``
    (the reset state first). ``on_step(env, step)`` is called after the reset
    (step 0) and after every step (rendering)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    base = env.unwrapped
    obs, info = env.reset(seed=int(seed))
    if callable(getattr(policy, "reset", None)):
        policy.reset()
    shape = env.action_space.shape
    trajectory_keys = ("x", "y", "s", "lateral_error", "heading_error", "vx", "steer", "torque_front")
    trajectory = {k: [info[k]] for k in trajectory_keys} if keep_trajectory else None
    if on_step is not None:
        on_step(env, 0)
    lateral, heading, speed_error, steer_change = [], [], [], []
    previous_steer_cmd = 0.0
    total_reward = 0.0
    steps = 0
    reason = ""
    while True:
        action = _as_action(policy(obs, info), shape)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        total_reward += float(reward)
        # The env saturates commands at the box; measure what it applied.
        steer_cmd = min(max(float(action[0]), -1.0), 1.0)
        steer_change.append(steer_cmd - previous_steer_cmd)
        previous_steer_cmd = steer_cmd
        lateral.append(info["lateral_error"])
        heading.append(info["heading_error"])
        speed_error.append(info["vx"] - info["target_speed"])
        if keep_trajectory:
            for k in trajectory_keys:
                trajectory[k].append(info[k])
        if on_step is not None:
            on_step(env, steps)
        if terminated or truncated:
            reason = TERMINATION_REASONS[int(info["termination_code"])] if terminated else TIME_LIMIT
            break
    lateral = np.asarray(lateral)
    steer_change = np.asarray(steer_change)
    result = {
        "seed": int(seed),
        "completed": reason in COMPLETED_REASONS,
        "termination_reason": reason,
        "steps": steps,
        "return": total_reward,
        "rms_lateral_error": _rms(lateral),
        "max_lateral_error": float(np.max(np.abs(lateral))),
        "rms_heading_error": _rms(heading),
        "rms_speed_error": _rms(speed_error),
        "rms_steer_change": _rms(steer_change),
        "rms_steer_rate": _rms(steer_change) * base.max_steer / base.dt,
    }
    if keep_trajectory:
        arrays = {k: np.asarray(v) for k, v in trajectory.items()}
        arrays["t"] = np.arange(steps + 1) * base.dt
        result["trajectory"] = arrays
        result["road"] = base.road
    return result


def _rms(values) -> float:
    values = np.asarray(values, dtype=np.float64)
    return float(np.sqrt(np.mean(values * values)))


def summarise(episodes: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Aggregate per-episode metrics: RMS pooled over all steps (each episode's mean
    square weighted by its steps), max of the max, completion rate, mean return."""
    if not episodes:
        raise ValueError("no episodes to summarise")
    steps = np.array([e["steps"] for e in episodes], dtype=np.float64)

    def pooled(key: str) -> float:
        squares = np.array([e[key] ** 2 for e in episodes])
        return float(np.sqrt(np.sum(squares * steps) / np.sum(steps)))

    return {
        "episodes": len(episodes),
        "completion_rate": float(np.mean([e["completed"] for e in episodes])),
        "mean_steps": float(np.mean(steps)),
        "mean_return": float(np.mean([e["return"] for e in episodes])),
        "rms_lateral_error": pooled("rms_lateral_error"),
        "max_lateral_error": float(max(e["max_lateral_error"] for e in episodes)),
        "rms_heading_error": pooled("rms_heading_error"),
        "rms_speed_error": pooled("rms_speed_error"),
        "rms_steer_change": pooled("rms_steer_change"),
        "rms_steer_rate": pooled("rms_steer_rate"),
    }


def _check_seeds(seeds) -> list[int]:
    seeds = list(seeds)
    if not seeds or any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) for s in seeds):
        raise ValueError(f"seeds must be a non-empty sequence of integers, got {seeds!r}")
    return [int(s) for s in seeds]


def evaluate(policy_fn: Policy | str | None = None, env_id: str | None = None,
             seeds: Iterable[int] = HELD_OUT_SEEDS, tire: str | None = None, *,
             make_policy: Callable[[Any], Policy] | None = None, name: str | None = None,
             env_kwargs: Mapping[str, Any] | None = None,
             keep_trajectories: bool = False) -> dict[str, Any]:
    """Run one episode per seed and return the metrics.

    Args:
        policy_fn: ``policy(obs, info) -> action``, or a baseline name (``"lqr"``,
            ``"pure_pursuit"``).
        env_id: the env id; None picks the id of ``tire`` (linear by default).
        seeds: one episode per seed, reset with ``env.reset(seed=seed)``.
        tire: ``"linear"`` or ``"nonlinear"``: overrides the env's tire model.
        make_policy: instead of ``policy_fn``, a callable ``env -> policy`` (for
            controllers that need the env, e.g. ``BaselineDriver.from_env``).
        name: the agent's name in the result (default: the baseline name or "agent").
        env_kwargs: extra ``gymnasium.make`` keyword arguments.
        keep_trajectories: keep each episode's arrays and road (not JSON-serialisable;
            :func:`write_json` drops them).

    Returns:
        ``{"name", "env_id", "tire", "seeds", "episodes": [...], "summary": {...}}``.
    """
    seeds = _check_seeds(seeds)
    env = make_eval_env(env_id, tire, env_kwargs)
    try:
        policy = _bind_policy(policy_fn, make_policy, env)
        episodes = [run_episode(env, policy, seed, keep_trajectories) for seed in seeds]
        tire_used = env.unwrapped.tire
        spec_id = env.spec.id if env.spec is not None else str(env_id)
    finally:
        env.close()
    if name is None:
        name = policy_fn if isinstance(policy_fn, str) else "agent"
    return {"name": name, "env_id": spec_id, "tire": tire_used, "seeds": seeds,
            "episodes": episodes, "summary": summarise(episodes)}


def compare(agents: Mapping[str, Policy | str], env_id: str | None = None,
            seeds: Iterable[int] = HELD_OUT_SEEDS, tire: str | None = None, *,
            env_kwargs: Mapping[str, Any] | None = None,
            keep_trajectories: bool = False) -> dict[str, dict[str, Any]]:
    """:func:`evaluate` each agent (name -> policy or baseline name) on the same
    roads; returns name -> result, in the given order."""
    if not isinstance(agents, Mapping) or not agents:
        raise ValueError("agents must be a non-empty mapping name -> policy or baseline name")
    seeds = _check_seeds(seeds)
    return {name: evaluate(policy, env_id, seeds, tire, name=name, env_kwargs=env_kwargs,
                           keep_trajectories=keep_trajectories)
            for name, policy in agents.items()}


# --- reporting ------------------------------------------------------------------------

def format_table(results: Mapping[str, Mapping[str, Any]], markdown: bool = False) -> str:
    """One row per agent (name -> result of :func:`evaluate`), the summary metrics
    as columns; ``markdown`` for a Markdown table (as the docs pages quote them)."""
    if not results:
        raise ValueError("no results to tabulate")
    header = ["agent"] + [title for _, title, _ in TABLE_COLUMNS]
    rows = [[name] + [fmt.format(result["summary"][key]) for key, _, fmt in TABLE_COLUMNS]
            for name, result in results.items()]
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        return "\n".join(lines)
    widths = [max(len(r[j]) for r in [header] + rows) for j in range(len(header))]
    fmt_row = lambda row: "  ".join(c.ljust(w) if j == 0 else c.rjust(w)  # noqa: E731
                                    for j, (c, w) in enumerate(zip(row, widths)))
    return "\n".join([fmt_row(header), fmt_row(["-" * w for w in widths])] + [fmt_row(r) for r in rows])


def print_table(results: Mapping[str, Mapping[str, Any]], file=None) -> None:
    """Print :func:`format_table` with the env id, tire and seeds."""
    first = next(iter(results.values()))
    seeds = first["seeds"]
    print(f"{first['env_id']} (tire {first['tire']}), {len(seeds)} roads, seeds "
          f"{seeds[0]}..{seeds[-1]}", file=file)
    print(format_table(results), file=file)


def to_json_dict(results: Mapping[str, Mapping[str, Any]], **meta) -> dict[str, Any]:
    """The JSON document of a comparison: ``meta`` entries, then ``agents`` name ->
    {summary, episodes} (trajectories and roads dropped)."""
    agents = {}
    for name, result in results.items():
        episodes = [{k: v for k, v in e.items() if k not in ("trajectory", "road")}
                    for e in result["episodes"]]
        agents[name] = {"env_id": result["env_id"], "tire": result["tire"], "seeds": result["seeds"],
                        "summary": result["summary"], "episodes": episodes}
    return {**meta, "agents": agents}


def write_json(results: Mapping[str, Mapping[str, Any]], path, **meta) -> Path:
    """Write :func:`to_json_dict` to ``path`` (keys sorted, so equal results give
    byte-identical files)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_json_dict(results, **meta), indent=2, sort_keys=True) + "\n")
    return path


def plot_first_lap(results: Mapping[str, Mapping[str, Any]], path, agents: Sequence[str] | None = None) -> Path:
    """:func:`agents.plotting.plot_lap` of the first road of a :func:`compare` run
    made with ``keep_trajectories=True``, for ``agents`` (default: all)."""
    names = list(results) if agents is None else list(agents)
    missing = [n for n in names if n not in results]
    if missing or not names:
        raise ValueError(f"no results for {missing or 'any agent'}")
    first = [results[n]["episodes"][0] for n in names]
    if any("trajectory" not in e for e in first):
        raise ValueError("evaluate with keep_trajectories=True to plot a lap")
    result = results[names[0]]
    return plot_lap(first[0]["road"], {n: e["trajectory"] for n, e in zip(names, first)}, path,
                    title=f"{result['env_id']} (tire {result['tire']}), seed {first[0]['seed']}")


# --- saved PPO agents -------------------------------------------------------------------

class PPOPolicy:
    """A saved stable-baselines3 PPO agent as a policy ``(obs, info) -> action``.

    It acts on the env's own observations: when the agent was trained behind
    ``VecNormalize`` the saved statistics normalise them first, exactly as
    ``VecNormalize.normalize_obs`` does: clip((obs - mean) / sqrt(var + eps),
    -clip_obs, clip_obs). Actions are the deterministic (mean) actions, clipped to
    the action box. ``info`` is not used.
    """

    def __init__(self, model, vecnormalize=None, deterministic: bool = True):
        self.model = model
        self.vecnormalize = vecnormalize
        self.deterministic = bool(deterministic)
        space = model.action_space
        self._low, self._high = space.low, space.high

    @classmethod
    def load(cls, directory, env_id: str | None = None, deterministic: bool = True,
             env_kwargs: dict | None = None) -> "PPOPolicy":
        """Load ``directory/model.zip`` and, when present, ``directory/vecnormalize.pkl``
        (its statistics are attached to a one-env DummyVecEnv of ``env_id`` made with
        ``env_kwargs``, which only fixes the observation space: give those that change
        it, such as ``context_obs=True``)."""
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        directory = Path(directory)
        model_path = directory / MODEL_FILE
        if not model_path.is_file():
            raise FileNotFoundError(f"no {MODEL_FILE} in {directory}")
        model = PPO.load(model_path, device="cpu")
        vecnormalize = None
        stats_path = directory / VECNORMALIZE_FILE
        if stats_path.is_file():
            env_id = resolve_env_id(env_id, None)
            venv = DummyVecEnv([lambda: gym.make(env_id, **(env_kwargs or {}))])
            vecnormalize = VecNormalize.load(str(stats_path), venv)
            vecnormalize.training = False
            vecnormalize.norm_reward = False
        return cls(model, vecnormalize, deterministic)

    def reset(self) -> None:
        """Start an episode (the MLP policy is memoryless)."""

    def normalise(self, obs: np.ndarray) -> np.ndarray:
        """The observation the network sees."""
        obs = np.asarray(obs, dtype=np.float32)
        if self.vecnormalize is None:
            return obs
        return self.vecnormalize.normalize_obs(obs)

    def __call__(self, obs, info=None) -> np.ndarray:
        action, _ = self.model.predict(self.normalise(obs), deterministic=self.deterministic)
        return np.clip(np.asarray(action, dtype=np.float32).reshape(self._low.shape), self._low, self._high)

    act = __call__


# --- frames and video -------------------------------------------------------------------

def record_frames(policy_or_name, env_id: str | None = None, seed: int = HELD_OUT_SEED_START,
                  tire: str | None = None, every: int = 1,
                  env_kwargs: Mapping[str, Any] | None = None) -> tuple[list[np.ndarray], list[float]]:
    """Drive one seeded episode in ``rgb_array`` mode; return every ``every``-th frame
    (the reset state first, and the last) and their times [s]. Needs pygame
    (``bicycle-env[render]``)."""
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"every must be an integer >= 1, got {every!r}")
    env = make_eval_env(env_id, tire, env_kwargs, render_mode="rgb_array")
    frames: list[np.ndarray] = []
    times: list[float] = []
    dt = env.unwrapped.dt
    last: list[Any] = [None]

    def grab(e, step):
        last[0] = step
        if step % every == 0:
            frames.append(e.render())
            times.append(step * dt)

    try:
        policy = _bind_policy(policy_or_name, None, env)
        episode = run_episode(env, policy, seed, on_step=grab)
        if episode["steps"] % every != 0:
            frames.append(env.render())
            times.append(episode["steps"] * dt)
    finally:
        env.close()
    return frames, times


def write_frame_strip(policy_or_name, path, env_id: str | None = None, seed: int = HELD_OUT_SEED_START,
                      tire: str | None = None, n_frames: int = STRIP_FRAMES, title: str | None = None) -> Path:
    """Save ``n_frames`` evenly spaced frames of one episode as one tiled PNG."""
    if isinstance(n_frames, bool) or not isinstance(n_frames, int) or n_frames < 1:
        raise ValueError(f"n_frames must be an integer >= 1, got {n_frames!r}")
    frames, times = record_frames(policy_or_name, env_id, seed, tire)
    picks = np.unique(np.linspace(0, len(frames) - 1, n_frames).round().astype(int))
    return save_frame_strip([frames[k] for k in picks], path, [times[k] for k in picks],
                            columns=STRIP_COLUMNS, title=title)


def write_video(policy_or_name, path, env_id: str | None = None, seed: int = HELD_OUT_SEED_START,
                tire: str | None = None) -> Path | None:
    """Save one episode as a video: ``.mp4`` through imageio (with its ffmpeg
    plugin), else a ``.gif`` through imageio or Pillow. Returns the path written, or
    None when neither library is installed."""
    path = Path(path)
    frames, times = record_frames(policy_or_name, env_id, seed, tire, every=VIDEO_STEP_STRIDE)
    fps = 1.0 / (times[1] - times[0]) if len(times) > 1 else 1.0
    try:
        import imageio.v2 as imageio
    except ImportError:
        imageio = None
    if imageio is not None:
        try:
            imageio.mimsave(path.with_suffix(".mp4"), frames, fps=fps)
            return path.with_suffix(".mp4")
        except Exception:  # no ffmpeg plugin: fall back to a gif
            imageio.mimsave(path.with_suffix(".gif"), frames, duration=1.0 / fps)
            return path.with_suffix(".gif")
    try:
        from PIL import Image
    except ImportError:
        return None
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    gif = path.with_suffix(".gif")
    images[0].save(gif, save_all=True, append_images=images[1:],
                   duration=round(1000.0 / fps), loop=0)
    return gif


# --- command line ----------------------------------------------------------------------

def main(argv: Sequence[str] | None = None) -> int:
    require_extras(PROG, COMMAND_EXTRAS)
    parser = argparse.ArgumentParser(
        prog=PROG, formatter_class=HelpFormatter,
        description="Evaluate a saved PPO agent (DIR/model.zip, DIR/vecnormalize.pkl) and the "
                    "classical baselines on the same held-out seeded roads.")
    parser.add_argument("directory", type=existing_dir, help="the training output folder")
    parser.add_argument("--tire", choices=sorted(TIRE_ENV_IDS), default=DEFAULT_TIRE,
                        help="tire model to evaluate on")
    parser.add_argument("--episodes", type=positive_int, default=N_HELD_OUT,
                        help=f"held-out roads, seeds {HELD_OUT_SEED_START}..")
    parser.add_argument("--seed-start", type=nonnegative_int, default=HELD_OUT_SEED_START,
                        help="first road seed")
    parser.add_argument("--video", action="store_true", help="also save a video of the first road")
    parser.add_argument("--no-frames", action="store_true", help="skip the frame strip and lap plot")
    args = parser.parse_args(argv)

    import torch
    # One evaluation env steps one small MLP: more threads only contend for the cores.
    torch.set_num_threads(1)

    env_id = TIRE_ENV_IDS[args.tire]
    if run_task(args.directory) == "roads":
        # Its observation needs a road's speed profile, which the seeded random roads here lack.
        parser.error(f"{args.directory} is a --task roads run: python -m agents.real_roads --ppo "
                     f"{args.directory} --roads task evaluates it on the roads task's roads")
    seeds = list(range(args.seed_start, args.seed_start + args.episodes))
    agents: dict[str, Policy | str] = {}
    if (args.directory / MODEL_FILE).is_file():
        agents[PPO_NAME] = PPOPolicy.load(args.directory, env_id)
    else:
        print(f"no {MODEL_FILE} in {args.directory}: evaluating the baselines only", file=sys.stderr)
    agents.update({name: name for name in BASELINES})
    results = compare(agents, env_id, seeds, keep_trajectories=not args.no_frames)
    print_table(results)
    out = write_json(results, args.directory / f"eval_{args.tire}.json", env_id=env_id,
                     tire=args.tire, seeds=seeds)
    print(f"wrote {out}")

    shown = next(iter(agents))
    if not args.no_frames:
        print("wrote", plot_first_lap(results, args.directory / f"lap_{args.tire}.png"))
        print("wrote", write_frame_strip(agents[shown], args.directory / f"frames_{args.tire}.png",
                                         env_id, seeds[0], title=f"{shown} on {env_id}, seed {seeds[0]}"))
    if args.video:
        video = write_video(agents[shown], args.directory / f"episode_{args.tire}", env_id, seeds[0])
        print(f"wrote {video}" if video else "no video: install imageio (or Pillow) for --video")
    return 0


if __name__ == "__main__":
    sys.exit(main())
