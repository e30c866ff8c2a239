"""Lane-keeping agents for bicycle-env: classical baseline controllers and the
evaluation that scores them and learned agents on the same seeded roads.

* :mod:`agents.controllers`: :class:`LQRLaneKeeper`, :class:`PurePursuit`,
  :class:`SpeedController` and :class:`BaselineDriver`, which acts like any policy:
  ``action = driver.act(obs, info)``.
* :mod:`agents.mpc`: :class:`MPCLaneKeeper`, a linear MPC steering through OSQP
  (``pip install osqp``, in the train and test extras); :mod:`agents.road_speed`:
  the road's speed profile for controllers; ``python -m agents.real_roads``: all of
  them on real roads.
* :mod:`agents.evaluate`: :func:`evaluate` one policy over seeded roads, the results
  table and JSON, and ``python -m agents.evaluate DIR`` for a saved PPO agent.
* :mod:`agents.plotting`: :func:`plot_lap` (road, paths, lateral error).
"""

from __future__ import annotations

from .controllers import (
    BaselineDriver,
    LQRLaneKeeper,
    LQRWeights,
    PurePursuit,
    SpeedController,
    lateral_error_model,
    steady_state_cornering,
)
from .mpc import MPCLaneKeeper

__all__ = [
    "BaselineDriver",
    "LQRLaneKeeper",
    "LQRWeights",
    "MPCLaneKeeper",
    "PurePursuit",
    "SpeedController",
    "lateral_error_model",
    "steady_state_cornering",
]
