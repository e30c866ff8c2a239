"""README.md as the tests read it: its text and the tables it quotes."""

from __future__ import annotations

from pathlib import Path

README_PATH = Path(__file__).resolve().parents[1] / "README.md"


def table_after(marker: str, text: str | None = None) -> list[str]:
    """The lines of the first Markdown table after the README line containing ``marker``."""
    lines = (README_PATH.read_text() if text is None else text).splitlines()
    start = next(k for k, line in enumerate(lines) if marker in line)
    table = []
    for line in lines[start + 1:]:
        if line.startswith("|"):
            table.append(line)
        elif table:
            break
    assert table, f"no table after {marker!r} in README.md"
    return table
