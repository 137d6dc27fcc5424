"""Trackers (warp_sro.runs.tracking): TensorBoard event files in a run's tb/ hold the scalars of its
metrics.csv at the same steps, read back by tensorboard's own event reader; --no-tensorboard and
an environment without tensorboard write none; a resumed run writes no step twice; W&B in offline
mode gets the same scalars."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from interrupting import sigint_in_training

from warp_sro import cli
from warp_sro.runs import tracking

SG = ["subgoals", "--env", "grid-1", "--k", "2", "--sr-updates", "20000", "--option-steps", "10000", "--quiet",
      "--no-rrd"]
EV = ["evaluate", "--env", "grid-1", "--pairs", "5", "--seeds", "2", "--steps", "2000", "--evals", "6",
      "--checkpoint-every", "2", "--sr-updates", "50000", "--option-steps", "20000", "--quiet", "--no-rrd"]

needs_tb = pytest.mark.skipif(not tracking.installed("tensorboard"), reason="tensorboard is not installed")


def metrics(out: Path) -> list[tuple[str, int, float]]:
    return [(r["name"], int(r["step"]), float(r["value"])) for r in csv.DictReader((out / "metrics.csv").open())]


def events(out: Path) -> list[tuple[str, int, float]]:
    """Every scalar of the run's event files, by tensorboard's reader."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(out / tracking.TB_FOLDER))
    acc.Reload()
    # metrics.csv's scalars ("final/...": the headline numbers a finished run adds for the HParams view)
    return [(tag, e.step, e.value) for tag in acc.Tags()["scalars"] if not tag.startswith("final/")
            for e in acc.Scalars(tag)]


def same(a, b):
    a, b = sorted(a), sorted(b)
    assert [(n, s) for n, s, _ in a] == [(n, s) for n, s, _ in b]
    np.testing.assert_allclose([v for *_, v in a], [v for *_, v in b], rtol=1e-6)  # float32 in the events


@needs_tb
def test_tensorboard_events_hold_the_scalars_of_metrics_csv(tmp_path):
    out = tmp_path / "sg"
    assert cli.main([*SG, "--out", str(out)]) == 0
    assert list((out / "tb").glob("events.out.tfevents.*"))
    assert metrics(out)
    same(events(out), metrics(out))


def test_no_tensorboard_writes_no_events(tmp_path):
    out = tmp_path / "sg"
    assert cli.main([*SG, "--no-tensorboard", "--out", str(out)]) == 0
    assert metrics(out) and not (out / "tb").exists()


def _without(package: str, argv: list[str]) -> subprocess.CompletedProcess:
    """``warp-sro argv`` in a fresh interpreter where ``package`` cannot be imported (as if not installed)."""
    code = ("import sys\nclass Block:\n    def find_spec(self, name, path=None, target=None):\n"
            f"        if name.split('.')[0] == {package!r}:\n"
            "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
            "sys.meta_path.insert(0, Block())\nfrom warp_sro.cli import main\n"
            f"sys.exit(main({argv!r}))\n")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180)


def test_without_tensorboard_installed_the_run_works_and_writes_no_events(tmp_path):
    done = _without("tensorboard", [*SG, "--out", str(tmp_path / "sg")])
    assert done.returncode == 0, done.stderr
    assert metrics(tmp_path / "sg") and not (tmp_path / "sg" / "tb").exists()


@needs_tb
def test_a_reopened_log_skips_the_steps_its_events_hold(tmp_path):
    tb = tracking.TensorBoard(tmp_path)
    for step in (1, 2, 3):
        tb.scalar("train_step", step, "x", step / 10)
    tb.close()
    tb = tracking.TensorBoard(tmp_path)
    assert tb.seen == {("x", 1), ("x", 2), ("x", 3)}
    for step in (2, 3, 4, 5):
        tb.scalar("train_step", step, "x", step / 10)
    tb.close()
    assert len(list((tmp_path / "tb").glob("events.out.tfevents.*"))) == 2
    same(events(tmp_path), [("x", s, s / 10) for s in (1, 2, 3, 4, 5)])


