"""README.md is the front door: every Python block runs as pasted into a fresh
interpreter, CI runs exactly the test command it gives, and the training tables are
what ``python train.py`` printed (the runs' eval.json files are kept in docs/)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from readme_text import table_after  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
PYTHON_BLOCKS = re.findall(r"^```python\n(.*?)^```", README, re.M | re.S)
#: The README's test command (the second line of the "Two commands" block that starts
#: with "python -m pip install").
TEST_COMMAND = 'python -m pip install "torch==2.13.0" -e ".[test]" && python -m pytest -q'


def test_readme_has_python_blocks():
    assert len(PYTHON_BLOCKS) >= 3


@pytest.mark.parametrize("block", PYTHON_BLOCKS, ids=[f"block{k + 1}" for k in range(len(PYTHON_BLOCKS))])
def test_readme_block_runs_alone(block, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SDL_VIDEODRIVER": "dummy", "MPLBACKEND": "Agg"}
    done = subprocess.run([sys.executable, "-c", block], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr


def test_ci_runs_the_readme_test_command():
    assert TEST_COMMAND in README.splitlines()
    assert TEST_COMMAND in (ROOT / ".ci" / "run").read_text().splitlines()


@pytest.mark.parametrize("command, eval_json", [
    ("Printed by `python train.py` (defaults", "docs/eval_linear.json"),
    ("Printed by `python train.py --tire nonlinear`", "docs/eval_nonlinear.json"),
])
def test_training_tables_are_what_train_py_printed(command, eval_json):
    pytest.importorskip("stable_baselines3")
    import train
    from agents.evaluate import format_table

    report = json.loads((ROOT / eval_json).read_text())
    assert report["status"] == "complete" and report["steps_run"] == report["num_timesteps"]
    assert table_after(command) == format_table(report["agents"], markdown=True).splitlines()
    assert f"    {train.summary_line(report)}" in README.splitlines()


def test_train_docstring_and_readme_agree_on_the_run_time():
    doc = (ROOT / "train.py").read_text()
    quoted = re.search(r"python train\.py\s+# the default run: (about [^\n]+?) on 2 cores", doc).group(1)
    assert f"`python train.py` takes {quoted}" in " ".join(README.split())
