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