@needs_tb
@pytest.mark.slow
def test_a_resumed_evaluate_writes_every_step_once(tmp_path, monkeypatch):
    part = tmp_path / "part"
    assert sigint_in_training(monkeypatch, [*EV, "--out", str(part)]) == 130
    assert cli.main(["evaluate", "--resume", "--out", str(part), "--quiet", "--no-rrd"]) == 0
    assert len(list((part / "tb").glob("events.out.tfevents.*"))) == 2
    logged = events(part)
    assert len(logged) == len({(n, s) for n, s, _ in logged})  # no step twice
    same(logged, metrics(part))


def wandb_history(path: Path) -> list[dict]:
    """The history rows of a W&B run file (``run-ID.wandb``: LevelDB's log format after a 7-byte
    header, a protobuf Record per entry)."""
    import struct

    from wandb.proto import wandb_internal_pb2 as pb

    data, pos, buf, rows = path.read_bytes(), 7, b"", []
    assert data[:4] == b":W&B"
    while pos + 7 <= len(data):
        if 32768 - pos % 32768 < 7:  # a block's tail too short for a header is padding
            pos += 32768 - pos % 32768
            continue
        _, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
        chunk, pos = data[pos + 7:pos + 7 + length], pos + 7 + length
        if kind == 0:
            break
        buf = chunk if kind in (1, 2) else buf + chunk
        if kind in (1, 4):
            r = pb.Record()
            r.ParseFromString(buf)
            if r.WhichOneof("record_type") == "history":
                rows.append({i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in r.history.item})
    return rows


