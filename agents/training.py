"""The machinery of a PPO training run, shared by the ``python train.py`` command
and the studies that train agents (``python -m agents.robustness``): the run's
settings and its command-line form, the training envs, the run folder's files,
checkpoints, Ctrl-C and ``--resume``, and :func:`train` itself.

stable-baselines3, torch and tqdm are optional extras (``bicycle-env[train]``): they
are imported inside the functions that use them, so ``import agents.training`` needs
none of them and a command can name the missing extra first.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import platform
import shutil
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import bicycle_env  # registers the env ids
from bicycle_env.common.cli import HelpFormatter, existing_dir, nonnegative_int, output_dir, positive_int

from .imitation import (TEACHER_DATA_FILE, TEACHERS, ImitationSettings, TeacherData, TeacherRegularizer,
                        behaviour_clone, collect_teacher_data, collection_processes)

#: The training command's name, in its usage and error lines.
PROG = "train.py"
#: Env id for each tire model (``--tire``).
TIRE_ENV_IDS = {"linear": "BicyclePlanar-v0", "nonlinear": "BicyclePlanarNonlinear-v0"}
#: ``--task``: ``lanes``, the v0 ids' generated roads at a constant 20 m/s; ``roads``,
#: the roads task (``BicycleRoads-v0``: real circuits, OpenDRIVE lanes and generated
#: roads, at the road's speed), its tire given as an argument.
TASKS = ("lanes", "roads")
ROADS_ENV_ID = "BicycleRoads-v0"


#: ``--vehicles``: ``nominal``, the env's default vehicle; ``distribution``, a vehicle
#: drawn from :data:`VEHICLE_DISTRIBUTION` at every reset (the roads task only).
VEHICLE_SETS = ("nominal", "distribution")
#: The four cars among the presets (the bus's torque cannot follow the roads task's
#: speed profile), each equally likely, on any friction from a wet road's to a dry one's.
DISTRIBUTION_PRESETS = ("report", "ford_escort", "bmw_320i", "vw_vanagon")
DISTRIBUTION_MU = (0.5, 1.05)


def vehicle_distribution():
    """The ``--vehicles distribution`` vehicles: :data:`DISTRIBUTION_PRESETS` with mu
    ~ U(:data:`DISTRIBUTION_MU`)."""
    from bicycle_env.vehicle.distributions import VehicleDistribution

    return VehicleDistribution(vehicles=DISTRIBUTION_PRESETS, mu=DISTRIBUTION_MU)


#: What ``--task roads`` trains with beyond ``BicycleRoads-v0``'s own settings: the
#: lateral error's asinh entry and half the centring paid by a 5 cm Gaussian, so that
#: the last centimetres show in the observation and pay in the reward (what they
#: bought: docs/training.md, "Finer centring"). config.json records them, and the
#: evaluation drives a run's agent with its own (:func:`run_observation_kwargs`).
ROADS_TRAINING_KWARGS = {"lateral_error_scaling": "asinh", "reward_weights": {"fine_centring": 0.5}}
#: Env arguments that change what an agent observes (not what it is scored on): an
#: agent is evaluated with those its run trained with.
OBSERVATION_KWARGS = ("lateral_error_scaling", "curvature_scaling", "preview_distances", "context_obs")


def task_env(task: str, tire: str, vehicles: str = "nominal") -> tuple[str, dict]:
    """(env id, env kwargs) of a run's ``--task``, ``--tire`` and ``--vehicles``."""
    kwargs = {} if vehicles == "nominal" else {"params": vehicle_distribution()}
    if task == "roads":
        kwargs = {**copy.deepcopy(ROADS_TRAINING_KWARGS), **kwargs}
        return ROADS_ENV_ID, (kwargs if tire == "linear" else {"tire": tire, **kwargs})
    return TIRE_ENV_IDS[tire], kwargs


def _run_config(directory: Path | None) -> dict:
    # The config.json of the run in ``directory``; {} for no folder or an unreadable one.
    if directory is None:
        return {}
    try:
        return json.loads((Path(directory) / CONFIG_FILE).read_text())
    except (OSError, ValueError):
        return {}


