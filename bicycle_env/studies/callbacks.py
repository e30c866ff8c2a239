"""stable-baselines3 callbacks that log the report's handling metrics while training.

:class:`HandlingMetricsCallback` reads the training envs' ``info`` dicts
(``self.locals["infos"]``) at every step, keeps a
:class:`~bicycle_env.studies.metrics.HandlingEstimator` per env (quasi-steady samples only,
so the agent's transients do not bias anything), and at the end of each rollout
records with ``self.logger.record``:

| key                             | meaning                                                    |
|---------------------------------|------------------------------------------------------------|
| ``vehicle/gacc``                | mean (ay/g)/delta_f over the rollout's quasi-steady samples |
| ``vehicle/gacc_rhs``            | mean Vx^2/(g L + Vx^2 K_us) over the same samples           |
| ``vehicle/kus``                 | K_us [rad/g], regression over every quasi-steady sample so far, all envs pooled |
| ``vehicle/kus_analytic``        | Fzf/Caf - Fzr/Car of the envs' vehicle (when known)         |
| ``vehicle/kus_samples``         | quasi-steady samples in the K_us fit                        |
| ``vehicle/quasi_steady_fraction`` | share of the rollout's samples that were quasi-steady     |

so they show in TensorBoard beside the reward. A value that cannot be estimated yet
(no quasi-steady samples) is not recorded rather than recorded as nan.

stable-baselines3 is imported here only: ``import bicycle_env`` works without it.
"""

from __future__ import annotations

import math
from typing import Sequence

from stable_baselines3.common.callbacks import BaseCallback

from .metrics import HandlingEstimator, KusFit, QuasiSteady, kus_analytic
from ..vehicle.params import VehicleParams

#: Logger key prefix.
LOG_PREFIX = "vehicle/"
#: The info keys the estimators read (``steer_rear`` where the env has it): what an
#: ``SB3VecEnvAdapter(info_keys=...)`` must keep for this callback.
INFO_KEYS = ("ay", "yaw_rate", "steer", "steer_rear", "vx")


class HandlingMetricsCallback(BaseCallback):
    """Log Gacc and K_us of the training envs' vehicles (see the module docstring).

    Args:
        dt: the envs' control period [s]; default: read from the envs (``dt``).
        params: the vehicle(s), one or one per env, for the analytic K_us and the Gacc
            right-hand side; default: read from the envs (``params``), and if they have
            none the RHS uses the estimated K_us.
        quasi_steady: which samples count (:class:`~bicycle_env.studies.metrics.QuasiSteady`).
        max_envs: follow only the first ``max_envs`` envs (default: all). Each followed
            env costs a Python update per step, which at hundreds of native sub-envs
            would cost more than the env itself; the first envs are a sample of the
            same fleet, so the estimates keep their meaning, with fewer samples.
        verbose: SB3 verbosity; 1 prints the values at each rollout end.
    """

    def __init__(self, dt: float | None = None,
                 params: VehicleParams | Sequence[VehicleParams] | None = None,
                 quasi_steady: QuasiSteady | None = None, max_envs: int | None = None, verbose: int = 0):
        super().__init__(verbose)
        if max_envs is not None and (isinstance(max_envs, bool) or not isinstance(max_envs, int) or max_envs < 1):
            raise ValueError(f"max_envs must be an integer >= 1 or None, got {max_envs!r}")
        self._dt = dt
        self._params = params
        self.max_envs = max_envs
        self.quasi_steady = quasi_steady or QuasiSteady()
        self.estimators: list[HandlingEstimator] = []
        #: The values recorded at the last rollout end.
        self.last_values: dict[str, float] = {}

    def _env_attr(self, name: str):
        try:
            return self.training_env.get_attr(name)
        except (AttributeError, NotImplementedError):
            return None

    def _on_training_start(self) -> None:
        n_envs = self.training_env.num_envs
        dt = self._dt
        if dt is None:
            values = self._env_attr("dt")
            if not values:
                raise ValueError("HandlingMetricsCallback: the envs have no 'dt'; pass dt=")
            dt = float(values[0])
        params = self._params
        if params is None:
            params = self._env_attr("params")
        if params is None or isinstance(params, VehicleParams):
            params = [params] * n_envs
        params = [p if isinstance(p, VehicleParams) else None for p in params]
        if len(params) != n_envs:
            raise ValueError(f"params: expected 1 or {n_envs} VehicleParams, got {len(params)}")
        followed = n_envs if self.max_envs is None else min(n_envs, self.max_envs)
        self.estimators = [HandlingEstimator(dt, p, self.quasi_steady) for p in params[:followed]]

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", ())[:len(self.estimators)]
        dones = self.locals.get("dones")
        for i, info in enumerate(infos):
            est = self.estimators[i]
            est.update(info)
            # The VecEnv resets a finished env at once: the next info is a new episode.
            if dones is not None and dones[i]:
                est.end_episode()
        return True

    def _on_rollout_end(self) -> None:
        fit = KusFit()
        for est in self.estimators:
            fit = fit.merge(est.fit)
        kus = fit.kus()
        lhs = [est.gacc() for est in self.estimators]
        known = [est.params for est in self.estimators if est.params is not None]
        rhs_kus = None if known else kus
        rhs = [est.gacc_rhs(rhs_kus) for est in self.estimators]
        seen = sum(est.window_samples for est in self.estimators)
        accepted = sum(est.window_accepted for est in self.estimators)
        values = {
            "gacc": _mean_finite(lhs, [e.window_accepted for e in self.estimators]),
            "gacc_rhs": _mean_finite(rhs, [e.window_accepted for e in self.estimators]),
            "kus": kus,
            "kus_analytic": (sum(kus_analytic(p) for p in known) / len(known)) if known else math.nan,
            "kus_samples": float(fit.n),
            "quasi_steady_fraction": accepted / seen if seen else math.nan,
        }
        self.last_values = {k: v for k, v in values.items() if math.isfinite(v)}
        for key, value in self.last_values.items():
            self.logger.record(LOG_PREFIX + key, value)
        if self.verbose:
            print("handling: " + ", ".join(f"{k}={v:.5g}" for k, v in self.last_values.items()))
        for est in self.estimators:
            est.reset_window()


def _mean_finite(values: Sequence[float], weights: Sequence[int]) -> float:
    """Weighted mean of the finite values (nan if none)."""
    pairs = [(v, w) for v, w in zip(values, weights) if math.isfinite(v) and w > 0]
    total = sum(w for _, w in pairs)
    return sum(v * w for v, w in pairs) / total if total else math.nan
