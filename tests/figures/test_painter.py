"""The painter: figures drawn in processes of their own are the bytes drawn in the job's process, and a
figure that fails is raised, not lost."""

import os

import numpy as np
import pytest

from warp_sro import cli, figures
from warp_sro.figures.painter import Painter

EV = ["evaluate", "--env", "grid-1", "--pairs", "8", "--seeds", "2", "--steps", "800", "--evals", "4",
      "--sr-updates", "20000", "--option-steps", "10000", "--quiet", "--no-rrd"]


def _curve_args(path):
    x = np.arange(12)
    return x, {"a": np.sin(x), "b": np.cos(x)}, path, "step", "return", "a figure"


def test_figures_drawn_in_painter_processes_are_the_bytes_drawn_here(tmp_path):
    here = Painter(0)
    here.draw(figures.curve, *_curve_args(tmp_path / "here.png"))
    here.close()
    away = Painter(2)
    away.draw(figures.curve, *_curve_args(tmp_path / "away.png"))
    away.draw(figures.curve, *_curve_args(tmp_path / "away2.png"))
    away.close()
    assert (tmp_path / "here.png").read_bytes() == (tmp_path / "away.png").read_bytes() \
        == (tmp_path / "away2.png").read_bytes()


def test_a_failed_figure_is_raised_by_close_not_lost(tmp_path):
    p = Painter(1)
    p.draw(figures.curve, *_curve_args(tmp_path / "no such folder" / "x.png"))
    with pytest.raises(FileNotFoundError):
        p.close()
    quiet = Painter(1)  # a job that is stopping anyway keeps its own error
    quiet.draw(figures.curve, *_curve_args(tmp_path / "no such folder" / "x.png"))
    quiet.close(errors=False)


def test_a_job_drawing_in_painter_processes_writes_the_same_files(tmp_path, monkeypatch):
    """What a GPU run does (its figures in processes of their own), here on the CPU."""
    assert cli.main([*EV, "--out", str(tmp_path / "here")]) == 0
    monkeypatch.setattr(Painter, "workers_for", staticmethod(lambda device, figures, learners=0: 2))
    assert cli.main([*EV, "--out", str(tmp_path / "away")]) == 0
    for f in ("curves.csv", "curves.png", "visitation.png"):
        assert (tmp_path / "here" / f).read_bytes() == (tmp_path / "away" / f).read_bytes(), f


def test_painters_die_with_a_job_killed_by_sigkill(tmp_path):
    """A job killed at once (SIGKILL) leaves no painter behind: they would hold its pipes open (a
    caller waiting for the job's output would wait for ever) and wait on their queue for ever."""
    import os
    import subprocess
    import sys
    import time

    code = ("import os, signal, time\n"
            "from warp_sro.figures.painter import Painter\n"
            "p = Painter(2)\n"
            "[f.result() for f in p._pending]\n"
            "print(' '.join(str(c.pid) for c in p._pool._processes.values()), flush=True)\n"
            "os.kill(os.getpid(), signal.SIGKILL)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == -9, r.stderr
    pids = [int(p) for p in r.stdout.split()]
    assert len(pids) == 2
    deadline = time.time() + 10
    while time.time() < deadline and any(os.path.exists(f"/proc/{p}") and "Z" not in
                                         open(f"/proc/{p}/stat").read().split()[2] for p in pids):
        time.sleep(0.1)
    alive = [p for p in pids if os.path.exists(f"/proc/{p}") and open(f"/proc/{p}/stat").read().split()[2] != "Z"]
    assert not alive, alive


def test_small_cpu_runs_draw_here_and_large_ones_in_painters():
    from warp_sro.figures import painter

    assert Painter.workers_for("cpu", 9, learners=100) == 0
    cores = os.cpu_count() or 1
    assert Painter.workers_for("cpu", 9, learners=painter.CPU_LEARNERS) == (min(9, cores) if cores >= 2 else 0)