def run_observation_kwargs(directory: Path | None) -> dict:
    """The env arguments of :data:`OBSERVATION_KWARGS` that the run in ``directory``
    trained with, from its config.json (none for a run that recorded none, such as a
    roads run from before :data:`ROADS_TRAINING_KWARGS`, or no folder)."""
    return {k: v for k, v in _run_config(directory).get("env_kwargs", {}).items() if k in OBSERVATION_KWARGS}


def run_task(directory: Path | None) -> str:
    """The ``--task`` a train.py run trained on, from its config.json (``lanes`` for a
    run from before tasks existed, or a folder without a readable config)."""
    return _run_config(directory).get("args", {}).get("task", LEGACY_SETTINGS["task"])


def recorded_env_kwargs(kwargs: dict, vehicles: str) -> dict:
    """``kwargs`` of :func:`task_env` as config.json keeps them: the distribution by its
    ``--vehicles`` name and its parts."""
    recorded = {k: v for k, v in kwargs.items() if k != "params"}
    if vehicles != "nominal":
        recorded["params"] = {"vehicles": vehicles, "presets": list(DISTRIBUTION_PRESETS),
                              "mu": list(DISTRIBUTION_MU)}
    return recorded
#: Training steps of a run without ``--timesteps``, per task.
DEFAULT_TIMESTEPS = {"lanes": 1_000_000, "roads": 12_000_000}
#: Steps between periodic evaluations without ``--eval-every``, per task.
DEFAULT_EVAL_EVERY = {"lanes": 100_000, "roads": 2_000_000}
#: Seed offset of the periodic-evaluation env: its roads never meet the held-out ones.
PERIODIC_EVAL_SEED_OFFSET = 20_000
#: Episodes of each periodic evaluation, run side by side (one env each).
PERIODIC_EVAL_EPISODES = 3
#: Training envs the vehicle-metrics callback follows (``HandlingMetricsCallback(max_envs=)``).
METRIC_ENVS = 8
#: Seed offset of the training envs per resume: a resumed run meets new roads, clear
#: of the held-out (10000-10019) and periodic-evaluation seeds.
RESUME_SEED_OFFSET = 1_000_000
#: The saved agent (stable-baselines3 PPO, optimizer state and step count included)
#: and its observation and reward statistics (VecNormalize).
MODEL_FILE = "model.zip"
VECNORMALIZE_FILE = "vecnormalize.pkl"
CONFIG_FILE = "config.json"
#: Files of a run; a folder holding any of them is not trained into without --force.
RUN_FILES = (CONFIG_FILE, MODEL_FILE, VECNORMALIZE_FILE, "eval.json", "lap.png", "real_roads.json", "real_roads.md",
             "monza_lap.png", TEACHER_DATA_FILE)
TB_DIR = "tb"
TB_RUN_NAME = "ppo"
#: Options a resumed run takes from its config.json; giving one with --resume is an error.
RUN_SETTINGS = ("task", "timesteps", "tire", "vehicles", "seed", "n_envs", "vector", "out", "eval_every",
                "eval_episodes", "checkpoint_every", "teacher", "teacher_steps")
#: What a config.json written before a setting existed means by it.
LEGACY_SETTINGS = {"task": "lanes", "vehicles": "nominal", "teacher": "none", "teacher_steps": None}
#: ``--teacher`` without the option, per task, in the nominal vehicle: the roads task's
#: PPO learns from the MPC (docs/training.md, "Learning from the MPC"); the lanes
#: task's from scratch. On a vehicle distribution PPO trains from scratch by default:
#: a policy that cannot tell the cars apart cloned the MPC's per-car actions into a
#: worse driver of each (docs/training.md, "On the nonlinear tire, in many cars").
DEFAULT_TEACHER = {"lanes": "none", "roads": "mpc"}
#: Seed offset of the teacher's collection episodes: clear of the training envs',
#: the periodic evaluation's (20000+) and the held-out roads' (10000-10019).
TEACHER_SEED_OFFSET = 30_000


