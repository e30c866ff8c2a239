"""Every command line of the project: ``--help`` states each option's default, a
bad value is refused by argparse (exit status 2, the last line ``... error: ...``,
no traceback) before any work starts, and so is a missing extra (exit status 2, one
line naming the modules and the extra to install, no output folder made).

The commands run in this process through ``runpy`` with ``sys.argv`` set, exactly as
``python FILE`` / ``python -m MODULE`` would run them."""

from __future__ import annotations

import importlib.util
import os
import re
import runpy
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DATA = str(ROOT / "bicycle_env" / "data")
TRACK = str(ROOT / "bicycle_env" / "data" / "tracks" / "Norisring.csv")
MAP = str(ROOT / "bicycle_env" / "data" / "opendrive" / "e6mini.xodr")

TRAIN = {"stable_baselines3": "train", "torch": "train", "tensorboard": "train", "scipy": "train",
         "matplotlib": "train"}
#: command -> (how runpy runs it, the modules it checks for first -> the extra of each)
COMMANDS = {
    "train.py": ("path", {**TRAIN, "osqp": "train"}),  # the roads task's MPC teacher
    "agents.evaluate": ("module", {"scipy": "train", "stable_baselines3": "train", "torch": "train",
                                   "matplotlib": "train", "pygame": "train"}),
    "bicycle_env.studies.report": ("module", {"matplotlib": "plot"}),
    "bicycle_env.roads": ("module", {"matplotlib": "plot"}),
    "bicycle_env.vehicle": ("module", {}),
    "agents.real_roads": ("module", {"scipy": "train", "osqp": "train"}),
    "agents.robustness": ("module", TRAIN),
    "benchmarks/step_throughput.py": ("path", {}),
    "benchmarks/vector_throughput.py": ("path", {}),
    "benchmarks/soak.py": ("path", {"pygame": "render"}),
    "benchmarks/render_throughput.py": ("path", {"pygame": "render"}),
    "benchmarks/ppo_wall_time.py": ("path", {"stable_baselines3": "train", "torch": "train"}),
    "benchmarks/native_throughput.py": ("path", {}),
    "benchmarks/native_profile.py": ("path", {}),
    "benchmarks/real_roads.py": ("path", {"scipy": "maps"}),
    "benchmarks/ab_commits.py": ("path", {}),
    "benchmarks/compile_time.py": ("path", {}),
    "benchmarks/shared_machine.py": ("path", {}),
    "examples/rllib_cluster.py": ("path", {}),  # its own check (below)
}
#: Arguments that make each command that writes write under the working directory
#: (a default output folder where it has one), for the missing-extra test.
WRITING_ARGV = {
    "train.py": ["--timesteps", "10"],
    "bicycle_env.studies.report": ["--out", "report"],
    "bicycle_env.roads": [MAP, "--out", "roads/map.png"],
    "agents.robustness": ["--timesteps", "10", "--roads", "1"],
    "benchmarks/soak.py": ["--steps", "10", "--frames", "1", "--json", "soak/x.json"],
    "benchmarks/render_throughput.py": ["--renders", "1", "--repeats", "1", "--json", "render/x.json"],
    "benchmarks/ppo_wall_time.py": ["--timesteps", "10", "--json", "ppo/x.json"],
}

