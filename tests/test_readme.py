"""README.md is the front door: at most 12 KB, every Python block runs as pasted
into a fresh interpreter, CI runs exactly the test command it gives, and every page it
links to exists. The docs pages it links to are tested in tests/test_docs.py."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from readme_text import python_blocks, run_alone  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
PYTHON_BLOCKS = python_blocks(README)
#: The README's test command (the second line of the "Two commands" block that starts
#: with "python -m pip install").
TEST_COMMAND = 'python -m pip install "torch==2.13.0" -e ".[test]" && python -m pytest -q -n auto --maxprocesses 4'
#: The front door's size limit [bytes] (issue 26: everything else lives in docs/).
MAX_README_BYTES = 12 * 1024


def test_readme_has_python_blocks():
    assert len(PYTHON_BLOCKS) >= 1


@pytest.mark.parametrize("block", PYTHON_BLOCKS, ids=[f"block{k + 1}" for k in range(len(PYTHON_BLOCKS))])
def test_readme_block_runs_alone(block, tmp_path):
    done = run_alone(block, tmp_path)
    assert done.returncode == 0, done.stderr


def test_ci_runs_the_readme_test_command():
    assert TEST_COMMAND in README.splitlines()
    assert TEST_COMMAND in (ROOT / ".ci" / "run").read_text().splitlines()


def test_the_run_time_of_train_py_is_given_in_the_readme_alone():
    """train.py's usage points to the README for the default run's time, which the
    README gives (one figure to keep true, not two that can disagree)."""
    doc = (ROOT / "train.py").read_text()
    assert re.search(r"python train\.py\s+# the default run \(its time: README\.md\)", doc)
    assert not re.search(r"about \d+ (s|min)", doc.split('"""')[1])
    assert re.search(r"`python train\.py` takes about \d+ seconds", " ".join(README.split()))


def test_readme_is_a_front_door():
    assert len(README.encode()) <= MAX_README_BYTES
    # one picture, and it is there
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", README)
    assert len(pictures) == 1 and (ROOT / pictures[0]).is_file(), pictures


def test_every_link_of_the_readme_leads_somewhere():
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README)
    local = [target for target in targets if not re.match(r"[a-z]+:", target)]
    assert local, "the README links to no page"
    missing = [target for target in local if not (ROOT / target).exists()]
    assert not missing, missing
    # every page but the site's home (docs/index.md, the site's own front door)
    pages = {path.relative_to(ROOT).as_posix() for path in (ROOT / "docs").glob("*.md")} - {"docs/index.md"}
    unlinked = sorted(pages - set(local))
    assert not unlinked, f"docs pages the README does not link to: {unlinked}"