@dataclass
class PPOSettings:
    """PPO hyperparameters (stable-baselines3 names). Tuning notes are in docs/training.md."""

    n_steps: int = 64              # per env; 64 envs -> 4096 transitions per update
    batch_size: int = 2048         # at most the rollout (n_envs * n_steps): train() clamps it
    n_epochs: int = 4
    learning_rate: float = 3e-4    # at the start; decays linearly to 0 by the end
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    net_arch: list[int] = field(default_factory=lambda: [64, 64])
    log_std_init: float = -1.0     # initial action std 0.37: early episodes survive longer


#: Per task, the PPOSettings fields that differ from the defaults: the roads task's one
#: policy holds the millimetres of gentle roads and the chicanes' hairpins, which a
#: wider network does better (docs/training.md, "The speed into a bend").
TASK_PPO_SETTINGS = {"lanes": {}, "roads": {"net_arch": [128, 128]}}


def task_ppo_settings(task: str) -> PPOSettings:
    """The PPO settings a run of ``--task`` trains with."""
    return PPOSettings(**copy.deepcopy(TASK_PPO_SETTINGS[task]))


class LinearDecay:
    """Learning rate ``initial * progress_remaining`` (SB3 calls it with 1 at the first
    step, 0 at ``total_timesteps``): a class, not a lambda, so a saved model reloads it."""

    def __init__(self, initial: float):
        self.initial = float(initial)

    def __call__(self, progress_remaining: float) -> float:
        return self.initial * progress_remaining


def build_parser(description: str | None = None) -> argparse.ArgumentParser:
    """The options of a run (``description``: the command's help text)."""
    parser = argparse.ArgumentParser(prog=PROG, description=description, formatter_class=HelpFormatter)
    parser.add_argument("--task", choices=TASKS, default="lanes",
                        help="lanes: the v0 ids' generated roads; roads: BicycleRoads-v0 (real circuits, "
                             "OpenDRIVE lanes, generated roads, at the road's speed)")
    parser.add_argument("--timesteps", type=positive_int, default=None,
                        help=f"environment steps to train for (default: {DEFAULT_TIMESTEPS['lanes']:,} for lanes, "
                             f"{DEFAULT_TIMESTEPS['roads']:,} for roads)")
    parser.add_argument("--tire", choices=sorted(TIRE_ENV_IDS), default="linear", help="tire model to train on")
    parser.add_argument("--vehicles", choices=VEHICLE_SETS, default="nominal",
                        help="nominal: the default vehicle; distribution (--task roads): one of "
                             f"{', '.join(DISTRIBUTION_PRESETS)} at mu ~ U{DISTRIBUTION_MU} per episode, "
                             "then scored per mu on the held-out circuits beside the LQR given the true vehicle")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the training envs and PPO")
    parser.add_argument("--n-envs", type=positive_int, default=64, help="parallel training envs")
    parser.add_argument("--vector", choices=["dummy", "subproc", "native"], default="native",
                        help="how the training envs are vectorised (native: the batched "
                             "BicyclePlanarVectorEnv through bicycle_env.envs.sb3)")
    parser.add_argument("--out", type=output_dir, default=None,
                        help="output directory (default: runs/ppo_<tire> for lanes, "
                             "runs/ppo_roads_<tire>[_distribution] for roads)")
    parser.add_argument("--force", action="store_true",
                        help="train into --out even if it holds a run (its files and tb/ are replaced)")
    parser.add_argument("--resume", type=existing_dir, default=None, metavar="DIR",
                        help="continue the run saved in DIR with its own settings")
    parser.add_argument("--eval-every", type=positive_int, default=None,
                        help=f"steps between periodic evaluations (default: {DEFAULT_EVAL_EVERY['lanes']:,} for lanes, "
                             f"{DEFAULT_EVAL_EVERY['roads']:,} for roads, whose episodes run up to 12,000 steps)")
    parser.add_argument("--eval-episodes", type=positive_int, default=20, help="held-out roads in the final evaluation")
    parser.add_argument("--checkpoint-every", type=positive_int, default=100_000,
                        help="steps between saves of model.zip and vecnormalize.pkl")
    parser.add_argument("--threads", type=positive_int, default=1,
                        help="torch threads (1 leaves the other core to the envs and evaluation)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--teacher", choices=TEACHERS, default=None,
                        help="mpc (--task roads): record the MPC driver on the training roads, clone it into the "
                             "policy before PPO and keep pulling PPO toward it; none: PPO from scratch "
                             "(default: mpc for roads in the nominal vehicle, none for lanes and for "
                             "--vehicles distribution)")
    parser.add_argument("--teacher-steps", type=positive_int, default=None, metavar="N",
                        help=f"the teacher's recording budget: N / {ImitationSettings.episode_steps:,} episodes of up "
                             f"to {ImitationSettings.episode_steps:,} env steps (default {ImitationSettings.steps:,})")
    return parser