BAD_VALUES = {
    "train.py": [["--timesteps", "0"], ["--eval-every", "0"], ["--threads", "0"], ["--out", "/dev/null/x"],
                 ["--n-envs", "-2"], ["--seed", "x"], ["--task", "circuits"]],
    "agents.evaluate": [["/nonexistent/run"], [".", "--episodes", "0"], [".", "--seed-start", "-1"],
                        [".", "--tire", "square"]],
    "bicycle_env.studies.report": [["--out", "/tmp/x", "--speed", "-5"], ["--out", "/tmp/x", "--speed", "0"],
                           ["--out", "/tmp/x", "--speed", "nan"], ["--out", "/tmp/x", "--speed", "200"],
                           ["--out", "/dev/null/x"], ["--out", "/tmp/x", "--mass", "-1"], ["--speed", "20"],
                           ["--out", "/tmp/x", "--vehicle", "nosuch"],
                           ["--out", "/tmp/x", "--vehicle", "ford_escort", "--drag-area", "-1"]],
    "bicycle_env.roads": [["/nonexistent/map.xodr", "--out", "/tmp/x.png"], [DATA, "--out", "/tmp/x.png"],
                          [str(ROOT / "README.md"), "--out", "/tmp/x.png"],
                          [TRACK], [TRACK, "--out", "/tmp/x.notanimage"], [TRACK, "--out", "/dev/null/x.png"],
                          [MAP, "--out", "/tmp/x.png", "--lane-id", "0"],
                          [MAP, "--out", "/tmp/x.png", "--lane-id", "70"],
                          [MAP, "--out", "/tmp/x.png", "--road-id", "999"],
                          [MAP, "--out", "/tmp/x.png", "--route", "0,999"]],
    "bicycle_env.vehicle": [["--preset", "report"], ["extra"]],
    "agents.real_roads": [["--held-out", "-1"], ["--held-out", "1.5"], ["--tire", "square"],
                          ["--ppo", "/nonexistent/run"], ["--ppo", str(ROOT / "tests")], ["--roads", "all"],
                          ["--json", "/"], ["--speed-lead-time", "-1"], ["--speed-lead-time", "x"],
                          ["--mpc-rows", "/nonexistent.json"], ["--mpc-rows", str(ROOT / "README.md")],
                          ["--workers", "0"]],
    "agents.robustness": [["--timesteps", "0"], ["--roads", "0"], ["--roads", "x"], ["--seed", "-1"],
                          ["--out", "/dev/null/x"], ["--json", "/"], ["--plot", "/dev/null/x.png"],
                          ["--threads", "0"]],
    "benchmarks/step_throughput.py": [["--steps", "0"], ["--repeats", "-1"], ["--json", "/dev/null/x.json"]],
    "benchmarks/vector_throughput.py": [["--repeats", "0"], ["--json", "/"]],
    "benchmarks/render_throughput.py": [["--num-envs", "0"], ["--renders", "-3"], ["--repeats", "x"],
                                        ["--json", "/dev/null/x.json"]],
    "benchmarks/soak.py": [["--steps", "0"], ["--frames", "-1"], ["--max-growth-mb", "nan"]],
    "benchmarks/ppo_wall_time.py": [["--timesteps", "0"], ["--n-envs", "0"], ["--n-steps", "1.5"],
                                    ["--sweep", "0,8"], ["--sweep", "8,x"], ["--rollout", "0"]],
    "benchmarks/native_throughput.py": [["--num-envs", "0"], ["--num-envs", "4096", "-8"], ["--rounds", "0"],
                                        ["--repeats", "-1"], ["--ids", "NoSuchEnv-v0"], ["--policies", "ppo"]],
    "benchmarks/native_profile.py": [["--steps", "0"], ["--top", "-1"], ["--frequency", "x"],
                                     ["--env-id", "NoSuchEnv-v0"], ["--num-envs", "0"]],
    "benchmarks/real_roads.py": [["--tracks", "Monza"], ["extra"]],
    "benchmarks/shared_machine.py": [["--num-envs", "0"], ["--rounds", "-1"], ["--json", "/dev/null/x.json"]],
    "benchmarks/compile_time.py": [["--top", "0"], ["--ids"], ["--json", "/dev/null/x.json"]],
    "benchmarks/ab_commits.py": [[], ["HEAD", "--rounds", "0"], ["no-such-revision-xyz"],
                                 ["HEAD", "--json", "/dev/null/x.json"], ["HEAD", "--env-id", "NoSuchEnv-v0"]],
    "examples/rllib_cluster.py": [["--iterations", "0"], ["--lr", "-1"], ["--num-env-runners", "-1"],
                                  ["--train-batch", "1024", "--minibatch", "2048"]],
}


