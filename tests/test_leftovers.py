"""Nothing left behind: a test session in a temp folder, a home folder and a working
directory of its own (all empty) leaves all three empty. The session runs the tests
whose libraries write unasked (SB3's default logger folder, hypothesis's storage,
TorchRL's torch inductor cache, RecordVideo, matplotlib's caches): tests/conftest.py
points them at the session's scratch folder, which it removes.

CI (.ci/run) checks the whole suite the same way: nothing in its temp folder, and
nothing new in ``git status``."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Tests whose libraries write files of their own accord.
WRITERS = [
    "tests/test_sb3.py::test_ppo_trains_on_native_adapter",
    "tests/test_clients.py::test_gymnasium_record_video_over_the_native_env",
    "tests/test_clients.py::test_torchrl_gym_env_registers_the_default_info_and_rolls_out",
    "tests/test_friction.py",
    "tests/test_agents.py::test_tiny_ppo_agent_is_saved_loaded_and_evaluated_end_to_end",
]


def test_a_test_session_leaves_the_temp_home_and_working_folders_empty(tmp_path):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("torchrl")
    folders = {name: tmp_path / name for name in ("tmp", "home", "cwd")}
    for folder in folders.values():
        folder.mkdir()
    # The session's own settings, not this one's (tests/conftest.py set these here).
    env = {k: v for k, v in os.environ.items()
           if k not in ("SB3_LOGDIR", "TORCHINDUCTOR_CACHE_DIR", "HYPOTHESIS_STORAGE_DIRECTORY", "MPLCONFIGDIR",
                        "XDG_CACHE_HOME", "XDG_CONFIG_HOME", "PYTEST_ADDOPTS")}
    env.update(TMPDIR=str(folders["tmp"]), HOME=str(folders["home"]), MPLBACKEND="Agg", SDL_VIDEODRIVER="dummy",
               SDL_AUDIODRIVER="dummy", PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", str(ROOT),
                           "-c", str(ROOT / "pyproject.toml"), *(str(ROOT / w) for w in WRITERS)],
                          cwd=folders["cwd"], env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    left = {name: sorted(str(p.relative_to(folder)) for p in folder.rglob("*")) for name, folder in folders.items()}
    assert left == {"tmp": [], "home": [], "cwd": []}


def test_train_py_leaves_the_temp_and_home_folders_empty(tmp_path):
    """torch makes its compile cache folder (<tmp>/torchinductor_<user>) when
    torch._dynamo is imported, which an SB3 optimizer does: the agents' commands
    (``python train.py``, ``python -m agents.*``) point it at a scratch folder of the
    process, removed at exit (agents/__init__.py). A short ``python train.py`` with
    nothing of this suite's settings leaves the temp and home folders empty and
    writes only its run folder (matplotlib's font cache aside, which is matplotlib's
    own, in MPLCONFIGDIR here)."""
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("scipy")
    folders = {name: tmp_path / name for name in ("tmp", "home", "cwd", "mpl")}
    for folder in folders.values():
        folder.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("SB3_LOGDIR", "TORCHINDUCTOR_CACHE_DIR", "PYTEST_ADDOPTS")}
    env.update(TMPDIR=str(folders["tmp"]), HOME=str(folders["home"]), MPLCONFIGDIR=str(folders["mpl"]),
               MPLBACKEND="Agg", PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, str(ROOT / "train.py"), "--timesteps", "512", "--n-envs", "2",
                           "--eval-episodes", "1", "--eval-every", "1000000", "--out", "run", "--no-progress"],
                          cwd=folders["cwd"], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    left = {name: sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))
            for name, folder in folders.items() if name != "mpl"}
    assert left["tmp"] == [] and left["home"] == [], left
    assert {p.split("/")[0] for p in left["cwd"]} == {"run"}, left["cwd"]