def parse_args(argv=None, description: str | None = None) -> argparse.Namespace:
    """The run ``argv`` asks for; a ``--resume`` run's settings come from its config.json.
    A bad value, or a folder that holds a run without ``--force``, is a usage error."""
    parser = build_parser(description)
    args = parser.parse_args(argv)
    args.resumed_steps = args.resume_count = 0
    if args.resume is not None:
        defaults = vars(parser.parse_args([]))
        given = [k for k in RUN_SETTINGS if getattr(args, k) != defaults[k]]
        if given or args.force:
            names = ", ".join("--" + k.replace("_", "-") for k in given + (["force"] if args.force else []))
            parser.error(f"--resume takes the run's settings from {args.resume}/config.json; drop {names}")
        try:
            config = json.loads((args.resume / CONFIG_FILE).read_text())
        except (OSError, ValueError) as err:
            parser.error(f"--resume {args.resume}: no readable config.json ({err})")
        if not (args.resume / MODEL_FILE).is_file() or not (args.resume / VECNORMALIZE_FILE).is_file():
            parser.error(f"--resume {args.resume}: no saved model.zip and vecnormalize.pkl to continue from")
        if config.get("status") == "complete":
            parser.error(f"--resume {args.resume}: that run is complete")
        if "env" in config:
            parser.error(f"--resume {args.resume}: that run trained on envs of its own (config.json's env); "
                         "the command that made it resumes it")
        imitation = recorded_imitation_settings(config)
        pulled = imitation is not None and imitation.regularization_weight > 0
        if pulled and not (args.resume / TEACHER_DATA_FILE).is_file():
            parser.error(f"--resume {args.resume}: the run is pulled toward its teacher's data, and "
                         f"{TEACHER_DATA_FILE} is not there")
        for key in RUN_SETTINGS:
            setattr(args, key, config["args"].get(key, LEGACY_SETTINGS.get(key)))
        recorded = recorded_env_kwargs(task_env(args.task, args.tire, args.vehicles)[1], args.vehicles)
        if "env_kwargs" in config and config["env_kwargs"] != recorded:
            parser.error(f"--resume {args.resume}: the run trained with env kwargs {config['env_kwargs']}, "
                         f"this version would resume it with {recorded}")
        args.out = args.resume
        args.resumed_steps = int(config["num_timesteps"])
        args.resume_count = len(config.get("resumed_at", [])) + 1
        return args
    if args.vehicles != "nominal" and args.task != "roads":
        parser.error("--vehicles distribution is for --task roads (python -m agents.robustness trains the lanes "
                     "task on vehicle distributions)")
    if args.vehicles != "nominal" and args.tire == "linear":
        parser.error("--vehicles distribution draws mu, which the linear tire ignores: add --tire nonlinear")
    if args.teacher is None:
        args.teacher = DEFAULT_TEACHER[args.task] if args.vehicles == "nominal" else "none"
    if args.teacher != "none" and args.task != "roads":
        parser.error(f"--teacher {args.teacher} drives the road's speed profile, which only --task roads has")
    if args.teacher_steps is not None and args.teacher == "none":
        parser.error(f"--teacher-steps needs a teacher, and this run has none (--teacher none"
                     f"{' is the default of --vehicles distribution' if args.vehicles != 'nominal' else ''}); "
                     "add --teacher mpc or drop --teacher-steps")
    if args.teacher_steps is None and args.teacher != "none":
        args.teacher_steps = ImitationSettings.steps
    if args.timesteps is None:
        args.timesteps = DEFAULT_TIMESTEPS[args.task]
    if args.eval_every is None:
        args.eval_every = DEFAULT_EVAL_EVERY[args.task]
    if args.out is None:
        name = f"ppo_{args.tire}" if args.task == "lanes" else f"ppo_roads_{args.tire}"
        args.out = Path("runs") / (name if args.vehicles == "nominal" else f"{name}_{args.vehicles}")
    existing = [name for name in RUN_FILES if (args.out / name).exists()]
    if existing and not args.force:
        parser.error(f"{args.out} already holds a run ({', '.join(existing)}); pass --force to replace it, "
                     f"--resume {args.out} to continue it, or another --out")
    return args


