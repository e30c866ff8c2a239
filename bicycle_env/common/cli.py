"""Argument types, the help formatter and the extras check shared by every command
line of the project (``train.py``, the ``python -m`` modules of ``bicycle_env`` and
``agents``, ``benchmarks/*``, ``examples/*``).

A bad value is refused by argparse itself: one ``error:`` line naming the option and
the value, exit status 2, no traceback. Each type below is a plain function of the
command-line string, so argparse reports the ``ValueError`` it raises as
``argument --x: invalid <type> value``; :class:`ArgumentTypeError` carries a message
of its own.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import sys
from pathlib import Path
from typing import Mapping


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Keeps the description's line breaks (the module docstrings are the help) and
    appends ``(default: ...)`` to every option that takes a value, unless its help
    already says its default or it is required (argparse's documented hook for this
    is the help-string method overridden here)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text or action.required or action.nargs == 0:
            return text
        return super()._get_help_string(action)


#: The exit status of a command refused before any work (argparse's, for a bad value).
EXIT_USAGE = 2


def missing_modules(modules) -> list[str]:
    """The names in ``modules`` (top-level import names) that cannot be imported here,
    found without importing them (``importlib.util.find_spec``)."""
    missing = []
    for name in modules:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):  # a parent that fails, or sys.modules[name] = None
            found = False
        if not found:
            missing.append(name)
    return missing


def require_extras(prog: str, needs: Mapping[str, str]) -> None:
    """Refuse to start ``prog`` when a module it needs is not installed: one line on
    stderr naming the modules and the extra(s) that bring them, e.g.
    ``python -m bicycle_env.studies.report needs matplotlib: pip install "bicycle-env[plot]"``,
    and exit status 2, before any work (and before any output folder is made).

    ``needs`` maps each top-level module name to the extra of ``pyproject.toml`` that
    installs it. A command calls this first thing in ``main()`` (and, where its own
    module-level imports need an extra, before those imports)."""
    missing = missing_modules(needs)
    if not missing:
        return
    extras = list(dict.fromkeys(needs[name] for name in missing))
    print(f'{prog} needs {", ".join(missing)}: pip install "bicycle-env[{",".join(extras)}]"',
          file=sys.stderr)
    raise SystemExit(EXIT_USAGE)


def positive_int(text: str) -> int:
    """An integer >= 1."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    """An integer >= 0."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


def nonzero_int(text: str) -> int:
    """An integer other than 0 (e.g. an OpenDRIVE lane id: lane 0 is the centre line)."""
    value = _int(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f"must be a nonzero integer, got {text!r}")
    return value


def float_in(low: float, high: float, *, low_open: bool = True, unit: str = ""):
    """A finite float in ``(low, high]`` (``[low, high]`` with ``low_open=False``)."""
    opening = "(" if low_open else "["
    unit_text = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        above = value > low if low_open else value >= low
        if not (math.isfinite(value) and above and value <= high):
            raise argparse.ArgumentTypeError(
                f"must be a finite number in {opening}{low:g}, {high:g}]{unit_text}, got {text!r}")
        return value

    parse.__name__ = "number"
    return parse


def positive_float(text: str) -> float:
    """A finite float > 0."""
    return float_in(0.0, math.inf)(text)


def output_dir(text: str) -> Path:
    """A directory that exists or can be created: its nearest existing ancestor is a
    writable directory (nothing is created here)."""
    path = Path(text)
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        where = "is a file" if probe == path else f"cannot be created: {probe} is not a directory"
        raise argparse.ArgumentTypeError(f"{text!r} {where}")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text!r} cannot be written: {probe} is not writable")
    return path


def output_file(text: str) -> Path:
    """A file to write: not a directory, in a directory that exists or can be created."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a directory")
    output_dir(str(path.parent))
    return path


def existing_dir(text: str) -> Path:
    """A directory that exists."""
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is not a directory")
    return path


def existing_file(text: str) -> Path:
    """A file that exists (not a directory)."""
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text!r} does not exist")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text!r} is not a file")
    return path


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