def run_command(command: str, argv: list[str], monkeypatch) -> int:
    """Run ``command`` with ``argv`` as ``__main__``; its exit status."""
    how, needs = COMMANDS[command]
    for module in needs:
        pytest.importorskip(module)
    monkeypatch.setattr(sys, "argv", [command, *argv])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # runpy: module already imported
        try:
            if how == "module":
                runpy.run_module(command, run_name="__main__", alter_sys=False)
            else:
                monkeypatch.syspath_prepend(str((ROOT / command).parent))
                runpy.run_path(str(ROOT / command), run_name="__main__")
        except SystemExit as exit_:
            return exit_.code if isinstance(exit_.code, int) else 1
    return 0


MAIN_GUARD = re.compile(r"""^if __name__ == ["']__main__["']:""", re.MULTILINE)


def command_lines() -> set[str]:
    """Every command line in the tree: the scripts at the top, in benchmarks/ and in
    examples/ with a ``__main__`` guard (by path), and the modules of the packages
    that ``python -m`` runs, a ``__main__`` guard or a ``__main__.py`` (by name)."""
    found = set()
    for pattern in ("*.py", "benchmarks/*.py", "examples/*.py"):
        found |= {str(p.relative_to(ROOT)) for p in ROOT.glob(pattern) if MAIN_GUARD.search(p.read_text())}
    for package in ("bicycle_env", "agents"):
        for path in (ROOT / package).rglob("*.py"):
            module = path.relative_to(ROOT).with_suffix("")
            if path.name == "__main__.py":
                found.add(".".join(module.parts[:-1]))
            elif MAIN_GUARD.search(path.read_text()):
                found.add(".".join(module.parts))
    return found


def test_the_finder_sees_each_kind_of_command_line():
    found = command_lines()
    assert {"train.py", "benchmarks/soak.py", "examples/rllib_cluster.py", "agents.evaluate",
            "bicycle_env.studies.report"} <= found
    assert "bicycle_env.envs.sb3" not in found  # says "__main__" in a docstring, has no guard


def test_every_command_line_is_listed():
    found = command_lines()
    assert found <= set(COMMANDS), sorted(found - set(COMMANDS))
    assert set(COMMANDS) <= found, sorted(set(COMMANDS) - found)  # no stale entry
    assert set(BAD_VALUES) == set(COMMANDS)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_shows_every_default(command, monkeypatch, capsys):
    assert run_command(command, ["--help"], monkeypatch) == 0
    text = capsys.readouterr().out
    usage, _, options = text.partition("\n\n")
    required = set(re.findall(r"--[\w-]+", re.sub(r"\[[^\]]*\]", "", usage)))
    # one block per option: its header line ("  --name METAVAR  help") and continuation lines
    blocks = re.split(r"\n(?=  -)", options)
    for block in blocks:
        header = re.match(r"\s+(?:-\w, )?(--[\w-]+)( [A-Z_{][^ ]*)?", block)
        if header is None or header.group(2) is None or header.group(1) in required:
            continue  # a flag without a value, or a required option
        assert "default" in block, f"{command}: {block.strip()}"


@pytest.mark.parametrize("command, argv", [(c, a) for c, cases in BAD_VALUES.items() for a in cases],
                         ids=lambda v: " ".join(v) if isinstance(v, list) else v)
def test_bad_values_are_refused_with_one_line(command, argv, monkeypatch, capsys):
    assert run_command(command, argv, monkeypatch) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert re.match(r"^\S.*: error: ", err.strip().splitlines()[-1]), err