def make_training_env(env_id: str, n_envs: int, seed: int, vector: str, **env_kwargs):
    """The SB3 VecEnv PPO trains on: ``n_envs`` envs of ``env_id`` seeded ``seed + i``
    (``env_kwargs`` go to each env). The native env's info dicts keep only the keys the
    vehicle-metrics callback reads: building every key's dict for every sub-env, every
    step, would cost more than stepping the envs; and it steps in the calling thread."""
    # bicycle_env.envs.sb3 and bicycle_env.studies.callbacks import stable_baselines3 at
    # their top: they are loaded on first use, like the extra itself.
    from bicycle_env.envs.sb3 import make_sb3_vec_env
    from bicycle_env.studies.callbacks import INFO_KEYS

    if vector == "native":
        env_kwargs.setdefault("info_keys", [key for key in INFO_KEYS if key in bicycle_env.INFO_KEYS])
        # One thread: the batch steps in a fraction of the policy's time, and numba's
        # threads would take the cores torch and the evaluation use.
        env_kwargs.setdefault("parallel", False)
    return make_sb3_vec_env(env_id, n_envs, seed, vector=vector, **env_kwargs)


def vehicle_metric_callbacks() -> list:
    """The online Gacc and K_us callback (logs ``vehicle/gacc``, ``vehicle/kus``),
    following the first :data:`METRIC_ENVS` training envs."""
    from bicycle_env.studies.callbacks import HandlingMetricsCallback

    return [HandlingMetricsCallback(max_envs=METRIC_ENVS)]


class RunState:
    """What a run needs to be saved at any moment: its folder, config, model and
    normaliser, the step count of the last completed PPO update, and the Ctrl-C flag."""

    def __init__(self, out: Path, config: dict, model, venv, checkpoint_every: int):
        self.out = out
        self.config = config
        self.model = model
        self.venv = venv
        self.checkpoint_every = checkpoint_every
        self.updated_steps = model.num_timesteps
        self.last_checkpoint = model.num_timesteps
        self.stop_requested = False

    def save(self, status: str) -> None:
        """Write model.zip, vecnormalize.pkl and config.json as of the last completed
        update (each through a temporary file, so a kill mid-save leaves the old one)."""
        steps_now = self.model.num_timesteps
        self.model.num_timesteps = self.updated_steps
        try:
            self.model.save(self.out / (MODEL_FILE + ".tmp"))
        finally:
            self.model.num_timesteps = steps_now
        os.replace(self.out / (MODEL_FILE + ".tmp"), self.out / MODEL_FILE)
        self.venv.save(str(self.out / (VECNORMALIZE_FILE + ".tmp")))
        os.replace(self.out / (VECNORMALIZE_FILE + ".tmp"), self.out / VECNORMALIZE_FILE)
        self.config.update(status=status, num_timesteps=self.updated_steps)
        write_config(self.out, self.config)
        self.last_checkpoint = self.updated_steps


def write_config(out: Path, config: dict) -> None:
    """Write ``out/config.json`` through a temporary file (a kill mid-write leaves the old one)."""
    (out / (CONFIG_FILE + ".tmp")).write_text(json.dumps(config, indent=2))
    os.replace(out / (CONFIG_FILE + ".tmp"), out / CONFIG_FILE)


