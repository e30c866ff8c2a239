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
* :mod:`agents.training`: the PPO run that ``python train.py`` and
  ``python -m agents.robustness`` train with (settings, envs, checkpoints, resume).
"""

from __future__ import annotations

import atexit
import importlib
import os
import shutil
import tempfile

# torch makes its compile cache folder (<tmp>/torchinductor_<user>) as soon as
# torch._dynamo is imported, which SB3's optimizers do, although nothing here compiles
# with torch: unless the user chose TORCHINDUCTOR_CACHE_DIR, it is a scratch folder of
# this process (and of its workers, which inherit the variable), removed at exit, so
# that the agents' commands leave nothing in the temp folder.
if "TORCHINDUCTOR_CACHE_DIR" not in os.environ:
    _TORCH_SCRATCH = tempfile.mkdtemp(prefix="bicycle-env-torch-")
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = _TORCH_SCRATCH
    atexit.register(shutil.rmtree, _TORCH_SCRATCH, ignore_errors=True)

#: Each public name and the module that defines it, imported on first use (PEP 562):
#: ``import agents`` and the ``python -m agents.*`` commands start without scipy, so that
#: a command can say which extra is missing before anything fails.
_HOMES = {
    "BaselineDriver": "controllers",
    "LQRLaneKeeper": "controllers",
    "LQRWeights": "controllers",
    "MPCLaneKeeper": "mpc",
    "PurePursuit": "controllers",
    "SpeedController": "controllers",
    "lateral_error_model": "controllers",
    "steady_state_cornering": "controllers",
}


def __getattr__(name: str):
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_HOMES[name]}", __name__), name)
    globals()[name] = value
    return value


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