def test_rllib_example_without_ray_names_the_install_command(tmp_path):
    # A 'ray' that cannot be imported, whether or not Ray is installed here.
    (tmp_path / "ray").mkdir()
    (tmp_path / "ray" / "__init__.py").write_text(
        "raise ModuleNotFoundError(\"No module named 'ray'\", name='ray')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    done = subprocess.run([sys.executable, str(ROOT / "examples" / "rllib_cluster.py"), "--iterations", "1"],
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode != 0
    assert "Traceback" not in done.stderr
    assert 'pip install -e ".[rllib]"' in done.stderr


# --- a missing extra: one line and exit status 2, before any work ----------------------------

def prog_of(command: str) -> str:
    """How the command names itself in its messages (argparse's prog)."""
    return command if command.endswith(".py") else f"python -m {command}"


@pytest.mark.parametrize("command, module", [(c, m) for c, (_, needs) in COMMANDS.items() for m in needs])
def test_a_missing_extra_is_named_before_any_work(command, module, tmp_path, monkeypatch, capsys):
    real_find_spec = importlib.util.find_spec

    def find_spec(name, *args, **kwargs):
        return None if name.split(".")[0] == module else real_find_spec(name, *args, **kwargs)

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    assert run_command(command, WRITING_ARGV.get(command, ["--help"]), monkeypatch) == 2
    extra = COMMANDS[command][1][module]
    assert capsys.readouterr().err.strip().splitlines() == [
        f'{prog_of(command)} needs {module}: pip install "bicycle-env[{extra}]"']
    assert list(tmp_path.iterdir()) == []  # no output folder, no runs/


def test_the_roads_command_names_scipy_for_a_track(tmp_path, monkeypatch, capsys):
    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a, **k: None if name == "scipy" else real_find_spec(name, *a, **k))
    out = tmp_path / "track.png"
    assert run_command("bicycle_env.roads", [TRACK, "--out", str(out)], monkeypatch) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        'python -m bicycle_env.roads needs scipy: pip install "bicycle-env[maps]"']
    assert not out.exists()


def test_several_missing_modules_are_named_in_one_line(monkeypatch, capsys):
    from bicycle_env.common.cli import require_extras

    with pytest.raises(SystemExit) as refused:
        require_extras("prog", {"no_such_module_a": "plot", "numpy": "core", "no_such_module_b": "render",
                                "no_such_module_c": "plot"})
    assert refused.value.code == 2
    assert capsys.readouterr().err == ('prog needs no_such_module_a, no_such_module_b, no_such_module_c: '
                                       'pip install "bicycle-env[plot,render]"\n')
    require_extras("prog", {"numpy": "core"})  # all there: nothing happens


#: Run a command as ``python -m``/``python FILE`` would, with the top-level modules in
#: BLOCKED not importable (a meta path finder that refuses them, installed first).
BLOCKED_RUN = """
import runpy, sys
BLOCKED = set(sys.argv[1].split(","))
class Blocker:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None
sys.meta_path.insert(0, Blocker())
how, command = sys.argv[2], sys.argv[3]
sys.argv = [command, *sys.argv[4:]]
if how == "import":
    __import__(command)
elif how == "module":
    runpy.run_module(command, run_name="__main__", alter_sys=True)
else:
    sys.path.insert(0, str(__import__("pathlib").Path(command).parent))
    runpy.run_path(command, run_name="__main__")
"""


def run_blocked(blocked: str, how: str, command: str, *argv: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    target = str(ROOT / command) if how == "path" else command
    return subprocess.run([sys.executable, "-c", BLOCKED_RUN, blocked, how, target, *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("command", ["train.py", "agents.evaluate", "agents.real_roads", "agents.robustness"])
def test_without_scipy_the_agents_commands_fail_in_one_line(command, tmp_path):
    # The real import chain (agents/__init__, the controllers' scipy), in a process of its own.
    how = COMMANDS[command][0]
    done = run_blocked("scipy", how, command, *WRITING_ARGV.get(command, [str(tmp_path)]), cwd=tmp_path)
    assert done.returncode == 2, done.stderr[-2000:]
    assert done.stderr.strip().splitlines() == [f'{prog_of(command)} needs scipy: pip install "bicycle-env[train]"']
    assert list(tmp_path.iterdir()) == []


def test_importing_the_controllers_without_scipy_names_the_extra(tmp_path):
    done = run_blocked("scipy", "import", "agents.controllers", cwd=tmp_path)
    assert done.returncode == 1
    last = done.stderr.strip().splitlines()[-1]
    assert last == 'ImportError: agents.controllers needs scipy: pip install "bicycle-env[train]"', last
    assert "ModuleNotFoundError: No module named 'scipy'" in done.stderr  # the cause, chained
    # ``import agents`` itself needs no extra.
    assert run_blocked("scipy", "import", "agents", cwd=tmp_path).returncode == 0
