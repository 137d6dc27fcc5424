"""One source for every setting: flags generated from the job configs, config files, reruns
from a run's config.json, and the same layout of config.json for every job."""

import dataclasses
import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from warp_sro import cli, jobs
from warp_sro.base import config

ROOT = Path(__file__).resolve().parents[2]
SG = ["--env", "grid-1", "--k", "2", "--sr-updates", "20000", "--option-steps", "10000", "--quiet", "--no-rrd"]


def _fields(cls, prefix=""):
    out = set()
    for f in dataclasses.fields(cls):
        t = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if dataclasses.is_dataclass(t):
            out |= _fields(type(t), f"{prefix}{f.name}.")
        else:
            out.add(prefix + f.name)
    return out


@pytest.mark.parametrize("job", list(jobs.JOBS))
def test_every_field_has_a_flag_and_every_flag_a_field(job):
    mod = jobs.get(job)
    # a job's command line takes --resume only if it resumes, --workers and --address only if it shards
    hidden = ({"resume"} if not mod.resumable else set()) | ({"workers", "address", "save_learners"} if not mod.sharded
                                                             else set())  # evaluate and reproduce keep learners
    hidden |= {"on_eval"}  # a callback for sweeps (tyro.conf.Suppress), not a flag
    fields = _fields(mod.config) | (_fields(jobs.RunOptions) - hidden)
    flags = cli.flags(job)
    as_flag = {"--" + f.replace("_", "-") for f in fields}
    positive = {f for f in flags if not f.startswith("--no-") or f[5:] and "--" + f[5:] not in flags}
    assert as_flag == positive, (sorted(as_flag ^ positive))
    for old, new in mod.aliases.items():  # every earlier flag name leads to a flag that exists
        assert (new if isinstance(new, str) else new[0]) in flags, (old, new)


def test_config_file_and_flags_override_it(tmp_path):
    toml = tmp_path / "exp.toml"
    toml.write_text('env = "grid-2"\npairs = 7\nmethods = ["q", "sr-nu"]\n[sr]\ngamma = 0.9\n[smdp]\nlr = 0.1\n')
    cfg, opts = cli.parse("evaluate", ["--config", str(toml), "--pairs", "9", "--out", "x"])
    assert (cfg.env, cfg.pairs, cfg.methods, cfg.sr.gamma, cfg.smdp.lr) == ("grid-2", 9, ("q", "sr-nu"), 0.9, 0.1)
    assert opts.out == "x"
    yml = tmp_path / "exp.yaml"
    yml.write_text("env: grid-3\nsr:\n  updates: 1000\n")
    cfg, _ = cli.parse("subgoals", ["--config", str(yml)])
    assert cfg.env == "grid-3" and cfg.sr.updates == 1000


