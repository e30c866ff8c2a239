"""Env-steps per second of the batched (native) vector env, beside the single env,
Gymnasium's SyncVectorEnv, the bare RK4 kernel (the CPU ceiling) and highway-env.

    python benchmarks/vector_throughput.py [--quick] [--repeats 3] [--json out.json]
                                           [--table runs/vector_throughput.md]
                                           [--skip-compile] [--only ROW ...]

Rows:

* ``single``: one ``gym.make`` env, random actions (benchmarks/step_throughput.py);
* ``sync``: ``gym.make_vec(..., vectorization_mode="sync")`` of N single envs;
* ``native``: ``gym.make_vec(..., vectorization_mode="vector_entry_point")``, N from 1
  to 65,536, the full step (dynamics, road tracking, observation, reward, truncation,
  autoreset, batched info), with two policies:
  ``random`` (uniform over the action box: the vehicles crash within a few dozen
  steps, so about one in 30 vehicles resets each step) and ``lane-keeper`` (a
  proportional steer/speed controller on the observation that holds the lane: the
  only resets are the 1000-step truncations);
* ``bare kernel``: benchmarks/bare_kernel.py, 4,096 vehicles, 4 substeps (the env's
  default) and 2, in its scalar form (one vehicle per loop iteration) and its SIMD
  form (blocks of 64 in a structure-of-arrays buffer, as the env's block kernels);
* ``sb3 adapter``: bicycle_env.envs.sb3.SB3VecEnvAdapter's step at 16 and 256 envs, with
  every info key and with none, beside the native step it wraps (the price of
  SB3's list of info dicts);
* ``highway-env lane-keeping-v0`` through ``gym.make`` when it is installed;
* ``per-vehicle`` (also ``--only per-vehicle``): the native env at 4,096 envs with
  random actions, every sub-env driving the report's vehicle (``params=`` one
  VehicleParams) against every sub-env driving its own (``params=`` a list of 4,096
  different vehicles), and their ratio.

* ``contexts`` (only with ``--only contexts``): ``BicyclePlanarNonlinear-v0`` at 4,096
  envs with random actions: one vehicle shared by all rows; a
  ``VehicleDistribution`` (mass and yaw inertia scaled by 0.8-1.3, CG moved by up to
  +-10 cm, mu 0.3-1.1: a different vehicle and mu in every row, drawn again at every
  reset); and that distribution with the context observation, every actuator
  (delay, lags, rate limit; some drawn per episode) and observation noise on; and
  their ratios to the first. Then the same for vehicles whose tire shape factor is
  not the report's B = 2 (which the tire evaluates in closed form): the BMW 320i
  preset for all rows, and a choice of the three CommonRoad cars and a mu per row,
  the last as a ratio to the BMW row; both at 6 RK4 substeps, which the lightest of
  the cars needs (the default 4 for the rows before). Last, the BMW's vehicle
  physics beyond the report's model, each as a ratio to the BMW on the nonlinear
  tire: the Magic Formula tire, the Magic Formula with the friction circle, load
  transfer (a CG height), drag and rolling resistance, and all of them at once.

``--only native-4096`` runs just the native row at 4,096 envs with random actions
(for A/B runs against another commit); ``--only per-vehicle`` just the pair above.

An env step is one vehicle advanced by one control period (0.05 s). A NEXT_STEP
autoreset step does not simulate the vehicle and is not counted (as in
``gymnasium.utils.performance.benchmark_vector_step``). Only the ``step`` call is
timed: the actions are pre-sampled (random) or computed outside the timer
(lane-keeper). Each row is the best of ``--repeats`` runs.

Numba compile time is measured apart, in fresh subprocesses with an empty numba
cache (``NUMBA_CACHE_DIR`` a new temporary folder) and then with that cache filled.

The machine (CPU, vector extension, load, versions) and the run's estimated time are
printed first and recorded in the JSON; ``--table`` writes the Markdown table with
them in its header line, each rate beside its ratio to the ``SyncVectorEnv`` of the
same id (64 envs) and to the SIMD bare kernel (4 substeps): on another CPU the
absolute rates change, the ratios much less.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import gymnasium as gym
import numpy as np

import bicycle_env  # noqa: F401  (registers the ids)
from bicycle_env import VehicleParams
from bicycle_env.common.cli import HelpFormatter, output_file, positive_int

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import machine  # noqa: E402
from bare_kernel import bare_rk4_batch, bare_rk4_batch_simd, default_params, make_states  # noqa: E402
from step_throughput import steps_per_second as single_steps_per_second  # noqa: E402

ENV_ID = "BicyclePlanar-v0"
DT = 0.05                       # s, the env's control period
BARE_KERNEL_VEHICLES = 4096
#: Env-steps each native/sync measurement aims at, and the bounds on its step calls.
TARGET_ENV_STEPS = 2_000_000
MIN_CALLS, MAX_CALLS = 20, 20_000
#: Distinct pre-sampled random action batches cycled through (bounded memory at large N).
ACTION_BANK = 8
#: Lane-keeper gains on the normalised observation (obs[3] lateral error / half lane,
#: obs[4] heading error / 0.5 rad, obs[5] speed error / 10 m/s, obs[8] curvature at
#: the vehicle / 0.02 1/m); steer feed-forward about wheelbase * curvature.
KEEPER_LATERAL, KEEPER_HEADING, KEEPER_CURVATURE, KEEPER_SPEED = 1.0, 1.5, 0.17, 1.0


def lane_keeper(obs: np.ndarray, out: np.ndarray) -> np.ndarray:
    """A proportional lane keeper on a batch of observations (writes ``out``)."""
    np.clip(-KEEPER_LATERAL * obs[:, 3] - KEEPER_HEADING * obs[:, 4] + KEEPER_CURVATURE * obs[:, 8],
            -1.0, 1.0, out=out[:, 0])
    np.clip(-KEEPER_SPEED * obs[:, 5], -1.0, 1.0, out=out[:, 1])
    return out


def calls_for(num_envs: int, target: int) -> int:
    return int(min(MAX_CALLS, max(MIN_CALLS, target // num_envs)))


def vector_steps_per_second(env: gym.vector.VectorEnv, policy: str, calls: int, repeats: int,
                            warmup: int = 5) -> dict:
    """Best-of-``repeats`` env-steps/s of ``env.step`` over ``calls`` calls."""
    n = env.num_envs
    n_action = env.single_action_space.shape[0]
    rng = np.random.default_rng(0)
    bank = rng.uniform(-1.0, 1.0, (min(ACTION_BANK, calls), n, n_action)).astype(np.float32)
    actions = np.zeros((n, n_action), np.float32)
    best = None
    for _ in range(repeats):
        obs, _ = env.reset(seed=0)
        pending_reset = np.zeros(n, dtype=bool)
        for k in range(warmup):  # JIT (from cache), first-touch of the buffers
            obs, *_ = env.step(bank[k % len(bank)] if policy == "random" else lane_keeper(obs, actions))
        obs, _ = env.reset(seed=0)
        simulated = resets = 0
        elapsed = 0.0
        for k in range(calls):
            a = bank[k % len(bank)] if policy == "random" else lane_keeper(obs, actions)
            start = time.perf_counter()
            obs, _, terminated, truncated, _ = env.step(a)
            elapsed += time.perf_counter() - start
            # NEXT_STEP: rows that ended last step were reset, not simulated, this step.
            skipped = int(np.count_nonzero(pending_reset))
            simulated += n - skipped
            resets += skipped
            pending_reset = terminated | truncated
        rate = simulated / elapsed
        if best is None or rate > best["steps_per_s"]:
            best = {"steps_per_s": rate, "resets_per_step": resets / calls / n, "calls": calls}
    return best


def different_vehicles(n: int, seed: int = 0) -> list[VehicleParams]:
    """``n`` different vehicles around the report's: mass and yaw inertia scaled
    together by 0.8-1.3, friction 0.6-1.2, the CG moved by up to +-10 cm."""
    rng = np.random.default_rng(seed)
    base = VehicleParams()
    out = []
    for scale, mu, shift in zip(rng.uniform(0.8, 1.3, n), rng.uniform(0.6, 1.2, n), rng.uniform(-0.1, 0.1, n)):
        out.append(base.replace(mass=base.mass * scale, yaw_inertia=base.yaw_inertia * scale, mu=mu,
                                a=base.a + shift, b=base.b - shift))
    return out


def per_vehicle_rows(calls: int, repeats: int, n: int = 4096) -> tuple[float, float]:
    """Env-steps/s of the native env at ``n`` envs with random actions, one vehicle
    shared by all rows, then a different vehicle in every row."""
    rates = []
    for params in (VehicleParams(), different_vehicles(n)):
        env = gym.make_vec(ENV_ID, n, vectorization_mode="vector_entry_point", params=params)
        rates.append(vector_steps_per_second(env, "random", calls, repeats)["steps_per_s"])
        env.close()
    return rates[0], rates[1]


#: The contexts rows' resistances: drag coefficient x frontal area [m^2] and rolling
#: resistance coefficient of a saloon car, round figures (a step's cost does not depend on them).
SALOON_DRAG_AREA = 0.6
SALOON_ROLLING_RESISTANCE = 0.015


def context_rows(calls: int, repeats: int, n: int = 4096) -> list[list[tuple[str, float]]]:
    """Env-steps/s of the nonlinear-tire native env at ``n`` envs with random actions:
    one shared vehicle, a vehicle and mu drawn per row, and that with every context,
    actuator and sensor option on; then the BMW 320i preset (B = 1.35) shared, and
    the three CommonRoad cars and a mu drawn per row, both at 6 RK4 substeps; then the
    BMW with the Magic Formula tire, the friction circle, load transfer, resistances
    and all of them. Three groups of (label, env-steps/s) rows, each to be compared
    with its first row."""
    from bicycle_env.vehicle.actuators import Actuators, ObservationNoise
    from bicycle_env.vehicle.distributions import VehicleDistribution
    from bicycle_env.vehicle.presets import preset

    distribution = VehicleDistribution(scales={"mass": (0.8, 1.3), "yaw_inertia": (0.8, 1.3), "a": (0.94, 1.06)},
                                       mu=(0.3, 1.1))
    everything = {"params": distribution, "context_obs": True,
                  "actuators": Actuators(steer_rate_limit=(0.4, 1.0), steer_lag=(0.05, 0.2), torque_lag=0.2,
                                         delay_steps=(0, 3)),
                  "observation_noise": ObservationNoise(0.1, 0.05, 0.01, 0.05, 0.01)}
    # The CommonRoad cars' tire has B = 1.35, which takes the tire's trigonometric form
    # (the report's B = 2 has a closed form: bicycle_env.vehicle.tires). The lightest of them
    # needs 6 RK4 substeps (the env's stiffness check), so both of their rows take 6.
    # The presets carry CommonRoad's CG heights; every row but the load transfer ones
    # takes them at height 0 (static loads), so that each option is measured alone.
    cars = VehicleDistribution(vehicles=tuple(preset(name).replace(cg_height=0.0)
                                              for name in ("ford_escort", "bmw_320i", "vw_vanagon")), mu=(0.3, 1.1))
    loaded = preset("bmw_320i")
    bmw = loaded.replace(cg_height=0.0)
    # The vehicle physics beyond the report's, on the BMW: its Magic Formula (the preset's
    # PAC2002 coefficients), the friction circle, load transfer at CommonRoad vehicle 2's
    # sprung-mass CG height h_s (the preset's), and resistances. What a step costs does
    # not depend on the resistances' values, so they are round figures of a saloon car.
    resisted = bmw.replace(drag_area=SALOON_DRAG_AREA, rolling_resistance=SALOON_ROLLING_RESISTANCE)
    groups = (
        (("one vehicle for all", {}), ("a vehicle and mu per row", {"params": distribution}),
         ("per row, context, actuators, noise", everything)),
        (("BMW 320i (B = 1.35, 6 substeps) for all", {"params": bmw, "substeps": 6}),
         ("CommonRoad cars and mu per row, 6 substeps", {"params": cars, "substeps": 6})),
        (("BMW 320i, nonlinear tire, 6 substeps, for all", {"params": bmw, "substeps": 6}),
         ("BMW 320i, magic_formula tire", {"params": bmw, "substeps": 6, "tire": "magic_formula"}),
         ("BMW 320i, magic_formula_combined (friction circle)",
          {"params": bmw, "substeps": 6, "tire": "magic_formula_combined"}),
         ("BMW 320i, nonlinear, CG height (load transfer)", {"params": loaded, "substeps": 6}),
         ("BMW 320i, nonlinear, drag and rolling resistance", {"params": resisted, "substeps": 6}),
         ("BMW 320i, magic_formula_combined, CG height, resistances",
          {"params": resisted.replace(cg_height=loaded.cg_height), "substeps": 6, "tire": "magic_formula_combined"})),
    )
    measured = []
    for group in groups:
        rows = []
        for label, kwargs in group:
            env = gym.make_vec("BicyclePlanarNonlinear-v0", n, vectorization_mode="vector_entry_point", **kwargs)
            rows.append((f"nonlinear, N={n}, random, {label}",
                         vector_steps_per_second(env, "random", calls, repeats)["steps_per_s"]))
            env.close()
        measured.append(rows)
    return measured


def bare_kernel_steps_per_second(n: int, substeps: int, calls: int, repeats: int,
                                 kernel=bare_rk4_batch) -> float:
    states = make_states(n)
    rng = np.random.default_rng(0)
    steer = rng.uniform(-0.02, 0.02, n)  # mild, so the states stay ordinary
    torque = rng.uniform(-100.0, 100.0, n)
    p = default_params()
    kernel(states, steer, torque, p, DT, substeps)  # compile / load
    best = 0.0
    for _ in range(repeats):
        states[:] = make_states(n)
        start = time.perf_counter()
        for _ in range(calls):
            kernel(states, steer, torque, p, DT, substeps)
        best = max(best, n * calls / (time.perf_counter() - start))
    return best


def sb3_adapter_cost(num_envs: int, calls: int, repeats: int) -> dict | None:
    """Microseconds per step call: the native SAME_STEP step, and the adapter's with all
    info keys and with none."""
    try:
        from bicycle_env.envs.sb3 import make_sb3_vec_env
    except ImportError:
        return None
    out = {}
    zeros = np.zeros((num_envs, 2), np.float32)
    for label, keys in (("adapter, all info keys", None), ("adapter, no info keys", ())):
        adapter = make_sb3_vec_env(ENV_ID, num_envs, seed=0, info_keys=keys)
        adapter.reset()
        best = float("inf")
        for _ in range(repeats):
            for _ in range(5):
                adapter.step(zeros)
            start = time.perf_counter()
            for _ in range(calls):
                adapter.step(zeros)
            best = min(best, (time.perf_counter() - start) / calls)
        out[label] = best * 1e6
        if keys is None:
            venv = adapter.venv
            best = float("inf")
            for _ in range(repeats):
                start = time.perf_counter()
                for _ in range(calls):
                    venv.step(zeros)
                best = min(best, (time.perf_counter() - start) / calls)
            out["native step (same_step)"] = best * 1e6
    return out


_COMPILE_PROBE = r"""
import time
t0 = time.perf_counter()
import numpy as np, gymnasium as gym, bicycle_env
t1 = time.perf_counter()
cpu0 = time.process_time()
env = gym.make("BicyclePlanar-v0"); env.reset(seed=0); env.step(np.zeros(2, np.float32))
t2 = time.perf_counter()
venv = gym.make_vec("BicyclePlanar-v0", 16, vectorization_mode="vector_entry_point")
venv.reset(seed=0); venv.step(np.zeros((16, 2), np.float32))
t3 = time.perf_counter()
for env_id in ("BicyclePlanarNonlinear-v0",):
    env = gym.make(env_id); env.reset(seed=0); env.step(np.zeros(2, np.float32))
    venv = gym.make_vec(env_id, 16, vectorization_mode="vector_entry_point")
    venv.reset(seed=0); venv.step(np.zeros((16, 2), np.float32))