def final_step(start_steps: int, timesteps: int, rollout_steps: int) -> int:
    """The step count PPO stops at when asked for ``timesteps`` from ``start_steps``:
    SB3 collects whole rollouts of ``rollout_steps`` (n_envs * n_steps) until the count
    reaches ``timesteps``, so it rounds up to the next whole rollout."""
    if start_steps >= timesteps:
        return start_steps
    return start_steps + math.ceil((timesteps - start_steps) / rollout_steps) * rollout_steps


class TrainingProgress:
    """The progress bar of a run (tqdm), on stdout: its total is the step the run will
    stop at (:func:`final_step`), it starts at the step a resumed run starts from, its
    rate is the run's average (steps since the start over the time since the start, no
    smoothing), and its elapsed time is the run's training time, closed with the same
    clock reading that ``train`` reports. None of it without tqdm (see :meth:`make`)."""

    def __init__(self, bar_class, start_steps: int, end_steps: int, start_time: float):
        self.start_time = start_time
        self.end_time: float | None = None
        progress = self

        class RunClockBar(bar_class):
            # format_dict is what tqdm draws the bar from (its public API for a display of
            # one's own): the elapsed time and the rate come from the run's clock.
            @property
            def format_dict(self):
                values = super().format_dict
                if not hasattr(self, "initial"):  # a bar disabled from the start: tqdm's stand-in
                    return values
                elapsed = progress.elapsed()
                values.update(elapsed=elapsed, rate=(self.n - self.initial) / elapsed if elapsed > 0 else None)
                return values

        self.bar = RunClockBar(total=end_steps, initial=start_steps, unit="step", dynamic_ncols=True,
                               file=sys.stdout, desc="training")

    def elapsed(self) -> float:
        """Seconds of the run so far (time.perf_counter from its start), or in all once
        it is over."""
        return (time.perf_counter() if self.end_time is None else self.end_time) - self.start_time

    @classmethod
    def make(cls, start_steps: int, end_steps: int, start_time: float) -> "TrainingProgress | None":
        try:
            from tqdm import tqdm
        except ImportError:
            print('no progress bar: it needs tqdm (pip install "bicycle-env[train]")', file=sys.stderr)
            return None
        return cls(tqdm, start_steps, end_steps, start_time)

    def callback(self):
        """The SB3 callback that moves the bar to the model's step count."""
        from stable_baselines3.common.callbacks import BaseCallback

        bar = self.bar

        class Advance(BaseCallback):
            def _on_step(self) -> bool:
                bar.update(self.model.num_timesteps - bar.n)
                return True

        return Advance()

    def close(self, steps: int, end_time: float) -> None:
        """Show ``steps`` done at ``end_time`` (the run's end, as ``train`` measured it)."""
        self.end_time = end_time
        self.bar.update(steps - self.bar.n)
        self.bar.close()


def run_callbacks(state: RunState):
    """The callback that checkpoints between updates and stops at a Ctrl-C."""
    from stable_baselines3.common.callbacks import BaseCallback

    class CheckpointAndStop(BaseCallback):
        def _on_rollout_start(self) -> None:
            # The previous rollout's update is done: the model is consistent here.
            state.updated_steps = self.model.num_timesteps
            if state.updated_steps - state.last_checkpoint >= state.checkpoint_every:
                state.save("running")

        def _on_step(self) -> bool:
            return not state.stop_requested

    return CheckpointAndStop()


def run_imitation_settings(args: argparse.Namespace) -> ImitationSettings | None:
    """The :class:`ImitationSettings` of a new run's ``--teacher`` and
    ``--teacher-steps`` (None for ``--teacher none``, or args without them)."""
    teacher = getattr(args, "teacher", "none")
    if teacher == "none":
        return None
    return ImitationSettings(teacher=teacher, steps=args.teacher_steps)


