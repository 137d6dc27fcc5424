"""The device goes everywhere: a run on one device allocates nothing on another. Needs a CUDA
GPU (two for the cuda:1 case); on a machine without one these tests are skipped."""

import pytest
import warp as wp

from warp_sro import cli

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