@pytest.mark.skipif(not tracking.installed("wandb"), reason="wandb is not installed (pip install 'warp-sro[wandb]')")
def test_wandb_offline_gets_the_scalars(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path / "wandb"))
    monkeypatch.setenv("WANDB_SILENT", "true")
    (tmp_path / "wandb").mkdir()
    out = tmp_path / "sg"
    assert cli.main([*SG, "--wandb", "--no-tensorboard", "--out", str(out)]) == 0
    runs = list((tmp_path / "wandb" / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(runs) == 1
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    phases = {r["phase"] for r in rows}
    logged, figures = [], set()
    for h in wandb_history(runs[0]):
        axis = [k for k in h if k in phases]  # a row is one (phase, step) of metrics.csv (or W&B's own)
        if not axis:  # W&B's own, or the run's end record: its figures
            figures |= {k.split(".png/")[0] + ".png" for k in h if k.startswith("figures/")}
            assert all(k.startswith(("_", "figures/")) for k in h), h
            continue
        (phase,) = axis
        logged += [(k, int(h[phase]), float(v)) for k, v in h.items() if not k.startswith("_") and k != phase]
    same(logged, metrics(out))
    assert figures == {"figures/sr_state.png", "figures/subgoals.png"}


@needs_tb
@pytest.mark.slow
def test_a_killed_evaluate_resumes_with_every_step_once_in_its_events(tmp_path):
    """SIGKILL right after the 5th evaluation (events after the last checkpoint may be lost with the
    process): the resumed run's events hold every step of metrics.csv, each once."""
    here = Path(__file__).parents[1]  # tests/: crash_driver.py
    env = dict(os.environ, PYTHONPATH=str(here.parent) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = tmp_path / "run"
    first = subprocess.run([sys.executable, str(here / "crash_driver.py"), "eval", "5", "KILL", "--", *EV, "--out",
                            str(out)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert first.returncode == -9, first.stderr[-2000:]
    again = subprocess.run([sys.executable, "-m", "warp_sro.cli", "evaluate", "--resume", str(out), "--quiet",
                            "--no-rrd"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    logged = events(out)
    assert len(logged) == len({(n, s) for n, s, _ in logged})
    same(logged, metrics(out))


def test_wandb_without_the_extra_is_refused_in_one_line_before_any_folder(tmp_path):
    done = _without("wandb", [*SG, "--wandb", "--out", str(tmp_path / "sg")])
    assert done.returncode == 2, done.stderr
    assert "--wandb needs the wandb extra (wandb not installed): pip install 'warp-sro[wandb]'" in done.stderr
    assert not (tmp_path / "sg").exists()


@needs_tb
def test_a_finished_run_gives_tensorboard_its_settings_numbers_and_figures(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.backend.event_processing.event_file_loader import LegacyEventFileLoader
    from tensorboard.plugins.hparams import plugin_data_pb2

    out = tmp_path / "ev"
    assert cli.main([*EV, "--out", str(out)]) == 0
    acc = EventAccumulator(str(out / tracking.TB_FOLDER), size_guidance={"images": 0})
    acc.Reload()
    assert set(acc.Tags()["images"]) == {"figures/curves.png", "figures/visitation.png"}
    assert acc.Images("figures/curves.png")[0].encoded_image_string == (out / "curves.png").read_bytes()
    summary = json.loads((out / "summary.json").read_text())
    final = acc.Scalars("final/sr-ae.auc")[0].value
    assert final == pytest.approx(summary["methods"]["sr-ae"]["auc"]["mean"], rel=1e-6)
    hparams = {}
    for path in sorted((out / tracking.TB_FOLDER).glob("events.out.tfevents.*")):
        for event in LegacyEventFileLoader(str(path)).Load():
            for v in event.summary.value:
                if v.metadata.plugin_data.plugin_name == "hparams":
                    data = plugin_data_pb2.HParamsPluginData.FromString(v.metadata.plugin_data.content)
                    for k, x in data.session_start_info.hparams.items():
                        hparams[k] = getattr(x, x.WhichOneof("kind"))
    assert hparams["pairs"] == 5 and hparams["env"] == "grid-1" and hparams["smdp.lr"] == pytest.approx(0.05)


def test_wandb_gets_the_figures_and_the_run_folder_as_an_artifact(tmp_path, monkeypatch):
    """W&B's calls at a run's end (a stand-in module records them: an offline run's artifacts are not
    readable back without the W&B service)."""
    import types

    calls = {"log": [], "artifacts": [], "summary": {}}

    class Run:
        id = "abc"
        summary = calls["summary"]

        def define_metric(self, *a, **k):
            pass

        def log(self, d):
            calls["log"].append(d)

        def log_artifact(self, art):
            calls["artifacts"].append(art)

        def finish(self):
            pass

    class Artifact:
        def __init__(self, name, type):
            self.name, self.type, self.files = name, type, []

        def add_file(self, path, name):
            self.files.append(name)

    fake = types.ModuleType("wandb")
    fake.__spec__ = __import__("importlib.machinery").machinery.ModuleSpec("wandb", None)
    fake.init, fake.Image, fake.Artifact = (lambda **kw: Run()), (lambda path: ("image", path)), Artifact
    monkeypatch.setitem(sys.modules, "wandb", fake)
    monkeypatch.setattr(tracking, "installed", lambda name: name != "tensorboard")
    out = tmp_path / "sg"
    assert cli.main([*SG[:-1], "--wandb", "--no-rrd", "--out", str(out)]) == 0
    images = {k: v for d in calls["log"] for k, v in d.items() if k.startswith("figures/")}
    assert set(images) == {"figures/sr_state.png", "figures/subgoals.png"}
    (art,) = calls["artifacts"]
    assert art.type == "run" and {"config.json", "subgoals.json", "sr_options.npz", "subgoals.png"} <= set(art.files)
    assert not any(f.startswith(("wandb/", "tb/")) for f in art.files)
    assert "final/sr_error" in calls["summary"]
