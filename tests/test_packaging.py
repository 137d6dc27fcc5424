"""The package as users meet it: ``python -m warp_sro``, one version string, a missing optional
extra refused in one line that names it (with no run folder left), and help screens that list
each job's choices and only the flags it takes."""

import importlib.metadata
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

import warp_sro
from warp_sro import cli, jobs

ROOT = Path(__file__).resolve().parent.parent

# A `python -c` prologue that makes the named top-level modules impossible to import, as in an
# environment installed without the extra that brings them.
BLOCK = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {blocked!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, Block())
from warp_sro.cli import main
sys.exit(main({argv!r}))
"""


def run_blocked(blocked: set[str], argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    code = BLOCK.format(blocked=sorted(blocked), argv=argv)
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_python_dash_m_prints_the_version():
    out = subprocess.run([sys.executable, "-m", "warp_sro", "--version"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == f"warp-sro {warp_sro.__version__}"


def test_the_version_is_written_in_one_place():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "version" not in project and "version" in project["dynamic"]
    assert importlib.metadata.version("warp-sro") == warp_sro.__version__


def test_py_typed_ships_with_the_package():
    assert (Path(warp_sro.__file__).parent / "py.typed").is_file()
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    assert "py.typed" in data["warp_sro"]


@pytest.mark.parametrize("blocked, argv, extra", [
    ({"torch", "mujoco", "mujoco_warp"}, ["fetch", "--worlds", "4"], "fetch"),
    ({"mujoco_warp"}, ["fetch"], "fetch"),
    ({"ray"}, ["sweep", "e_by_k"], "sweep"),
    ({"ray"}, ["evaluate", "--env", "grid-1", "--workers", "2"], "sweep"),
    ({"ray"}, ["reproduce", "--workers", "2"], "sweep"),
])
def test_a_missing_extra_is_one_line_naming_it_and_leaves_no_folder(tmp_path, blocked, argv, extra):
    out = tmp_path / "run"
    res = run_blocked(blocked, [*argv, "--out", str(out)], cwd=tmp_path)
    assert res.returncode == 2, res.stderr[-2000:]
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and f"pip install 'warp-sro[{extra}]'" in lines[0], res.stderr[-2000:]
    assert "Traceback" not in res.stderr
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == []


def help_screen(command: str, capsys, monkeypatch) -> str:
    monkeypatch.setenv("COLUMNS", "80")
    assert cli.main([command, "--help"]) == 0
    return capsys.readouterr().out


COMMANDS = [*jobs.JOBS, *cli.EXTRA]


@pytest.mark.parametrize("command", COMMANDS)
def test_help_screens_are_wrapped_and_their_groups_well_named(command, capsys, monkeypatch):
    text = help_screen(command, capsys, monkeypatch)
    long = [line for line in text.splitlines() if len(line) > 80]
    assert not long, long
    assert "options options" not in text
    assert "usage: warp-sro " + command in text


@pytest.mark.parametrize("job", list(jobs.JOBS))
def test_a_job_lists_only_the_run_flags_it_takes(job, capsys, monkeypatch):
    spec = jobs.get(job)
    text = help_screen(job, capsys, monkeypatch)
    flags = set(re.findall(r"(--[a-z][a-z0-9.-]*)", text))
    assert ("--resume" in flags) == spec.resumable
    assert ("--workers" in flags) == spec.sharded and ("--address" in flags) == spec.sharded
    for common in ("--out", "--force", "--no-rrd", "--quiet", "--device", "--seed"):
        assert common in flags, common
    if job in ("subgoals", "incremental", "fetch"):
        assert not spec.resumable and not spec.sharded  # the three: no --resume, no --workers


def test_string_choices_are_listed(capsys, monkeypatch):
    text = help_screen("evaluate", capsys, monkeypatch)
    assert text.count("{lowest,random,lowest-move}") == 2 and "{initiation,no-immediate}" in text
    assert "{reached,all}" in help_screen("incremental", capsys, monkeypatch)
    fetch = help_screen("fetch", capsys, monkeypatch)
    assert "{tanh,soft}" in fetch and "{position,all}" in fetch


def test_a_choice_outside_the_list_is_refused_by_the_parser(capsys):
    assert cli.main(["evaluate", "--smdp.tie-rule-train", "highest"]) == 2
    assert "highest" in capsys.readouterr().err


def test_committed_notebooks_carry_no_outputs():
    notebooks = sorted((ROOT / "examples").glob("*.ipynb"))
    assert notebooks
    for path in notebooks:
        nb = json.loads(path.read_text())
        dirty = [i for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code"
                 and (c.get("outputs") or c.get("execution_count") is not None)]
        assert not dirty, f"{path.name}: outputs committed in cells {dirty}; clear them"
