"""Every tool under tools/ runs, at a tiny size, and writes what it says (a tool that no test runs
breaks unseen: timeline.py's probes had gone stale). Tools that need what this machine lacks (a
GPU, a package index, SB3, rliable) are checked as far as they can be here, and say why not."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TOOLS = ROOT / "tools"


def tool(name: str, *args, cwd=None, timeout=600) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, str(TOOLS / name), *map(str, args)], cwd=cwd or ROOT, capture_output=True,
                       text=True, timeout=timeout)
    assert r.returncode == 0, (name, r.stdout[-3000:], r.stderr[-3000:])
    return r


def test_every_tool_has_a_test_here():
    text = Path(__file__).read_text()
    missing = [f.name for f in sorted(TOOLS.iterdir()) if f.suffix in (".py", ".sh") and f'"{f.name}"' not in text]
    assert not missing, f"no test runs {missing}"


def test_timeline_times_every_probe_and_the_kernels(tmp_path):
    r = tool("timeline.py", "--out", tmp_path / "tl", "--", "evaluate", "--env", "grid-1", "--pairs", "4", "--seeds",
             "1", "--steps", "200", "--evals", "2", "--methods", "q,sr", "--sr.updates", "20000", "--options.steps",
             "20000", "--quiet", "--no-rrd", "--out", tmp_path / "run")
    tl = json.loads((tmp_path / "tl" / "timeline.json").read_text())
    names = {s["name"] for s in tl["spans"]}
    assert {"evaluate.Run.discovery", "evaluator.Together.run", "discovery.exact_options"} <= names
    assert tl["kernel_seconds"]["MainThread"] > 0 and "end of the command" in r.stdout


def test_timeline_names_a_stale_probe(tmp_path, monkeypatch):
    sys.path.insert(0, str(TOOLS))
    try:
        import timeline
    finally:
        sys.path.remove(str(TOOLS))
    with pytest.raises(SystemExit, match="warp_sro.jobs.evaluate:discover names nothing"):
        timeline.wrap("warp_sro.jobs.evaluate:discover")
    timeline.wrap("warp_sro.jobs.evaluate:discover", lenient=True)  # an older package: skipped


@pytest.mark.slow
def test_bench_overhead_splits_the_job_from_its_kernels(tmp_path):
    r = tool("bench_overhead.py", "--small", "--baseline", "none", "--out", tmp_path)
    res = json.loads((tmp_path / "bench_overhead.json").read_text())["results"]["this tree"]
    assert 0 < res["own_cost"] < res["wall"] and res["kernels_main_thread"] > 0
    assert res["rows"]["start-up (interpreter, imports)"] > 0
    assert "the job's own cost (wall - kernels)" in r.stdout


def test_bench_quick(tmp_path):
    r = tool("bench.py", "--quick", "--latency", "--devices", "cpu", "--out", tmp_path)
    res = json.loads((tmp_path / "bench.json").read_text())
    assert res["rows"] and {x["what"].split(":")[0] for x in res["latency"]} >= {"floor", "row chase"}
    smdp = [x for x in res["latency"] if x["what"].startswith("SMDP")]
    assert len(smdp) == 1 and smdp[0]["s_per_step"] > 0 and smdp[0]["floors"] > 0
    assert "ns/step" in r.stdout


def test_bench_env_small(tmp_path):
    tool("bench_env.py", "--worlds", "16", "--min-time", "0.02", "--no-gymnax", "--devices", "cpu", "--ppo-steps", "256",
         "--ppo-worlds", "4", "--out", tmp_path)
    rows = {r["what"]: r for r in json.loads((tmp_path / "bench_env.json").read_text())["rows"]}
    assert rows["raw step kernel (recorded launch)"]["steps_per_s"] > 0
    if importlib.util.find_spec("stable_baselines3"):
        assert rows["SB3 VecEnv adapter (warp_sro.envs.sb3), random actions"]["steps_per_s"] > 0
        assert {"SB3 PPO on the adapter (one launch a step)", "SB3 PPO on DummyVecEnv of the single env (baseline)"} <= set(rows)


@pytest.mark.slow
def test_bench_scale_together_tiny(tmp_path):
    tool("bench_scale.py", "together", "--protocol", "tiny", "--device", "cpu", "--out", tmp_path)
    assert json.loads((tmp_path / "bench_scale_together.json").read_text())


@pytest.mark.slow
def test_bench_fetch_and_determinism_on_the_cpu(tmp_path):
    pytest.importorskip("mujoco_warp")
    tool("bench_fetch.py", "--device", "cpu", "--worlds", "2", "--steps", "2", "--ppo-iterations", "1",
         "--ppo-rollout", "2", "--gym-steps", "5", "--json", tmp_path / "bench_fetch.json")
    assert json.loads((tmp_path / "bench_fetch.json").read_text())
    r = tool("fetch_determinism.py", "--device", "cpu", "--worlds", "2", "--steps", "3", "--out", tmp_path)
    res = json.loads((tmp_path / "fetch_determinism.json").read_text())["results"]
    for setting in res.values():  # the CPU runs kernels in order: every rollout is the same bits
        assert setting["same env"]["equal"] and setting["fresh env"]["equal"], r.stdout


def test_bench_peers_quick_writes_the_table_the_verdicts_and_the_page(tmp_path):
    r = tool("bench_peers.py", "--quick", "--out", tmp_path, "--docs", tmp_path / "peers.md")
    res = json.loads((tmp_path / "bench_peers.json").read_text())
    envs = {e["env"]: e for e in res["envs"]}
    assert set(envs) == {"grid-1", "FrozenLake 4x4"} and all(e["seconds"] > 0 for e in envs.values())
    assert set(envs["grid-1"]["verdicts"]) == {"eigen", "covering", "betweenness", "random"}
    assert envs["FrozenLake 4x4"]["real_env_steps_per_s_at_most"] > 0
    page = (tmp_path / "peers.md").read_text()
    assert "| Q-learning |" in page and "SR-options against each peer" in page and (tmp_path / "peers.png").exists()
    assert "grid-1" in r.stdout and "total" in r.stdout


def test_t_table_is_what_the_tool_writes():
    pytest.importorskip("scipy")
    tool("t_table.py", "--check")


def test_notebooks_are_committed_without_outputs():
    """run_notebooks.py executes them in CI (make notebook); here its check of the committed files."""
    tool("run_notebooks.py", "--check-only")


def test_sb3_grid_tiny(tmp_path):
    pytest.importorskip("stable_baselines3", reason="sb3_grid.py needs stable-baselines3 (not a dependency)")
    tool("sb3_grid.py", "--seeds", "1", "--steps", "500", "--eval-every", "250", "--png", tmp_path / "sb3.png",
         "--out", tmp_path)
    assert (tmp_path / "sb3.png").stat().st_size > 0


def test_rliable_reference_writes_the_fixture(tmp_path):
    if importlib.util.find_spec("rliable") is None:
        pytest.skip("rliable_reference.py needs rliable (not a dependency; tests/fixtures/rliable.json is its output)")
    tool("rliable_reference.py", cwd=tmp_path)


@pytest.mark.parametrize("script", ["gpu_bundle.sh", "gpu_run.sh"])
def test_gpu_scripts_parse(script):
    """They need a package index (gpu_bundle.sh downloads wheels) or the GPU machine (gpu_run.sh):
    here bash reads them without running them."""
    subprocess.run(["bash", "-n", str(TOOLS / script)], check=True)


def test_layout_of_readme_and_architecture_is_the_trees(tmp_path):
    """tools/layout.py --check passes on the tree, and fails naming the file once the README's
    layout part is edited (a copy of the tree's two pages)."""
    tool("layout.py", "--check")
    import shutil

    for f in ("README.md", "docs/architecture.md", "tools/layout.py", "warp_sro", "kernels"):
        src, dst = ROOT / f, tmp_path / f
        dst.parent.mkdir(parents=True, exist_ok=True)
        (shutil.copytree if src.is_dir() else shutil.copy)(src, dst)
    readme = tmp_path / "README.md"
    readme.write_text(readme.read_text().replace("warp_sro/tabular/", "warp_sro/algorithms/"))
    r = subprocess.run([sys.executable, str(tmp_path / "tools" / "layout.py"), "--check"], capture_output=True,
                       text=True)
    assert r.returncode == 1 and "README.md" in r.stdout, r.stdout + r.stderr
