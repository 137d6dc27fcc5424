"""Run folders: one run at a time, --force moves the old run aside, failures and damage are
reported with what to do. Each test holds one rule and fails when it breaks."""

import contextlib
import errno
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from warp_sro import cli
from warp_sro.runs import files, runfolder

SG = ["subgoals", "--env", "grid-1", "--k", "2", "--sr-updates", "20000", "--option-steps", "10000", "--quiet"]
EV = ["evaluate", "--env", "grid-1", "--pairs", "8", "--seeds", "2", "--steps", "800", "--evals", "4",
      "--sr-updates", "20000", "--option-steps", "10000", "--quiet", "--no-rrd"]


def test_a_folder_in_use_is_refused_naming_the_holder(tmp_path, capsys):
    out = tmp_path / "x"
    with runfolder.RunFolder(out, "subgoals"):
        assert cli.main([*SG, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "in use by another run" in err and f"pid {os.getpid()}" in err


def test_a_dead_runs_lock_does_not_block(tmp_path):
    out = tmp_path / "x"
    # A process takes the lock and is killed: the kernel releases an flock with its holder.
    code = f"from warp_sro.runs import runfolder; f = runfolder.RunFolder({str(out)!r}, 'subgoals'); f.open(); import os; os.kill(os.getpid(), 9)"
    subprocess.run([sys.executable, "-c", code], timeout=60)
    assert (out / runfolder.LOCK).exists()
    assert cli.main([*SG, "--out", str(out)]) == 0


def test_force_moves_every_old_file_aside(tmp_path):
    out = tmp_path / "x"
    assert cli.main([*SG, "--out", str(out)]) == 0
    assert (out / "run.rrd").exists()
    assert cli.main([*SG, "--out", str(out), "--force", "--no-rrd", "--seed", "3"]) == 0
    assert not (out / "run.rrd").exists()  # the old run's recording is not left beside the new run
    assert (out / runfolder.PREVIOUS / "1" / "run.rrd").exists()  # nor destroyed
    assert json.loads((out / "config.json").read_text())["config"]["seed"] == 3


def test_a_finished_or_foreign_folder_is_not_overwritten(tmp_path, capsys):
    ev = tmp_path / "ev"
    assert cli.main([*EV, "--out", str(ev)]) == 0
    before = (ev / "config.json").read_bytes()
    # reproduce into an evaluate run folder, and evaluate again: both refused, nothing changed
    assert cli.main(["reproduce", "--grids", "grid-1", *EV[3:], "--out", str(ev)]) == 2
    assert cli.main([*EV, "--out", str(ev)]) == 2
    assert (ev / "config.json").read_bytes() == before
    assert "--force" in capsys.readouterr().err
    other = tmp_path / "notes"
    other.mkdir()
    (other / "thesis.tex").write_text("mine")
    assert cli.main([*SG, "--out", str(other)]) == 2
    assert (other / "thesis.tex").read_text() == "mine"


def test_a_failed_run_does_not_block_the_corrected_retry(tmp_path, monkeypatch):
    out = tmp_path / "x"
    from warp_sro.jobs import subgoals

    def boom(*a, **k):
        raise RuntimeError("simulated failure inside the run")

    monkeypatch.setattr(subgoals, "write_outputs", boom)
    with pytest.raises(RuntimeError):
        cli.main([*SG, "--out", str(out)])
    assert json.loads((out / "status.json").read_text())["state"] == "failed"
    monkeypatch.undo()
    assert cli.main([*SG, "--out", str(out)]) == 0  # no --force needed


def _seed(folder):
    return json.loads((folder / "config.json").read_text())["config"]["seed"]


def test_every_earlier_run_and_file_survives(tmp_path, capsys, monkeypatch):
    """--force twice, then a failed run moved aside without --force: every earlier run and the
    folder's own files are kept in .previous/1, 2, 3 (never overwritten), and each move is named."""
    from warp_sro.jobs import subgoals

    out = tmp_path / "d"
    out.mkdir()
    (out / "notes.txt").write_text("notes")
    (out / "main.py").write_text("print('mine')")
    assert cli.main([*SG, "--out", str(out)]) == 2  # files of no run: never moved without --force
    assert sorted(os.listdir(out)) == ["main.py", "notes.txt"]
    capsys.readouterr()
    prev = out / runfolder.PREVIOUS
    assert cli.main([*SG, "--out", str(out), "--force", "--seed", "1", "--no-rrd"]) == 0
    assert f"{out}: --force moved 2 file(s) of no run (main.py, notes.txt) into {prev / '1'}\n" \
        in capsys.readouterr().err
    assert cli.main([*SG, "--out", str(out), "--force", "--seed", "2", "--no-rrd"]) == 0
    assert f"{out}: the previous run (complete) moved into {prev / '2'}\n" in capsys.readouterr().err

    monkeypatch.setattr(subgoals, "write_outputs", lambda *a, **k: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        cli.main([*SG, "--out", str(out), "--force", "--seed", "3", "--no-rrd"])
    monkeypatch.undo()
    assert json.loads((out / "status.json").read_text())["state"] == "failed"
    assert cli.main([*SG, "--out", str(out), "--seed", "4", "--no-rrd"]) == 0  # the failed run moves aside
    assert f"{out}: the previous run (failed) moved into {prev / '4'}\n" in capsys.readouterr().err
    assert sorted(os.listdir(prev)) == ["1", "2", "3", "4"]
    assert (prev / "1" / "notes.txt").read_text() == "notes" and sorted(os.listdir(prev / "1")) == ["main.py", "notes.txt"]
    assert [_seed(prev / n) for n in "234"] == [1, 2, 3] and _seed(out) == 4


def test_a_refused_run_leaves_the_folder_as_it_found_it(tmp_path, capsys):
    other = tmp_path / "notes"
    other.mkdir()
    (other / "thesis.tex").write_text("mine")
    assert cli.main([*SG, "--out", str(other)]) == 2
    assert os.listdir(other) == ["thesis.tex"]  # no .lock
    new = tmp_path / "a" / "b"
    with pytest.raises(runfolder.RunFolderError, match="no run there"):
        runfolder.RunFolder(new, "evaluate", "resume").open()
    assert not (tmp_path / "a").exists()  # no folder it created


def _no_space(monkeypatch, spare=()):
    """os.replace (the last step of every write of warp_sro.runs.files) fails as on a full disk, but for
    the file names in ``spare``."""
    real = os.replace

    def replace(src, dst):
        if os.path.basename(dst) not in spare:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(src, dst)

    monkeypatch.setattr(os, "replace", replace)


def test_a_full_disk_at_the_start_names_the_folder_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    out = tmp_path / "new" / "run"
    _no_space(monkeypatch)
    assert cli.main([*SG, "--out", str(out)]) == 2
    assert capsys.readouterr().err == (
        f"warp-sro subgoals: error: --out {out}: no space left on the device that holds it (No space left on "
        f"device); nothing was written; free space there (df -h {out}), or choose another --out\n")
    assert not (tmp_path / "new").exists()
    kept = tmp_path / "kept"  # --force on a full disk: the moved files go back
    kept.mkdir()
    (kept / "notes.txt").write_text("notes")
    assert cli.main([*SG, "--out", str(kept), "--force"]) == 2
    assert os.listdir(kept) == ["notes.txt"]
    assert "moved" not in capsys.readouterr().err


def test_a_full_disk_during_a_run_names_the_folder(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    _no_space(monkeypatch, spare=("config.json", "status.json"))
    assert cli.main([*SG, "--out", str(out), "--no-rrd"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[-1] == (f"warp-sro subgoals: error: --out {out}: no space left on the device that holds it (No space "
                       f"left on device); the run is marked failed; free space there (df -h {out}), or choose another "
                       "--out"), err
    monkeypatch.undo()
    assert json.loads((out / "status.json").read_text())["state"] == "failed"


def test_a_dangling_symlink_as_out_names_its_target(tmp_path, capsys):
    link = tmp_path / "link"
    os.symlink(tmp_path / "gone", link)
    assert cli.main([*SG, "--out", str(link)]) == 2
    assert capsys.readouterr().err == (
        f"warp-sro subgoals: error: --out {link}: {link} is a symbolic link to {tmp_path / 'gone'}, which does not "
        f"exist; create {tmp_path / 'gone'} (or remove the link), or choose another --out\n")
    assert not (tmp_path / "gone").exists() and os.listdir(tmp_path) == ["link"]


def test_out_under_a_file_is_a_clear_error(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert cli.main([*SG, "--out", str(f / "run")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


@contextlib.contextmanager
def _mounted(path, options):
    path.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True)
    if r.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)])


def test_read_only_out_is_a_clear_error(tmp_path, capsys):
    with _mounted(tmp_path / "ro", "ro,size=1m") as ro:
        assert cli.main([*SG, "--out", str(ro / "run")]) == 2
    assert "not writable" in capsys.readouterr().err


@pytest.mark.slow
def test_a_full_disk_fails_clearly_and_does_not_hang(tmp_path):
    # --no-rrd: rerun-sdk's stream, once its file sink has failed, can hold the process at exit
    # (a known limit, docs/reliability.md); the recording is closed with a time-out on the error.
    with _mounted(tmp_path / "full", "size=96k") as full:
        r = subprocess.run([sys.executable, "-m", "warp_sro.cli", *SG, "--no-rrd", "--out", str(full / "run")],
                           capture_output=True, text=True, timeout=240)
    assert r.returncode != 0
    assert "No space left" in r.stderr or "no space left" in r.stderr, r.stderr[-2000:]
    assert f"--out {full / 'run'}: no space left on the device that holds it" in r.stderr
    assert "free space there" in r.stderr
    assert "Traceback" not in r.stderr


def test_resume_refuses_other_settings_naming_each_field(tmp_path, capsys):
    out = tmp_path / "ev"
    assert cli.main([*EV, "--out", str(out), "--checkpoint-every", "1"]) == 0
    (out / "status.json").write_text(json.dumps({"job": "evaluate", "state": "interrupted"}))
    assert cli.main(["evaluate", "--resume", str(out), "--steps", "1600", "--pairs", "9", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "steps: 800 in the run, 1600 now" in err and "pairs: 8 in the run, 9 now" in err


def _interrupted_after_two_evaluations(out, monkeypatch):
    from warp_sro.tabular import evaluator

    real = evaluator.Evaluator.run
    monkeypatch.setattr(evaluator.Evaluator, "run", lambda self, on_eval=None, stop=None:
                        real(self, on_eval, stop=lambda: self.evals_done >= 2))
    assert cli.main([*EV, "--out", str(out)]) == 130
    monkeypatch.undo()


def test_a_hand_edited_config_does_not_relabel_a_checkpoint(tmp_path, capsys, monkeypatch):
    out = tmp_path / "ev"
    _interrupted_after_two_evaluations(out, monkeypatch)
    rec = json.loads((out / "config.json").read_text())
    rec["config"]["steps"] = 1600
    (out / "config.json").write_text(json.dumps(rec))
    assert cli.main(["evaluate", "--resume", str(out), "--quiet"]) == 2
    assert "other settings than config.json (steps)" in capsys.readouterr().err


@pytest.mark.parametrize("damage", [b"", b"PK\x03\x04 truncated", os.urandom(256)])
def test_a_damaged_checkpoint_says_what_to_do(tmp_path, capsys, monkeypatch, damage):
    out = tmp_path / "ev"
    _interrupted_after_two_evaluations(out, monkeypatch)
    (out / "checkpoint.npz").write_bytes(damage)
    assert cli.main(["evaluate", "--resume", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "checkpoint" in err and "damaged" in err and "delete it" in err


def test_resume_of_a_folder_of_another_job_says_which(tmp_path, capsys):
    out = tmp_path / "sg"
    assert cli.main([*SG, "--out", str(out)]) == 0
    assert cli.main(["evaluate", "--resume", str(out), "--quiet"]) == 2
    assert "holds a subgoals run" in capsys.readouterr().err


def test_a_binary_map_names_the_file(tmp_path, capsys):
    bad = tmp_path / "map.txt"
    bad.write_bytes(bytes(range(256)))
    assert cli.main([*SG[:1], "--env", str(bad), "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert str(bad) in capsys.readouterr().err


def test_a_map_too_large_for_memory_is_refused_before_allocating(tmp_path, capsys):
    assert cli.main([*SG[:1], "--env", "open-300", "--out", str(tmp_path / "x"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "90,000 states" in err and "GiB" in err and "largest map that fits" in err
    assert not (tmp_path / "x").exists()


def test_no_rrd_loses_no_number(tmp_path):
    import csv

    out = tmp_path / "ev"
    assert cli.main([*EV, "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert list(rows[0]) == ["phase", "step", "name", "value"]
    curves = list(csv.DictReader((out / "curves.csv").open()))
    per_eval = {(r["step"], r["name"].rsplit("/", 1)[1]): float(r["value"]) for r in rows}
    for m in ("q", "sr", "sr-ae"):
        mean = np.mean([float(c["return"]) for c in curves if c["method"] == m and c["eval"] == "3"])
        assert per_eval[("800", m)] == pytest.approx(mean, abs=1e-5)


def test_a_checkpoints_metrics_are_synced_on_the_writer_before_it(tmp_path, monkeypatch):
    """At a checkpoint the metrics file's fsync runs on the background writer, queued ahead of the
    checkpoint (so a checkpoint on disk implies its rows are), not on the training's thread; and a
    run folder is marked complete only after everything queued on the writer has run."""
    import threading
    import time

    from warp_sro.runs import recording

    events = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (events.append(("fsync", threading.current_thread().name)),
                                                 real_fsync(fd)))
    out = tmp_path / "run"
    with runfolder.RunFolder(out, "evaluate") as folder:
        folder.set_status("running")
        log = recording.RunLog(out / "metrics.csv")
        log.time(1, "train_step")
        log.scalar("x", 1.0)
        files.in_background(time.sleep, 0.3)  # the writer is busy: the fsync must queue behind it
        log.flush()
        files.in_background(lambda: (events.append(("checkpoint", threading.current_thread().name)),
                                     (out / "late.txt").write_text("written")))
        log.close()  # the file may close before the writer reaches the fsync (it syncs its own fd)
        assert events == []  # nothing synced yet on this thread
    assert [e for e, _ in events] == ["fsync", "checkpoint"]
    assert all(t.startswith("warp_sro_writer") for _, t in events)
    assert (out / "late.txt").read_text() == "written"  # complete waited for the queued write
    assert json.loads((out / "status.json").read_text())["state"] == "complete"
    assert (out / "metrics.csv").read_text().splitlines()[-1] == "train_step,1,x,1.0"


def test_a_failed_metrics_fsync_fails_the_checkpoint_not_silently(tmp_path, capsys, monkeypatch):
    """The fsync queued on the writer is not fire-and-forget: if it fails, the checkpoint after it
    is not written and the run fails, naming the error."""
    def fsync(fd):
        raise OSError(5, "Input/output error (injected)")

    monkeypatch.setattr(os, "fsync", fsync)
    out = tmp_path / "run"
    assert cli.main([*EV, "--checkpoint-every", "1", "--out", str(out)]) != 0
    assert "Input/output error (injected)" in capsys.readouterr().err
    assert not (out / "checkpoint.npz").exists()
    status = json.loads((out / "status.json").read_text())
    assert status["state"] == "failed" and "injected" in status["reason"]


def _write_many(path: str, tag: int, n: int) -> None:
    for i in range(n):
        files.write_json(path, {"writer": tag, "i": i, "pad": "x" * 2000})


def test_two_processes_writing_one_file_each_rename_a_whole_file(tmp_path):
    """A sweep's driver and a trial both write the trial's status.json when the trial is stopped:
    each writer's temporary file is its own, so neither finds its file renamed away by the other,
    and the file is always one writer's whole JSON."""
    import multiprocessing as mp

    path = tmp_path / "status.json"
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_write_many, args=(str(path), tag, 300)) for tag in (1, 2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert [p.exitcode for p in procs] == [0, 0]
    assert json.loads(path.read_text())["writer"] in (1, 2)
    assert [p.name for p in tmp_path.iterdir()] == ["status.json"]  # no temporary file left


def test_a_stopped_trial_keeps_the_drivers_reason_whichever_writes_first(tmp_path):
    from warp_sro.base.stop import Interrupted
    from warp_sro.jobs import sweep_tune

    for order in (("trial", "driver"), ("driver", "trial")):
        folder = tmp_path / "-".join(order)
        with pytest.raises(Interrupted), runfolder.RunFolder(folder, "evaluate", "new") as rf:
            rf.start({"job": "evaluate", "config": {}})
            raise Interrupted("the scheduler's stop request")  # as a trial its scheduler stopped ends
        assert runfolder.read_status(folder)["state"] == "interrupted"
        for who in order:
            sweep_tune.mark_stopped(folder, f"{who}'s reason", driver=who == "driver")
        status = runfolder.read_status(folder)
        assert (status["state"], status["reason"]) == ("stopped", "driver's reason"), order
