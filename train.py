"""Train a PPO lane-keeping agent on BicyclePlanar-v0 and judge it against the
classical baselines on held-out roads.

    python train.py                      # the default run (its time: README.md)
    python train.py --timesteps 50000    # a smoke run, well under a minute
    python train.py --tire nonlinear --out runs/ppo_nonlinear
    python train.py --resume runs/ppo_linear   # continue an interrupted run
    python train.py --task roads         # real circuits and OpenDRIVE lanes: BicycleRoads-v0
    python train.py --task roads --tire nonlinear --vehicles distribution
    tensorboard --logdir runs/ppo_linear/tb

The first run in a fresh environment also compiles the env's kernels (a notice says
so once, with the time it takes); later runs load them from numba's cache.

It writes to ``--out`` (default ``runs/ppo_<tire>``), and refuses a folder that
already holds a run unless ``--force`` (which replaces it) or ``--resume``:

* ``model.zip`` (stable-baselines3 PPO, optimizer state and step count included)
  and ``vecnormalize.pkl`` (observation and reward statistics): the policy acts on
  ``gymnasium.make("BicyclePlanar-v0")`` observations normalised with them
  (``agents.evaluate.PPOPolicy.load`` does it). Both are rewritten every
  ``--checkpoint-every`` steps, at the end, and on Ctrl-C;
* ``config.json``: every setting of the run, its ``status`` (``running``,
  ``interrupted`` or ``complete``) and ``num_timesteps``, the steps in the saved model;
* ``eval.json``: the agent and the LQR and pure-pursuit baselines on the same 20
  held-out roads (seeds 10000-10019) on the tire model it trained on, and the agent
  and the LQR on the other tire model (the agent untrained there); the table is
  also printed, as Markdown;
* ``lap.png``: road, lane edges, PPO and LQR paths and lateral error of one lap;
* ``teacher_data.npz`` (``--teacher mpc``, the default of ``--task roads`` in the
  nominal vehicle): the MPC driver's observations and actions that the policy was
  cloned from and is pulled toward while PPO trains (``agents.imitation``;
  ``--teacher none`` trains from scratch);
* ``tb/``: TensorBoard logs (reward, losses, periodic evaluation, and the vehicle
  metrics ``vehicle/gacc`` and ``vehicle/kus`` when available).

With ``--task roads`` it trains on the roads task, ``BicycleRoads-v0`` (real circuits,
OpenDRIVE lanes and generated roads at the road's speed; 12M steps by default, into
``runs/ppo_roads_<tire>``), starting from the MPC driver: it records the MPC on the
task's own roads (600 episodes of up to 1,000 steps), clones it into the policy and
keeps pulling PPO toward it (``agents.imitation``; ``--teacher none``, the default of
``--vehicles distribution``, trains from scratch). It then judges the agent beside
the MPC, the LQR and pure pursuit on the task's roads, its held-out circuits
included (``python -m agents.real_roads --roads task``): it writes
``real_roads.json`` (the table and the task's goals, met or not),
``real_roads.md`` (the same as Markdown) and ``monza_lap.png`` (one Monza lap of PPO
and the MPC) in place of ``eval.json`` and ``lap.png``. ``--vehicles distribution``
(roads, with ``--tire nonlinear``) trains on a vehicle drawn per episode (four cars
of ``bicycle_env.PRESETS``, mu ~ U(0.5, 1.05)), into
``runs/ppo_roads_<tire>_distribution``, and adds a table of PPO and the LQR (given
the true vehicle) on the held-out circuits in each car at mu 1.0 and 0.6.

Ctrl-C stops training at the next environment step, saves the model as of the last
completed PPO update (exit status 130); ``--resume DIR`` continues it with the same
optimizer, normaliser, step count, learning-rate schedule and TensorBoard curve.
Ctrl-C while a roads run records or clones its teacher (its first minutes) stops it
before anything but ``config.json`` is saved: start it again with ``--force``.

Re-evaluate a saved agent, on either tire model, with a frame strip or video::

    python -m agents.evaluate runs/ppo_linear --tire nonlinear --video
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from bicycle_env.common.cli import require_extras

PROG = "train.py"
#: What training needs beyond the core install (module -> the extra that brings it):
#: PPO (SB3, torch, TensorBoard logs), the baselines it is judged against and the roads
#: task's MPC teacher (scipy, osqp), the lap plot. The progress bar's tqdm is optional
#: (no bar without it).
COMMAND_EXTRAS = {"stable_baselines3": "train", "torch": "train", "tensorboard": "train", "scipy": "train",
                  "osqp": "train", "matplotlib": "train"}
if __name__ == "__main__":  # before the imports below, which need scipy
    require_extras(PROG, COMMAND_EXTRAS)

from agents.evaluate import (  # noqa: E402
    HELD_OUT_SEED_START,
    PPOPolicy,
    compare,
    evaluate,
    format_table,
    plot_first_lap,
    to_json_dict,
)
from agents.training import DISTRIBUTION_PRESETS, TIRE_ENV_IDS, parse_args, train  # noqa: E402

OTHER_TIRE = {"linear": "nonlinear", "nonlinear": "linear"}
#: Exit status after Ctrl-C (128 + SIGINT), as a shell reports it.
EXIT_INTERRUPTED = 130


def evaluate_run(args: argparse.Namespace, timing: dict) -> dict:
    """The agent and the baselines on the held-out roads: the table, eval.json, lap.png."""
    env_id = TIRE_ENV_IDS[args.tire]
    seeds = range(HELD_OUT_SEED_START, HELD_OUT_SEED_START + args.eval_episodes)
    policy = PPOPolicy.load(args.out, env_id)
    start = time.perf_counter()
    results = compare({"ppo": policy, "lqr": "lqr", "pure_pursuit": "pure_pursuit"}, env_id=env_id,
                      seeds=seeds, keep_trajectories=True)
    other = OTHER_TIRE[args.tire]
    untrained = evaluate(policy, env_id=TIRE_ENV_IDS[other], seeds=seeds, name=f"ppo on {other} (untrained)")
    lqr_other = evaluate("lqr", env_id=TIRE_ENV_IDS[other], seeds=seeds, name=f"lqr on {other}")
    eval_seconds = time.perf_counter() - start
    table = {**results, untrained["name"]: untrained, lqr_other["name"]: lqr_other}
    print(f"\n{env_id}: {args.eval_episodes} held-out roads (seeds {seeds[0]}-{seeds[-1]})\n")
    print(format_table(table, markdown=True))
    plot_first_lap(results, args.out / "lap.png", agents=["ppo", "lqr"])
    report = to_json_dict(table, env_id=env_id, tire=args.tire, **timing, eval_seconds=eval_seconds)
    (args.out / "eval.json").write_text(json.dumps(report, indent=2, sort_keys=True))
    print("\n" + summary_line(report))
    print(f"wrote {args.out}/model.zip, vecnormalize.pkl, config.json, eval.json, lap.png")
    return report


def evaluate_roads_run(args: argparse.Namespace, timing: dict) -> dict:
    """A roads-task agent beside the MPC, the LQR and pure pursuit on the task's roads
    (``python -m agents.real_roads --roads task``): the table, real_roads.json and
    monza_lap.png (one Monza lap of PPO and the MPC, lateral error and speed along s)."""
    from agents import real_roads
    from agents.plotting import plot_lap
    from agents.road_speed import DEFAULT_SPEED_LEAD_TIME
    from bicycle_env.roads import sets

    agents = [*real_roads.AGENTS, real_roads.PPO]
    # The classical agents' speed lead, passed to every drive and recorded with the rows.
    lead = DEFAULT_SPEED_LEAD_TIME
    start = time.perf_counter()
    print(f"\n{args.task} task, tire {args.tire}: every agent on the task's roads "
          f"(held out: {', '.join(sets.HELD_OUT_CIRCUITS)}; generated roads of seeds "
          f"{HELD_OUT_SEED_START}-{HELD_OUT_SEED_START + args.eval_episodes - 1})\n")
    print(real_roads.TABLE_HEADER)
    table = []
    seeds = range(HELD_OUT_SEED_START, HELD_OUT_SEED_START + args.eval_episodes)
    for road_name, agent, row in real_roads.rows(agents, args.tire, args.out, seeds, roads="task",
                                                  speed_lead_time=lead, workers=real_roads.default_workers()):
        table.append({"road": road_name, "agent": agent, **row})
        print(real_roads.format_row(road_name, agent, row), flush=True)
    monza = sets.circuit("Monza")
    laps = real_roads.lap_trajectories([real_roads.PPO, "mpc"], monza, args.tire, args.out, speed_lead_time=lead)
    plot_lap(monza, laps, args.out / "monza_lap.png", title="one Monza lap: PPO (roads task) and the MPC", speed=True)
    friction = []
    if getattr(args, "vehicles", "nominal") == "distribution":
        print(f"\nthe held-out circuits in each of {', '.join(DISTRIBUTION_PRESETS)}, at mu "
              f"{' and '.join(f'{mu:.1f}' for mu in real_roads.FRICTION_MUS)}, tire {args.tire} (the LQR is given "
              "the true vehicle and mu)\n")
        print(real_roads.FRICTION_HEADER)
        for mu, agent, row in real_roads.friction_rows(["lqr", real_roads.PPO], args.tire, args.out,
                                                       DISTRIBUTION_PRESETS, speed_lead_time=lead):
            friction.append({"mu": mu, "agent": agent, **row})
            print(real_roads.format_friction_row(mu, agent, row), flush=True)
    report = {"task": args.task, "tire": args.tire, "vehicles": getattr(args, "vehicles", "nominal"),
              "seed": args.seed, **timing,
              "eval_seconds": time.perf_counter() - start, "rows": table, "friction_rows": friction,
              "speed_lead_time": lead, "goals": roads_goals(table)}
    (args.out / "real_roads.json").write_text(json.dumps(report, indent=2))
    (args.out / "real_roads.md").write_text(roads_markdown(report))
    print("\n" + "\n".join(goal_lines(report)))
    print("\n" + roads_summary_line(report))
    teacher = ", teacher_data.npz" if "teacher_seconds" in timing else ""
    print(f"wrote {args.out}/model.zip, vecnormalize.pkl, config.json{teacher}, real_roads.json, real_roads.md, "
          "monza_lap.png")
    return report


def goal_lines(report: dict) -> list[str]:
    """One line per goal of a roads run's report: met or not, and what was measured."""
    return [f"{goal}: {'met' if met else 'NOT met'} ({detail})" for goal, (met, detail) in report["goals"].items()]


