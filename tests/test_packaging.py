"""The package's metadata: MIT licence with its LICENSE file, and no torch pin (the
README's install command pins the CPU wheel this workplace serves; the package
itself must install beside any torch >= 2.1)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def all_requirements() -> list[str]:
    return PROJECT["dependencies"] + [r for extra in PROJECT["optional-dependencies"].values() for r in extra]


def test_licence_file_is_the_mit_licence_pyproject_names():
    assert PROJECT["license"] == {"text": "MIT"}
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License")
    assert "Permission is hereby granted, free of charge" in text


def test_metadata_does_not_pin_torch():
    torch = [r for r in all_requirements() if re.match(r"torch\b", r)]
    assert torch, "torch is a requirement of the train and test extras"
    for requirement in torch:
        assert "==" not in requirement and "<" not in requirement, requirement


def test_installed_metadata_does_not_pin_torch():
    metadata = pytest.importorskip("importlib.metadata")
    try:
        requires = metadata.requires("bicycle-env") or []
    except metadata.PackageNotFoundError:
        pytest.skip("bicycle-env is not installed (only on PYTHONPATH)")
    for requirement in requires:
        specifier = requirement.split(";")[0]  # the environment marker says 'extra == "train"'
        if re.match(r"torch\b", specifier):
            assert "==" not in specifier and "<" not in specifier, requirement


def test_readme_pins_torch_here_and_says_what_to_use_elsewhere():
    readme = (ROOT / "README.md").read_text()
    assert 'python -m pip install "torch==2.13.0" -e ".[train]" && python train.py' in readme
    assert "elsewhere any torch >= 2.1 will do" in readme
