"""README.md and the docs pages as the tests read them: their text and the tables
they quote."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README_PATH = ROOT / "README.md"
DOCS = ROOT / "docs"


def table_after(marker: str, source: str | Path | None = None) -> list[str]:
    """The lines of the first Markdown table after the line containing ``marker``, in
    ``source``: a page's path, its text, or (None) README.md."""
    if source is None:
        source = README_PATH
    name = source.name if isinstance(source, Path) else "the text"
    lines = (source.read_text() if isinstance(source, Path) else source).splitlines()
    start = next(k for k, line in enumerate(lines) if marker in line)
    table = []
    for line in lines[start + 1:]:
        if line.startswith("|"):
            table.append(line)
        elif table:
            break
    assert table, f"no table after {marker!r} in {name}"
    return table


def python_blocks(text: str) -> list[str]:
    """The fenced ```python blocks of a Markdown text, as a reader pastes them."""
    return re.findall(r"^```python\n(.*?)^```", text, re.M | re.S)


def bash_blocks(text: str) -> list[str]:
    """The fenced ```bash blocks of a Markdown text."""
    return re.findall(r"^```bash\n(.*?)^```", text, re.M | re.S)


def run_alone(block: str, cwd: Path) -> subprocess.CompletedProcess:
    """``block`` run by a fresh interpreter in ``cwd``, with the checkout importable, no
    display or sound device, and ``cwd`` as its temp folder: what a block writes with
    ``tempfile`` (the RecordVideo example's video) goes where the test's files go."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy",
           "MPLBACKEND": "Agg", "TMPDIR": str(cwd)}
    return subprocess.run([sys.executable, "-c", block], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)