def roads_summary_line(report: dict) -> str:
    """The closing line of a roads run (its training and evaluation times)."""
    teacher = (f"teacher {report['teacher_seconds']:.0f} s ({report['teacher_steps']:,} steps recorded and "
               "cloned), " if "teacher_seconds" in report else "")
    return (f"{teacher}training {report['train_seconds']:.0f} s ({report['steps_run']:,} steps, "
            f"{report['steps_per_second']:,.0f} steps/s), evaluation {report['eval_seconds']:.0f} s")


def roads_markdown(report: dict) -> str:
    """A roads run's results as Markdown, from its real_roads.json contents: the table,
    the per-mu table of a ``--vehicles distribution`` run, the goals and the closing
    line (the docs include this file as the run wrote it)."""
    from agents import real_roads

    lines = [real_roads.TABLE_HEADER]
    lines += [real_roads.format_row(r["road"], r["agent"], r) for r in report["rows"]]
    if report.get("friction_rows"):
        lines += ["", real_roads.FRICTION_HEADER]
        lines += [real_roads.format_friction_row(r["mu"], r["agent"], r) for r in report["friction_rows"]]
    lines += [""] + [f"    {line}" if line else "" for line in goal_lines(report) + ["", roads_summary_line(report)]]
    return "\n".join(lines) + "\n"