t4 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t2, t4 - t3, time.process_time() - cpu0)
"""


def compile_times() -> dict:
    """Seconds for import, the single env's first reset+step, the vector env's first
    reset+step (BicyclePlanar-v0), then both first steps of BicyclePlanarNonlinear-v0,
    and the CPU seconds of all of it but the import, in a fresh process with an empty
    numba cache and then with it filled."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("empty cache", "filled cache"):
            start = time.perf_counter()
            res = subprocess.run([sys.executable, "-c", _COMPILE_PROBE], env=env, capture_output=True,
                                 text=True, check=True)
            total = time.perf_counter() - start
            imp, single, vector, nonlinear, cpu = (float(x) for x in res.stdout.split())
            out[label] = {"process_s": total, "import_s": imp, "single_first_step_s": single,
                          "vector_first_step_s": vector, "nonlinear_first_steps_s": nonlinear,
                          "cpu_s": cpu}
    return out


PROG = "benchmarks/vector_throughput.py"
ONLY_ROWS = ("native-4096", "per-vehicle", "contexts")
#: For the run-time estimate: env-steps/s of each kind of row on a loaded 2-core AMD
#: EPYC (AVX2), rounded down (the Intel Xeon's rates of docs/vector_throughput.json
#: times 0.6, the two CPUs' ratio for the single env), and the seconds of the two
#: compile subprocesses (an empty numba cache, then a filled one).
ESTIMATE_RATES = {"single": 100_000, "sync": 20_000, "native": {1: 30_000, 16: 450_000, 256: 2_500_000,
                  4096: 3_500_000, 65536: 2_800_000}, "bare": 4_000_000, "contexts": 1_500_000}
