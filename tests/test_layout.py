"""The package's folders are floors: each module imports only its own floor and the
floors below it, with no import inside a function to dodge a circle, and no module
reads another's underscore names. Read from the source, so that a moved line that
breaks the rule fails here, not in a user's import."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "bicycle_env"
#: The floors, bottom first. ``__init__`` (the public API) sits on top of them all.
FLOORS = ("common", "vehicle", "roads", "core", "envs", "studies")
#: Imports that may stay inside a function: optional extras loaded on first use.
OPTIONAL_EXTRAS = {"matplotlib", "pygame", "scipy", "stable_baselines3", "torch", "moviepy", "cv2"}


def package_modules() -> list[Path]:
    return sorted(path for path in PACKAGE.rglob("*.py") if "data" not in path.parts)


def floor_of(path: Path) -> str:
    parts = path.relative_to(PACKAGE).parts
    return parts[0] if len(parts) > 1 else "__init__"


def imported_modules(path: Path) -> list[tuple[str, ast.stmt, bool]]:
    """(absolute dotted module, node, at module level) of each import in ``path``."""
    tree = ast.parse(path.read_text())
    package = ".".join(("bicycle_env",) + path.relative_to(PACKAGE).parent.parts)
    top_level = {id(node) for node in tree.body}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            found.append((module, node, id(node) in top_level))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                found.append((alias.name, node, id(node) in top_level))
    return found


def test_every_module_is_on_a_floor():
    strays = [str(path.relative_to(PACKAGE)) for path in package_modules() if floor_of(path) not in FLOORS
              and path.name != "__init__.py"]
    assert strays == []


@pytest.mark.parametrize("path", package_modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_go_down_only(path):
    floor = floor_of(path)
    allowed = set(FLOORS) if floor == "__init__" else set(FLOORS[: FLOORS.index(floor) + 1])
    for module, node, _ in imported_modules(path):
        if module and module.startswith("bicycle_env."):
            target = module.split(".")[1]
            assert target in allowed, f"{path.name}:{node.lineno} imports {module}, above its floor {floor!r}"


@pytest.mark.parametrize("path", package_modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_lazy_import_of_the_package(path):
    for module, node, top in imported_modules(path):
        if not top and not (module or "").startswith("__future__"):
            root = (module or "").split(".")[0]
            assert root in OPTIONAL_EXTRAS or root not in ("bicycle_env", ""), \
                f"{path.name}:{node.lineno} imports {module} inside a function"


@pytest.mark.parametrize("path", package_modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_module_reads_another_modules_private_names(path):
    for module, node, _ in imported_modules(path):
        if module and module.startswith("bicycle_env") and isinstance(node, ast.ImportFrom):
            private = [alias.name for alias in node.names if alias.name.startswith("_")]
            assert private == [], f"{path.name}:{node.lineno} imports {private} from {module}"


def test_the_floor_rule_catches_an_upward_import(tmp_path, monkeypatch):
    # The check itself: a vehicle module importing from the envs floor is refused.
    fake = PACKAGE / "vehicle" / "params.py"
    source = fake.read_text() + "\nfrom ..envs.spec import LaneKeepingSpec\n"
    probe = tmp_path / "bicycle_env" / "vehicle" / "params.py"
    probe.parent.mkdir(parents=True)
    probe.write_text(source)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", tmp_path / "bicycle_env")
    with pytest.raises(AssertionError, match="above its floor"):
        test_imports_go_down_only(probe)


AGENTS = PACKAGE.parent / "agents"


def script_imports(path: Path) -> list[str]:
    """``file:line imports train`` for each import of the ``train.py`` script in ``path``,
    at module level or inside a function."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names = [node.module or ""]
        else:
            continue
        found += [f"{path.name}:{node.lineno} imports {name}" for name in names
                  if name == "train" or name.startswith("train.")]
    return found


@pytest.mark.parametrize("path", sorted(AGENTS.glob("*.py")), ids=lambda p: p.name)
def test_agents_never_import_the_train_script(path):
    # train.py is the command; what it shares with the studies lives in agents.training.
    assert script_imports(path) == []


def test_the_train_script_rule_catches_a_lazy_import(tmp_path):
    probe = tmp_path / "robustness.py"
    probe.write_text((AGENTS / "robustness.py").read_text()
                     + "\n\ndef probe():\n    from train import RUN_FILES\n    return RUN_FILES\n")
    assert [line.split(" ", 1)[1] for line in script_imports(probe)] == ["imports train"]