def learn_from_teacher(model, venv, env_id: str, env_kwargs: dict, imitation: ImitationSettings, seed: int,
                       out: Path):
    """Record the teacher on the run's own env (saved as ``out/teacher_data.npz``) and
    clone it into ``model``'s policy, printing a line for each: (the data, what
    config.json keeps of it)."""
    start = time.perf_counter()
    data = collect_teacher_data(env_id, env_kwargs, imitation, seed + TEACHER_SEED_OFFSET)
    collected = time.perf_counter()
    data.save(out / TEACHER_DATA_FILE)
    print(f"teacher: {len(data):,} steps of the {imitation.teacher.upper()} driver recorded in "
          f"{collected - start:.0f} s ({collection_processes(imitation)} processes)", flush=True)
    losses = behaviour_clone(model.policy, venv, data, imitation, seed)
    cloned = time.perf_counter()
    print(f"teacher: cloned into the policy in {cloned - collected:.0f} s ({imitation.epochs} epochs, "
          f"loss {losses[0]:.2e} -> {losses[-1]:.2e})", flush=True)
    return data, {"settings": {k: v for k, v in asdict(imitation).items() if k != "workers"},
                  "samples": len(data), "clone_losses": losses,
                  "collect_seconds": collected - start, "clone_seconds": cloned - collected}


def recorded_imitation_settings(config: dict) -> ImitationSettings | None:
    """The ImitationSettings a run's config.json recorded (None: it learned from no
    teacher). A run recorded before ``steer_emphasis`` drew its regularizer's samples
    alike, which 0 does."""
    if "imitation" not in config:
        return None
    return ImitationSettings(**{"steer_emphasis": 0.0, **config["imitation"]["settings"]})