ESTIMATE_COMPILE_S = 120.0
ESTIMATE_S_PER_ENV = 1.0


def estimate_seconds(target: int, repeats: int, skip_compile: bool, only: list[str] | None) -> float:
    """A rough run time from the arguments (the rates of ``ESTIMATE_RATES``)."""
    native_4096 = calls_for(4096, target) * 4096 * repeats / ESTIMATE_RATES["native"][4096]
    if only:
        per_row = {"native-4096": native_4096 + ESTIMATE_S_PER_ENV,
                   "per-vehicle": 2 * (native_4096 + ESTIMATE_S_PER_ENV),
                   "contexts": 11 * (calls_for(4096, target) * 4096 * repeats / ESTIMATE_RATES["contexts"]
                                    + ESTIMATE_S_PER_ENV)}
        return sum(per_row[name] for name in set(only))
    seconds = max(2000, target // 20) * repeats / ESTIMATE_RATES["single"]
    seconds += sum(calls_for(n, target // 20) * n * repeats / ESTIMATE_RATES["sync"] for n in (16, 64))
    seconds += sum(2 * (calls_for(n, target) * n * repeats / rate + ESTIMATE_S_PER_ENV)
                   for n, rate in ESTIMATE_RATES["native"].items())
    seconds += 4 * calls_for(BARE_KERNEL_VEHICLES, 2 * target) * BARE_KERNEL_VEHICLES * repeats \
        / ESTIMATE_RATES["bare"]
    seconds += 2 * 4 * ESTIMATE_S_PER_ENV  # the SB3 adapter rows
    return seconds + (0.0 if skip_compile else ESTIMATE_COMPILE_S)


def table_lines(rows: list[dict]) -> list[str]:
    """The Markdown table of a full run: env-steps/s of each row and policy, and the
    random-action rate's ratios to the SyncVectorEnv (its largest N) and to the SIMD
    bare kernel at 4 substeps, where those rows exist."""
    sync = [r for r in rows if r["kind"].startswith("sync")]
    sync_rate = max(sync, key=lambda r: r["num_envs"])["steps_per_s"] if sync else None
    bare = next((r["steps_per_s"] for r in rows if r["kind"].startswith("bare kernel SIMD, 4")), None)
    sync_name = f"x `SyncVectorEnv` ({max(r['num_envs'] for r in sync)} envs)" if sync else "x `SyncVectorEnv`"
    lines = [f"| env | N | random | lane keeper | {sync_name} | x bare SIMD kernel (4 substeps) |",
             "|---|---:|---:|---:|---:|---:|"]
    groups: dict[tuple[str, int], dict[str, float]] = {}
    for r in rows:
        groups.setdefault((r["kind"], r["num_envs"]), {})[r["policy"]] = r["steps_per_s"]
    for (kind, n), rates in groups.items():
        random = rates.get("random", rates.get("mild"))
        keeper = rates.get("lane-keeper")
        machine_row = [kind, f"{n:,}", f"{random:,.0f}", "" if keeper is None else f"{keeper:,.0f}",
                       "" if sync_rate is None else f"{random / sync_rate:.2f}",
                       "" if bare is None else f"{random / bare:.3f}"]
        lines.append(machine.markdown_row(machine_row))
    return lines


def only_table_lines(rows: list[dict]) -> list[str]:
    """The Markdown table of an ``--only`` run."""
    lines = ["| row | env-steps/s | x one vehicle |", "|---|---:|---:|"]
    for r in rows:
        ratio = f"{r['x one vehicle']:.3f}" if "x one vehicle" in r else ""
        lines.append(machine.markdown_row([r["row"], f"{r['steps_per_s']:,.0f}", ratio]))
    return lines


def run_only(names: list[str], calls: int, repeats: int, meta: dict, json_path: str | None,
             table_path: str) -> None:
    """The ``--only`` rows, printed as a table (and written to ``json_path`` and, as
    Markdown, to ``table_path``)."""
    rows = []
    if "native-4096" in names:
        env = gym.make_vec(ENV_ID, 4096, vectorization_mode="vector_entry_point")
        rows.append({"row": "native, N=4096, random", "steps_per_s":
                     vector_steps_per_second(env, "random", calls, repeats)["steps_per_s"]})
        env.close()
    if "per-vehicle" in names:
        shared, own = per_vehicle_rows(calls, repeats)
        rows.append({"row": "native, N=4096, random, one vehicle for all", "steps_per_s": shared})
        rows.append({"row": "native, N=4096, random, a vehicle per row", "steps_per_s": own,
                     "x one vehicle": own / shared})
    if "contexts" in names:
        # The report's vehicle (B = 2) and its distribution, the CommonRoad cars
        # (B = 1.35), the BMW's physics options: each group's ratios are to its own first row.
        for group in context_rows(calls, repeats):
            shared = group[0][1]
            rows.append({"row": group[0][0], "steps_per_s": shared})
            rows.extend({"row": label, "steps_per_s": rate, "x one vehicle": rate / shared}
                        for label, rate in group[1:])
    width = max(46, *(len(r["row"]) for r in rows))
    print(f"\n{'row':{width}s} {'env-steps/s':>14s} {'x one vehicle':>14s}")
    for r in rows:
        ratio = f"{r['x one vehicle']:14.3f}" if "x one vehicle" in r else f"{'':14s}"
        print(f"{r['row']:{width}s} {r['steps_per_s']:14,.0f} {ratio}")
    machine.finish(meta)
    machine.write_table(table_path, meta, only_table_lines(rows))
    if json_path:
        with open(json_path, "w") as fh:
            json.dump({"machine": meta, "results": rows}, fh, indent=2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--quick", action="store_true", help="a tenth of the steps (a smoke run)")
    parser.add_argument("--repeats", type=positive_int, default=3, help="timed runs per row (the best is reported)")
    parser.add_argument("--json", type=output_file, default=None, help="also write the results to this JSON file")
    parser.add_argument("--table", type=output_file, default="runs/vector_throughput.md",
                        help="write the Markdown table (with the machine in its header line) to this file")
    parser.add_argument("--skip-compile", action="store_true", help="skip the compile-time subprocesses")
    parser.add_argument("--only", action="append", choices=ONLY_ROWS,
                        help="run just this row (repeatable): " + ", ".join(ONLY_ROWS))
    args = parser.parse_args()
    target = TARGET_ENV_STEPS // (10 if args.quick else 1)
    meta = machine.start(PROG, estimate_seconds(target, args.repeats, args.skip_compile, args.only))
    rows: list[dict] = []
    if args.only:
        run_only(args.only, calls_for(4096, target), args.repeats, meta, args.json, args.table)
        return

    def add(kind, n, policy, rate, **extra):
        rows.append({"kind": kind, "num_envs": n, "policy": policy, "steps_per_s": rate, **extra})
        print(f"  {kind:28s} N={n:<6d} {policy:12s} {rate:14,.0f} steps/s", flush=True)

    add("single (gym.make)", 1, "random",
        single_steps_per_second(ENV_ID, max(2000, target // 20), args.repeats))
    for n in (16, 64):
        env = gym.make_vec(ENV_ID, n, vectorization_mode="sync")
        res = vector_steps_per_second(env, "random", calls_for(n, target // 20), args.repeats)
        add("sync (SyncVectorEnv)", n, "random", res.pop("steps_per_s"), **res)
        env.close()
    for n in (1, 16, 256, 4096, 65536):
        env = gym.make_vec(ENV_ID, n, vectorization_mode="vector_entry_point")
        for policy in ("random", "lane-keeper"):
            res = vector_steps_per_second(env, policy, calls_for(n, target), args.repeats)
            add("native", n, policy, res.pop("steps_per_s"), **res)
        env.close()
    for form, kernel in (("scalar", bare_rk4_batch), ("SIMD", bare_rk4_batch_simd)):
        for substeps in (4, 2):
            add(f"bare kernel {form}, {substeps} substeps", BARE_KERNEL_VEHICLES, "mild",
                bare_kernel_steps_per_second(BARE_KERNEL_VEHICLES, substeps,
                                             calls_for(BARE_KERNEL_VEHICLES, 2 * target), args.repeats,
                                             kernel))
    try:
        import highway_env

        gym.register_envs(highway_env)
        add("highway-env lane-keeping-v0", 1, "random",
            single_steps_per_second("lane-keeping-v0", max(500, target // 400), args.repeats))
    except ImportError:
        print("  highway-env not installed: skipping lane-keeping-v0")

    sb3 = {}
    for n in (16, 256):
        cost = sb3_adapter_cost(n, max(50, target // 200 // n * 4), args.repeats)
        if cost is not None:
            sb3[n] = cost
    compile_s = None if args.skip_compile else compile_times()
    machine.finish(meta)

    native_4096 = next(r["steps_per_s"] for r in rows if r["kind"] == "native" and r["num_envs"] == 4096
                       and r["policy"] == "random")
    bare = next(r["steps_per_s"] for r in rows if r["kind"].startswith("bare kernel SIMD, 4"))
    print(f"\n{meta['date']}, {meta['cpu']} ({meta['vector_extension']}), {meta['cores']} cores, numba threads "
          f"{meta['numba_threads']}, load average {meta['load_average_start']} -> {meta['load_average_end']}, "
          f"took {machine.format_seconds(meta['elapsed_s'])}")
    sync_rate = max((r for r in rows if r["kind"].startswith("sync")), key=lambda r: r["num_envs"])["steps_per_s"]
    print(f"\n{'row':30s} {'N':>6s} {'policy':12s} {'env-steps/s':>14s} {'x single':>9s} {'x sync':>8s} "
          f"{'x bare SIMD':>11s} {'resets/step':>11s}")
    single = rows[0]["steps_per_s"]
    for r in rows:
        resets = f"{r['resets_per_step']:11.4f}" if "resets_per_step" in r else f"{'-':>11s}"
        print(f"{r['kind']:30s} {r['num_envs']:6d} {r['policy']:12s} {r['steps_per_s']:14,.0f} "
              f"{r['steps_per_s'] / single:9.1f} {r['steps_per_s'] / sync_rate:8.1f} "
              f"{r['steps_per_s'] / bare:11.3f} {resets}")
    print(f"\nnative at 4096 (random actions) / SIMD bare kernel (4 substeps): {native_4096 / bare:.3f}; "
          f"/ SyncVectorEnv (64 envs): {native_4096 / sync_rate:.0f}")
    if sb3:
        print(f"\n{'SB3 adapter step [us per call]':38s} " + " ".join(f"{'N=' + str(n):>10s}" for n in sb3))
        for label in next(iter(sb3.values())):
            print(f"  {label:36s} " + " ".join(f"{sb3[n][label]:10.0f}" for n in sb3))
        for n, cost in sb3.items():
            per_env = (cost["adapter, all info keys"] - cost["native step (same_step)"]) / n
            print(f"  adapter overhead with all info keys at N={n}: {per_env:.2f} us per env-step")
    if compile_s:
        print("\nnumba compile / warm-up (fresh process; first reset + step of the single and the vector "
              "env of BicyclePlanar-v0, then of BicyclePlanarNonlinear-v0) [s]:")
        for label, t in compile_s.items():
            print(f"  {label:13s} process {t['process_s']:6.1f}  import {t['import_s']:5.2f}  "
                  f"single env {t['single_first_step_s']:6.2f}  vector env {t['vector_first_step_s']:6.2f}  "
                  f"nonlinear id {t['nonlinear_first_steps_s']:6.2f}  CPU {t['cpu_s']:6.1f}")
    machine.write_table(args.table, meta, table_lines(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": meta, "results": rows, "sb3_adapter_us": sb3, "compile_s": compile_s},
                      fh, indent=2)


if __name__ == "__main__":
    main()
