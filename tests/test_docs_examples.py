"""The README's and docs/envs.md's Python examples run as written (each block in a fresh process, in
an empty folder): a block that names a GPU is skipped on a machine without one (saying so), and a
block that reads a run's files gets the run the page gives before it."""

import re
import subprocess
import sys
from pathlib import Path

import pytest
import warp as wp

ROOT = Path(__file__).resolve().parent.parent
PAGES = ("README.md", "docs/envs.md")
# files a block reads -> the command the page runs before it (as its text says)
BEFORE = {"runs/frozenlake8x8/sr_options.npz": ["subgoals", "--gym", "FrozenLake-v1", "--gym-kwargs", "map_name=8x8",
                                                "--k", "6", "--quiet", "--no-rrd", "--out", "runs/frozenlake8x8"]}


def blocks():
    seen = set()
    for page in PAGES:
        for i, code in enumerate(re.findall(r"```python\n(.*?)```", (ROOT / page).read_text(), re.S)):
            if code not in seen:  # a snippet shown on two pages runs once
                seen.add(code)
                yield pytest.param(code, id=f"{page}#{i}")


def needs_gpu(code: str) -> bool:
    """A block that runs on a CUDA device (not one that names it in a comment)."""
    return any('device="cuda' in line.split("#", 1)[0] for line in code.splitlines())


@pytest.mark.slow
@pytest.mark.parametrize("code", list(blocks()))
def test_the_example_runs_as_written(code, tmp_path):
    if needs_gpu(code) and wp.get_cuda_device_count() == 0:
        pytest.skip("the example runs on a CUDA GPU, which this machine lacks")
    if "stable_baselines3" in code:
        pytest.importorskip("stable_baselines3")
    for needed, args in BEFORE.items():
        if needed in code:
            r = subprocess.run([sys.executable, "-m", "warp_sro", *args], cwd=tmp_path, capture_output=True, text=True,
                               timeout=600)
            assert r.returncode == 0, r.stderr[-2000:]
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]


def test_the_cleanrl_style_ppo_example_learns_shorter_episodes():
    """examples/ppo_gridworld.py: PPO in one file on gymnasium.make_vec of the batched env."""
    pytest.importorskip("torch")
    import runpy

    example = runpy.run_path(str(ROOT / "examples" / "ppo_gridworld.py"))
    lengths = example["main"](["--total-steps", "30000", "--num-envs", "32"])
    assert len(lengths) > 200
    assert sum(lengths[-100:]) / 100 < 0.5 * sum(lengths[:100]) / 100  # the policy finds the goal faster