def roads_goals(table: list[dict]) -> dict[str, tuple[bool, str]]:
    """The roads task's goals (#23), each (met, what was measured), from the table's rows."""
    from agents.real_roads import TaskFigures

    figures = TaskFigures.of(table)
    missed, held_laps, ratios = figures.missed, figures.held_out_laps, figures.mpc_ratios
    worst = max(ratios, key=ratios.get)
    profile = figures.profile_ratios or {"no road completed": 0.0}
    slowest = min(profile, key=profile.get)
    return {
        "PPO completes every trained road and the generated held-out roads":
            (not missed, "missed: " + (", ".join(missed) or "none")),
        "PPO completes >= 95% of laps on held-out circuits": (held_laps >= 0.95, f"{held_laps:.0%}"),
        "PPO RMS lateral error <= 2x the MPC's on every real road":
            (ratios[worst] <= 2.0, f"worst {worst}: {ratios[worst]:.2f}x"),
        "PPO mean speed >= 95% of the speed profile's on every real road":
            (profile[slowest] >= 0.95, f"lowest {slowest}: {profile[slowest]:.0%}"),
    }


def summary_line(report: dict) -> str:
    """The closing line of a run, from its eval.json contents (docs/training.md quotes it)."""
    agents = report["agents"]
    ratio = agents["ppo"]["summary"]["rms_lateral_error"] / agents["lqr"]["summary"]["rms_lateral_error"]
    return (f"PPO / LQR RMS lateral error: {ratio:.2f}   training {report['train_seconds']:.0f} s "
            f"({report['steps_run']:,} steps, {report['steps_per_second']:,.0f} steps/s), "
            f"evaluation {report['eval_seconds']:.0f} s")


def main(argv=None) -> int:
    require_extras(PROG, COMMAND_EXTRAS)
    # Keep numpy/BLAS from oversubscribing the two cores PPO and the envs share.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    args = parse_args(argv, description=__doc__)
    try:
        timing = train(args)
        if timing["status"] == "interrupted":
            print(f"\ninterrupted: saved {args.out}/model.zip and vecnormalize.pkl at step "
                  f"{timing['num_timesteps']:,} of {args.timesteps:,}; continue with "
                  f"python train.py --resume {args.out}", file=sys.stderr)
            return EXIT_INTERRUPTED
        if args.task == "roads":
            evaluate_roads_run(args, timing)
        else:
            evaluate_run(args, timing)
    except KeyboardInterrupt:
        saved = args.out / "model.zip"
        where = f"the last saved model is {saved}" if saved.is_file() else "nothing was saved"
        print(f"\ninterrupted; {where}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


if __name__ == "__main__":  # the guard SubprocVecEnv needs
    raise SystemExit(main())
