"""The docs pages (docs/*.md, the site that mkdocs.yml builds): every Python block
runs as pasted into a fresh interpreter, the site builds with ``mkdocs build
--strict``, every command they name exists, and the training tables are what
``python train.py`` printed (the runs' eval.json files are kept in docs/)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from readme_text import DOCS, README_PATH, ROOT, python_blocks, run_alone, table_after  # noqa: E402

PAGES = sorted(DOCS.glob("*.md"))
BLOCKS = [(page, k, block) for page in PAGES for k, block in enumerate(python_blocks(page.read_text()))]
#: The packages of this repository whose ``python -m`` commands the pages name.
OWN_PACKAGES = ("bicycle_env", "agents")


def test_the_pages_have_python_blocks():
    assert len(BLOCKS) >= 10
    assert {"environments.md", "vehicles.md", "roads.md", "vector.md", "clients.md"} <= {
        page.name for page, _, _ in BLOCKS}


@pytest.mark.parametrize("page, k, block", BLOCKS, ids=[f"{page.stem}-block{k + 1}" for page, k, _ in BLOCKS])
def test_docs_block_runs_alone(page, k, block, tmp_path):
    done = run_alone(block, tmp_path)
    assert done.returncode == 0, f"{page.name}, block {k + 1}:\n{done.stderr}"


def test_the_site_builds_strict(tmp_path):
    for module, package in (("mkdocs", "mkdocs"), ("material", "mkdocs-material"),
                            ("mkdocstrings_handlers.python", "mkdocstrings[python]")):
        pytest.importorskip(module, reason=f"{package} is not installed (pip install -e '.[docs]')")
    site = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert done.returncode == 0, done.stderr
    assert (site / "index.html").is_file() and (site / "api" / "index.html").is_file()
    # the API page holds each public module's objects with their docstrings
    api = (site / "api" / "index.html").read_text()
    for anchor in ("bicycle_env.envs.single_env.BicyclePlanarEnv", "bicycle_env.envs.vector_env.BicyclePlanarVectorEnv",
                   "bicycle_env.envs.spec.LaneKeepingSpec", "bicycle_env.vehicle.params.VehicleParams",
                   "bicycle_env.roads.road.Road"):
        assert f'id="{anchor}"' in api, anchor
    assert "The lane-keeping task as data" in api  # bicycle_env.envs.spec's docstring


def _commands(text: str) -> tuple[set[str], set[str]]:
    """The ``python -m MODULE`` modules and ``python PATH.py`` scripts a page names."""
    modules = set(re.findall(r"python -m ([A-Za-z_][\w.]*)", text))
    scripts = set(re.findall(r"python ((?:[\w-]+/)*[\w-]+\.py)\b", text))
    return modules, scripts


#: The measured tables the benchmarks write, which the pages include (``--8<--``).
RESULTS = sorted((DOCS / "results").glob("*.md"))


@pytest.mark.parametrize("page", [README_PATH] + PAGES + RESULTS,
                         ids=lambda page: page.relative_to(ROOT).as_posix())
def test_every_command_a_page_names_exists(page):
    modules, scripts = _commands(page.read_text())
    for module in sorted(modules):
        if module.split(".")[0] not in OWN_PACKAGES:
            continue
        path = ROOT.joinpath(*module.split("."))
        assert path.with_suffix(".py").is_file() or (path / "__main__.py").is_file(), \
            f"{page.name} names python -m {module}, which does not exist"
    for script in sorted(scripts):
        assert (ROOT / script).is_file(), f"{page.name} names python {script}, which does not exist"


def test_the_command_finder_sees_the_commands():
    modules, scripts = _commands("run `python -m bicycle_env.roads X` and python benchmarks/soak.py --x\n"
                                 "python train.py")
    assert modules == {"bicycle_env.roads"} and scripts == {"benchmarks/soak.py", "train.py"}


@pytest.mark.parametrize("command, eval_json", [
    ("Printed by `python train.py` (defaults", "docs/eval_linear.json"),
    ("Printed by `python train.py --tire nonlinear`", "docs/eval_nonlinear.json"),
])
def test_training_tables_are_what_train_py_printed(command, eval_json):
    pytest.importorskip("stable_baselines3")
    import train
    from agents.evaluate import format_table

    page = DOCS / "training.md"
    report = json.loads((ROOT / eval_json).read_text())
    assert report["status"] == "complete" and report["steps_run"] == report["num_timesteps"]
    assert table_after(command, page) == format_table(report["agents"], markdown=True).splitlines()
    assert f"    {train.summary_line(report)}" in page.read_text().splitlines()


def test_the_layout_page_has_a_row_for_every_module():
    """docs/layout.md is the tree: every module of bicycle_env/ (a floor's __init__ by
    the floor's own row) is named in it, and it names no module that is gone."""
    package = ROOT / "bicycle_env"
    text = (DOCS / "layout.md").read_text()
    named = set(re.findall(r"`((?:[a-z0-9_]+/)+[a-z0-9_]+\.py)`", text)) | {
        f"{floor}/__init__.py" for floor in re.findall(r"\*\*`([a-z_]+)/`\*\*", text)}
    modules = {path.relative_to(package).as_posix() for path in package.rglob("*.py")}
    assert sorted(modules - named - {"__init__.py"}) == [], "modules without a row"
    # a path under the package, or one of the repository (examples/rllib_cluster.py)
    gone = [path for path in named if path not in modules and not (ROOT / path).is_file()]
    assert sorted(gone) == [], "rows of modules that are gone"


RUNS = "docs/training_runs"
#: The roads task's runs of seeds 0, 1, 2 (seed 0 is the page's main run).
SEED_REPORTS = ("real_roads_linear.json", "real_roads_seed1.json", "real_roads_seed2.json")
ROADS_RUNS = [(f"{RUNS}/real_roads_linear.md", f"{RUNS}/real_roads_linear.json"),
              (f"{RUNS}/real_roads_nonlinear_distribution.md", f"{RUNS}/real_roads_nonlinear_distribution.json")]


@pytest.mark.parametrize("table, report_json", ROADS_RUNS)
def test_roads_tables_are_what_the_roads_run_wrote(table, report_json):
    """Each included roads-run table is the Markdown of that run's real_roads.json,
    and the page includes it."""
    pytest.importorskip("stable_baselines3")
    import train

    report = json.loads((ROOT / report_json).read_text())
    assert report["task"] == "roads" and report["steps_run"] >= 12_000_000
    assert (ROOT / table).read_text() == train.roads_markdown(report)
    assert f'--8<-- "{table}"' in (DOCS / "training.md").read_text()


def test_the_seed_spread_is_the_runs_own():
    """Each row of the roads task's seed table is agents.real_roads.spread_row of that
    seed's real_roads.json (seed 0 is the page's main run)."""
    from agents.real_roads import SPREAD_HEADER, spread_row

    lines = (ROOT / RUNS / "real_roads_seeds.md").read_text().splitlines()
    assert lines[:2] == SPREAD_HEADER.splitlines()
    assert lines[2:] == [spread_row(seed, json.loads((ROOT / RUNS / name).read_text()))
                         for seed, name in enumerate(SEED_REPORTS)]


def test_the_seed_spread_against_the_mpc_at_ppos_target_speed_is_the_runs_own():
    """The seed table against the MPC driven with --speed-lead-time 0 (the target speed
    the roads task asks PPO for) is spread_row of each seed's real_roads.json with the
    MPC rows of that command's --json file, and the page includes it."""
    from agents.real_roads import SPREAD_HEADER, spread_row, with_mpc_rows

    baselines = json.loads((ROOT / RUNS / "real_roads_baselines_lead0.json").read_text())
    assert baselines["speed_lead_time"] == 0.0 and baselines["roads"] == "task"
    table = f"{RUNS}/real_roads_seeds_mpc_lead0.md"
    lines = (ROOT / table).read_text().splitlines()
    assert lines[:2] == SPREAD_HEADER.splitlines()
    reports = [json.loads((ROOT / RUNS / name).read_text()) for name in SEED_REPORTS]
    assert lines[2:] == [spread_row(seed, report, baselines["rows"]) for seed, report in enumerate(reports)]
    assert f'--8<-- "{table}"' in (DOCS / "training.md").read_text()
    with pytest.raises(ValueError, match="no row for Monza"):
        with_mpc_rows(reports[0]["rows"], [r for r in baselines["rows"] if not r["road"].startswith("Monza")])


def test_the_spread_command_writes_the_table_against_given_mpc_rows(tmp_path, capsys):
    """python -m agents.real_roads --spread DIR --mpc-rows FILE --table OUT, on a run
    folder holding seed 0's files: the docs' first row; a file short of a road is a
    usage error."""
    from agents import real_roads

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"args": {"seed": 0}}))
    (run / "real_roads.json").write_text((ROOT / RUNS / "real_roads_linear.json").read_text())
    out = tmp_path / "table.md"
    lead0 = str(ROOT / RUNS / "real_roads_baselines_lead0.json")
    assert real_roads.main(["--spread", str(run), "--mpc-rows", lead0, "--table", str(out)]) == 0
    assert out.read_text().splitlines() == (ROOT / RUNS / "real_roads_seeds_mpc_lead0.md").read_text().splitlines()[:3]
    short = tmp_path / "short.json"
    rows = json.loads((ROOT / RUNS / "real_roads_baselines_lead0.json").read_text())["rows"]
    short.write_text(json.dumps({"roads": "task", "tire": "linear",
                                 "rows": [r for r in rows if not r["road"].startswith("Spa")]}))
    other_tire = tmp_path / "other"
    other_tire.mkdir()
    (other_tire / "config.json").write_text(json.dumps({"args": {"seed": 0}}))
    (other_tire / "real_roads.json").write_text((ROOT / RUNS / "real_roads_nonlinear_distribution.json").read_text())
    for argv, says in (([str(run), "--mpc-rows", str(short)], "no row for Spa (closed)"),
                       ([str(run), "--mpc-rows", str(ROOT / "README.md")], "is not an agents.real_roads --json file"),
                       ([str(run), str(other_tire), "--mpc-rows", lead0], "on the nonlinear tire"),
                       ([str(run), "--ppo", str(run)], "--ppo and --speed-lead-time do not go with it"),
                       ([str(run), "--speed-lead-time", "1"], "--ppo and --speed-lead-time do not go with it")):
        with pytest.raises(SystemExit) as refused:
            real_roads.main(["--spread", *argv])
        assert refused.value.code == 2 and says in capsys.readouterr().err, argv