def test_unknown_setting_in_a_file_names_it(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sr]\ngama = 0.9\n")
    assert cli.main(["evaluate", "--config", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "sr.gama" in err and "gamma" in err
    assert not (tmp_path / "x").exists()


def test_rerun_from_config_json_gives_the_same_bytes(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert cli.main(["subgoals", *SG, "--seed", "4", "--out", str(a)]) == 0
    assert cli.main(["subgoals", "--config", str(a / "config.json"), "--out", str(b), "--quiet", "--no-rrd"]) == 0
    ja, jb = (json.loads((p / "config.json").read_text()) for p in (a, b))
    assert ja["config"] == jb["config"] and ja["config"]["seed"] == 4
    assert (a / "sr.npy").read_bytes() == (b / "sr.npy").read_bytes()
    sa, sb = (json.loads((p / "subgoals.json").read_text()) for p in (a, b))
    sa.pop("seconds"), sb.pop("seconds")
    assert sa == sb


def test_config_json_has_one_layout(tmp_path):
    assert cli.main(["subgoals", *SG, "--out", str(tmp_path / "a")]) == 0
    rec = json.loads((tmp_path / "a" / "config.json").read_text())
    assert set(rec) == {"job", "config", "device", "command_line", "run", "versions", "git_commit", "maps"}
    assert rec["command_line"].startswith("warp-sro") or rec["command_line"]
    for name in ("warp-lang", "mujoco", "mujoco-warp", "torch", "numpy", "rerun-sdk", "python"):
        assert name in rec["versions"]
    assert config.from_dict(jobs.get("subgoals").config, rec["config"]).k == 2


def test_version_flag(capsys):
    import warp_sro

    assert cli.main(["--version"]) == 0
    assert warp_sro.__version__ in capsys.readouterr().out


def test_readme_command_lines_still_parse():
    """Every `warp-sro JOB ...` line of the README and the docs pages parses to a config that validates
    (the module list that tools/layout.py writes from the docstrings aside: it names commands, it
    gives none to run)."""
    lines = set()
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = re.sub(r"<!-- layout: modules start.*?<!-- layout: modules end[^>]*-->", "", page.read_text(), flags=re.S)
        found = set(re.findall(r"`(warp-sro (?:subgoals|evaluate|reproduce|incremental|fetch)(?: [^`]*)?)`", text))
        assert page.name != "README.md" or len(found) >= 5
        lines |= found
    import warp as wp

    for line in sorted(lines):
        argv = line.split()[1:]
        job = argv[0]
        if "--config" in argv or any(re.fullmatch(r"[A-Z_]+", a) for a in argv):  # the reader's file, a placeholder
            continue
        cfg, opts = cli.parse(job, argv[1:])
        if "--e" in argv and argv[argv.index("--e") + 1] == "-1":  # the README's example of a refusal
            with pytest.raises(config.ConfigError, match="e = -1.0: must be a finite number"):
                jobs.module(job).prepare(cfg)
            continue
        if str(cfg.device).startswith("cuda") and wp.get_cuda_device_count() == 0:
            cfg = dataclasses.replace(cfg, device="cpu")
        jobs.module(job).prepare(cfg)


def _python_example(page: Path, heading: str) -> dict:
    """Run the first ```python block after ``heading`` on ``page`` as written; its variables."""
    section = page.read_text().split(heading, 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    scope = {}
    exec(compile(code, str(page.relative_to(ROOT)), "exec"), scope)
    return scope


def test_python_api_example_in_the_readme_runs():
    """The README's "Python API" example, run as written."""
    res = _python_example(ROOT / "README.md", "## Python API")["result"]
    assert set(res["methods"]) == {"q", "sr-nu", "sr-ae"}
    assert res["curves"].shape == (3, 2, 8) and np.isfinite(res["curves"]).all()


def test_python_api_example_in_the_docs_runs():
    """docs/getting-started.md's example (options of your own beside SR-options), run as written."""
    res = _python_example(ROOT / "docs" / "getting-started.md", "## The Python API in one example")["result"]
    assert set(res["methods"]) == {"q", "sr-nu", "corners-nu"}
    assert res["curves"].shape == (3, 2, 8) and np.isfinite(res["curves"]).all()


@pytest.mark.parametrize("field, value", [("e", 1e308), ("e", float("inf")), ("e", 3.5e38), ("e", 1e-50),
                                          ("smdp.gamma", 0.99999999999), ("smdp.goal_reward", 1e39),
                                          ("sr.alpha", 1e-46), ("smdp.lr", -1e300)])
def test_float_settings_are_checked_in_float32(field, value):
    """The kernels compute in float32: a value that is inf there, or that rounds onto an open end
    of its range (0 for a value that must be > 0, 1 for a gamma < 1), is refused like inf."""
    from warp_sro.tabular.evaluate import EvaluateConfig

    cfg = config.with_overrides(EvaluateConfig(), {field: value})
    with pytest.raises(config.ConfigError, match=rf"^{re.escape(field)} = {re.escape(repr(value))}: must be a finite "
                       r"number in .* in float32, the kernels' precision"):
        cfg.validate()


@pytest.mark.parametrize("field, value", [("e", 3.4e38), ("e", 1e-45), ("smdp.gamma", 0.9999999),
                                          ("smdp.goal_reward", 1e30)])
def test_float_settings_that_float32_holds_pass(field, value):
    from warp_sro.tabular.evaluate import EvaluateConfig

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning from the check itself
        config.with_overrides(EvaluateConfig(), {field: value}).validate()


def test_e_1e308_is_refused_on_the_command_line(tmp_path, capsys):
    out = tmp_path / "x"
    assert cli.main(["evaluate", "--env", "grid-1", "--pairs", "4", "--seeds", "1", "--steps", "40", "--evals", "2",
                     "--sr-updates", "2000", "--option-steps", "1000", "--e", "1e308", "--quiet", "--no-rrd",
                     "--out", str(out)]) == 2
    assert capsys.readouterr().err == ("warp-sro evaluate: error: e = 1e+308: must be a finite number in "
                                       "(0.0, 3.4028235e+38] in float32, the kernels' precision (or None for the "
                                       "paper's value)\n")
    assert not out.exists()