def train(args: argparse.Namespace, settings: PPOSettings | None = None, make_env=None,
          env_config: dict | None = None) -> dict:
    """Train (or continue) the run in ``args.out``. Returns the timing and the status,
    ``"complete"`` or ``"interrupted"``.

    ``make_env(n_envs, seed, vector)`` builds the training envs and the periodic-
    evaluation env (default: :func:`make_training_env` of the ``args.tire`` id);
    ``env_config``, a JSON-able description of them, goes into config.json as ``env``
    (``agents.robustness`` trains on vehicle distributions this way)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList, EvalCallback
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(args.threads)
    vehicles = getattr(args, "vehicles", "nominal")
    env_id, task_kwargs = task_env(getattr(args, "task", "lanes"), args.tire, vehicles)
    if make_env is None:
        def make_env(n_envs: int, seed: int, vector: str):
            return make_training_env(env_id, n_envs, seed, vector, **task_kwargs)
    out: Path = args.out
    resuming = args.resume is not None
    train_seed = args.seed + RESUME_SEED_OFFSET * args.resume_count
    # A terminal's Ctrl-C reaches every process of its group: SubprocVecEnv workers
    # started while SIGINT is ignored keep ignoring it, and this process stops them.
    previous_handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        venv = make_env(args.n_envs, train_seed, args.vector)
    finally:
        signal.signal(signal.SIGINT, previous_handler)
    if resuming:
        # The network and settings are those its model.zip and config.json saved.
        config = json.loads((out / CONFIG_FILE).read_text())
        config.setdefault("resumed_at", []).append(args.resumed_steps)
        venv = VecNormalize.load(str(out / VECNORMALIZE_FILE), venv)
        schedule = LinearDecay(config["ppo"]["learning_rate"])
        model = PPO.load(out / MODEL_FILE, env=venv, device="cpu", tensorboard_log=str(out / TB_DIR),
                         custom_objects={"learning_rate": schedule, "lr_schedule": schedule})
        imitation = recorded_imitation_settings(config)
        if imitation is not None and imitation.regularization_weight > 0:
            teacher_data = TeacherData.load(out / TEACHER_DATA_FILE)
    else:
        settings = settings or task_ppo_settings(getattr(args, "task", "lanes"))
        out.mkdir(parents=True, exist_ok=True)
        if args.force:
            shutil.rmtree(out / TB_DIR, ignore_errors=True)
            for name in RUN_FILES:
                (out / name).unlink(missing_ok=True)
        config = {"env_id": env_id, "env_kwargs": recorded_env_kwargs(task_kwargs, vehicles),
                  "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()
                           if k in RUN_SETTINGS},
                  # A minibatch larger than the rollout would be the rollout, with SB3's warning.
                  "ppo": {**asdict(settings), "batch_size": min(settings.batch_size, args.n_envs * settings.n_steps)},
                  "normalize_observations": True, "normalize_rewards": True,
                  "bicycle_env_version": bicycle_env.__version__, "machine": platform.machine(),
                  "python": platform.python_version(), "torch": torch.__version__,
                  "status": "running", "num_timesteps": 0}
        if env_config is not None:
            config["env"] = env_config
        write_config(out, config)
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=settings.gamma)
        ppo_kwargs = dict(config["ppo"])
        policy_kwargs = {"net_arch": ppo_kwargs.pop("net_arch"), "log_std_init": ppo_kwargs.pop("log_std_init")}
        schedule = LinearDecay(ppo_kwargs.pop("learning_rate"))
        model = PPO("MlpPolicy", venv, policy_kwargs=policy_kwargs, seed=args.seed, device="cpu",
                    tensorboard_log=str(out / TB_DIR), verbose=0, learning_rate=schedule, **ppo_kwargs)
        imitation = run_imitation_settings(args)
        if imitation is not None:
            teacher_data, config["imitation"] = learn_from_teacher(model, venv, env_id, task_kwargs, imitation,
                                                                   args.seed, out)
            write_config(out, config)
    regularizer = None
    if imitation is not None and imitation.regularization_weight > 0:
        # Seeded as the training envs are, so a resumed run draws other minibatches.
        regularizer = TeacherRegularizer(model.policy, venv, teacher_data, imitation, seed=train_seed)
    # Periodic evaluation on seeds clear of the held-out roads (10000-10019), its
    # episodes side by side: one policy call per step for all of them.
    eval_vector = "native" if args.vector == "native" else "dummy"
    eval_venv = VecNormalize(make_env(PERIODIC_EVAL_EPISODES, args.seed + PERIODIC_EVAL_SEED_OFFSET, eval_vector),
                             norm_obs=True, norm_reward=False, training=False)
    state = RunState(out, config, model, venv, args.checkpoint_every)
    callbacks = [EvalCallback(eval_venv, n_eval_episodes=PERIODIC_EVAL_EPISODES,
                              eval_freq=max(args.eval_every // args.n_envs, 1),
                              deterministic=True, best_model_save_path=None, verbose=0)]
    callbacks += vehicle_metric_callbacks()
    callbacks.append(run_callbacks(state))
    start_steps = model.num_timesteps
    end_steps = final_step(start_steps, args.timesteps, model.n_envs * model.n_steps)
    if resuming:
        print(f"resuming from step {start_steps:,} of {args.timesteps:,}", flush=True)

    def request_stop(signum, frame):
        state.stop_requested = True
        signal.signal(signal.SIGINT, signal.default_int_handler)  # a second Ctrl-C aborts

    previous_handler = signal.signal(signal.SIGINT, request_stop)
    start = time.perf_counter()
    progress = None if args.no_progress else TrainingProgress.make(start_steps, end_steps, start)
    if progress is not None:
        callbacks.append(progress.callback())
    try:
        model.learn(total_timesteps=args.timesteps - model.num_timesteps, callback=CallbackList(callbacks),
                    tb_log_name=TB_RUN_NAME, reset_num_timesteps=not resuming)
    finally:
        signal.signal(signal.SIGINT, previous_handler)
        end = time.perf_counter()
        if progress is not None:
            progress.close(model.num_timesteps, end)
    train_seconds = end - start
    steps_run = model.num_timesteps - start_steps
    if state.stop_requested:
        status = "interrupted"
    else:
        state.updated_steps = model.num_timesteps
        status = "complete"
    state.save(status)
    if regularizer is not None:
        regularizer.remove()
    venv.close()
    eval_venv.close()
    timing = {"train_seconds": train_seconds, "steps_run": steps_run,
              "steps_per_second": steps_run / train_seconds if train_seconds > 0 else float("nan"),
              "num_timesteps": state.updated_steps, "status": status}
    if not resuming and imitation is not None:
        record = config["imitation"]
        timing.update(teacher_seconds=record["collect_seconds"] + record["clone_seconds"],
                      teacher_steps=record["samples"])
    return timing
