"""The device goes everywhere: a run on one device allocates nothing on another (needs a CUDA
GPU, two for the cuda:1 case; skipped without one); and the latency-floor kernels of
warp_sro.base.device against NumPy on each device."""

import numpy as np
import pytest
import warp as wp

from warp_sro import cli
from warp_sro.base import device as ws_device

NGPU = wp.get_cuda_device_count()
SG = ["subgoals", "--env", "grid-1", "--k", "2", "--sr-updates", "20000", "--option-steps", "10000", "--quiet",
      "--no-rrd"]
EV = ["evaluate", "--env", "grid-1", "--pairs", "8", "--seeds", "2", "--steps", "800", "--evals", "4",
      "--sr-updates", "20000", "--option-steps", "10000", "--quiet", "--no-rrd"]


def _allocations(argv) -> str:
    """Warp's allocation report (live and past allocations, per device) of one run in this process."""
    texts = []
    with wp.ScopedMemoryTracker("run", print=False, report_func=texts.append) as tracker:
        tracker.clear()  # the tracker's totals are global: count this run's allocations only
        assert cli.main(argv) == 0
        tracker.report(max_items=1000)
    return "\n".join(texts)


@pytest.mark.skipif(NGPU == 0, reason="needs a CUDA GPU")
@pytest.mark.parametrize("job", [SG, EV])
def test_a_cpu_run_allocates_nothing_on_a_gpu(tmp_path, job):
    on_gpu = _allocations([*job, "--device", "cuda:0", "--out", str(tmp_path / "gpu")])
    assert "cuda:0" in on_gpu, on_gpu[:2000]  # the check can see GPU allocations
    on_cpu = _allocations([*job, "--device", "cpu", "--out", str(tmp_path / "cpu")])
    assert "cuda" not in on_cpu, on_cpu[:3000]


@pytest.mark.skipif(NGPU < 2, reason="needs two CUDA GPUs")
@pytest.mark.parametrize("job", [SG, EV])
def test_a_run_on_cuda_1_allocates_only_there(tmp_path, job):
    text = _allocations([*job, "--device", "cuda:1", "--out", str(tmp_path / "g1")])
    assert "cuda:1" in text and "cuda:0" not in text, text[:3000]


def test_chase_follows_the_numpy_chain(device):
    """kernels/latency.py's chase (the latency floor of tools/bench.py) against NumPy."""
    rng = np.random.default_rng(3)
    nxt = rng.integers(0, 500, 500)
    start = rng.integers(0, 500, 40)
    want = start.copy()
    for _ in range(13):
        want = nxt[want]
    assert np.array_equal(ws_device.chase(nxt, start, 13, device), want)


def test_row_chase_takes_the_lowest_argmax(device):
    """row_chase: s <- nxt[s, argmax_c q[s, c]], ties (q drawn from 3 values) to the lowest c."""
    rng = np.random.default_rng(4)
    q = rng.integers(0, 3, (300, 16)).astype(np.float32)
    nxt = rng.integers(0, 300, (300, 16))
    start = rng.integers(0, 300, 40)
    want = start.copy()
    for _ in range(11):
        want = nxt[want, q[want].argmax(axis=1)]  # NumPy's argmax takes the first maximum
    assert np.array_equal(ws_device.chase(nxt, start, 11, device, q=q), want)
    with pytest.raises(ValueError, match=r"\(n, 16\)"):
        ws_device.chase(nxt[:, :8], start, 1, device, q=q[:, :8])


@pytest.mark.skipif(__import__("ctypes.util").util.find_library("cuda") is not None,
                    reason="this machine has an NVIDIA driver: Warp's line does not appear")
def test_a_cpu_run_on_a_machine_without_a_driver_prints_no_cuda_warning(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "warp_sro", "subgoals", "--env", "grid-1", "--k", "2", "--sr.updates",
                        "20000", "--options.steps", "10000", "--quiet", "--no-rrd", "--out", str(tmp_path / "r")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "CUDA driver" not in r.stderr and "CUDA driver" not in r.stdout, r.stderr
    v = subprocess.run([sys.executable, "-c", "from warp_sro.base import device; device.init()"], capture_output=True,
                       text=True, timeout=120, env={**__import__("os").environ, "WARP_SRO_VERBOSE": "1"})
    assert "Could not find or load the NVIDIA CUDA driver" in v.stderr  # WARP_SRO_VERBOSE keeps Warp's line


def test_a_first_run_says_once_that_it_compiles(tmp_path, monkeypatch, capsys):
    import warp_sro.kernels.sr  # noqa: F401

    mod = wp.get_module("warp_sro.kernels.sr")
    assert ws_device.never_built([mod]) == []  # the suite's cache holds it
    monkeypatch.setattr(wp.config, "kernel_cache_dir", str(tmp_path / "empty"))
    assert ws_device.never_built([mod]) == [mod]
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "wp_warp_sro.kernels.sr_0123abc").mkdir()  # a build of other code: not a first run
    assert ws_device.never_built([mod]) == []
    monkeypatch.setattr(ws_device, "never_built", lambda modules: list(modules))
    monkeypatch.setattr(wp, "force_load", lambda **kw: None)
    lines = []
    ws_device.preload([mod], "cpu", note=lines.append)
    assert len(lines) == 1 and lines[0].startswith("compiling 1 Warp kernel module(s) for cpu (the first run only")
