"""Sweeps on Ray Tune: trials as run folders, results.csv, a simulated two-node cluster, resume
after the driver is killed, a failing trial, and specs refused before anything runs."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from warp_sro.jobs import sweep

BASE = {"env": "grid-1", "pairs": 8, "seeds": 2, "steps": 800, "evals": 4, "methods": ["q", "sr-nu"],
        "sr": {"updates": 20000}, "options": {"steps": 10000}}


def _spec(**extra):
    return {"job": "evaluate", "config": dict(BASE), **extra}


def _rows(out):
    return list(csv.DictReader((Path(out) / "results.csv").open()))


def test_a_four_trial_sweep_on_a_local_ray(tmp_path):
    spec = _spec(grid={"e": [5, 15], "k": [2, 4]})
    rows = sweep.sweep(sweep.SweepOptions(spec=spec, out=str(tmp_path / "sw"), cpus=2, quiet=True, rrd=False))
    assert [r["trial"] for r in rows] == ["e=5,k=2", "e=5,k=4", "e=15,k=2", "e=15,k=4"]
    assert all(r["status"] == "complete" for r in rows)
    table = _rows(tmp_path / "sw")
    for r in table:
        trial = tmp_path / "sw" / r["folder"]
        record = json.loads((trial / "config.json").read_text())
        cfg = record["config"]
        assert (cfg["e"], cfg["k"]) == (float(r["override.e"]), int(r["override.k"]))
        assert record["command_line"].endswith(f"# trial {r['trial']}")  # the sweep's, not the Ray worker's
        summary = json.loads((trial / "summary.json").read_text())
        assert float(r["sr-nu.auc"]) == summary["methods"]["sr-nu"]["auc"]["mean"]
        assert float(r["sr-nu.auc_se"]) == summary["methods"]["sr-nu"]["auc"]["se"]
    s = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    assert s["job"] == "evaluate" and len(s["trials"]) == 4


def test_the_same_sweep_on_a_two_node_cluster(tmp_path):
    import ray
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    try:
        spec = _spec(grid={"e": [5, 15], "k": [2, 4]})
        rows = sweep.sweep(sweep.SweepOptions(spec=spec, out=str(tmp_path / "sw"), address=cluster.address,
                                              quiet=True, rrd=False))
        assert all(r["status"] == "complete" for r in rows)
        nodes = {r["node"] for r in _rows(tmp_path / "sw")}
        assert len(nodes) == 2, nodes  # the trials ran on both nodes
    finally:
        ray.shutdown()
        cluster.shutdown()


def test_a_failing_trial_is_reported_and_the_others_finish(tmp_path):
    spec = {"job": "incremental", "config": {"env": "grid-1", "seeds": 1, "incremental": {"iterations": 2, "k": 2}},
            "grid": {"incremental.reach_threshold": [1.0, 1e9]}}
    rows = sweep.sweep(sweep.SweepOptions(spec=spec, out=str(tmp_path / "sw"), cpus=2, quiet=True, rrd=False))
    status = {r["trial"]: r for r in _rows(tmp_path / "sw")}
    ok, bad = status["incremental.reach_threshold=1.0"], status["incremental.reach_threshold=1000000000.0"]
    assert ok["status"] == "complete" and float(ok["incremental.states_reached"]) > 0
    assert bad["status"] == "failed" and "reach" in bad["error"]
    assert (tmp_path / "sw" / bad["folder"] / "status.json").exists()  # its folder and log are kept
    assert list((tmp_path / "sw" / "ray").rglob("error.txt"))


@pytest.mark.parametrize("spec,needle", [
    (_spec(grid={"sr.gama": [0.9]}), "sr.gama"),
    (_spec(grid={"pairs": [10, 0]}), "trial pairs=0: pairs = 0"),
    (_spec(grid={"e": []}), "grid.e"),
    ({"job": "nope"}, "job = 'nope'"),
    (_spec(axes={"e": [1]}), "axes"),
])
def test_a_bad_spec_is_refused_before_anything_runs(tmp_path, spec, needle):
    with pytest.raises(ValueError) as err:
        sweep.sweep(sweep.SweepOptions(spec=spec, out=str(tmp_path / "sw"), quiet=True))
    assert needle in str(err.value)
    assert not (tmp_path / "sw").exists()


def test_set_changes_the_base_config_and_is_validated_like_the_spec():
    spec = sweep.with_settings(_spec(grid={"seed": [0, 1]}), ["pairs=3", "sr.gamma=0.9", "methods=['q']"])
    assert spec["config"]["pairs"] == 3 and spec["config"]["sr"] == {"updates": 20000, "gamma": 0.9}
    assert spec["config"]["methods"] == ["q"] and BASE["pairs"] == 8  # the spec given is not changed
    _, base, trials, _ = sweep.plan(spec)
    assert (base.pairs, base.sr.gamma, [t.name for t in trials]) == (3, 0.9, ["seed=0", "seed=1"])
    with pytest.raises(ValueError, match="write KEY=VALUE"):
        sweep.with_settings(_spec(), ["pairs"])
    with pytest.raises(ValueError, match="sr.gama"):
        sweep.plan(sweep.with_settings(_spec(), ["sr.gama=0.9"]))
    with pytest.raises(ValueError, match="pairs = 0"):
        sweep.plan(sweep.with_settings(_spec(), ["pairs=0"]))


def test_every_repeated_set_flag_is_kept():
    """--set a=1 --set b=2 keeps both (a plain tuple flag kept only the last one, silently)."""
    import tyro

    opts = tyro.cli(sweep.SweepOptions, args=["spec.toml", "--set", "pairs=3", "--set", "sr.gamma=0.9",
                                                "--set", "seeds=2"])
    assert opts.set == ("pairs=3", "sr.gamma=0.9", "seeds=2")


def test_resources_follow_the_device():
    spec = _spec(resources={"cpu": 2, "gpu": 0.5})
    assert sweep.resources(spec, "cpu") == {"cpu": 2}  # a GPU share asks nothing of CPU trials
    assert sweep.resources(spec, "cuda:0") == {"cpu": 2, "gpu": 0.5}
    assert sweep.resources(_spec(), "cuda") == {"cpu": 1, "gpu": 0.25}


def test_trials_asking_more_than_the_cluster_has_are_refused(tmp_path):
    with pytest.raises(ValueError) as err:  # Tune would leave them pending for ever
        sweep.sweep(sweep.SweepOptions(spec=_spec(resources={"cpu": 64}), out=str(tmp_path / "sw"), quiet=True,
                                       cpus=2))
    assert "asks for 64 CPU ([resources] cpu = 64) but the Ray cluster has 2" in str(err.value)
    assert not (tmp_path / "sw" / "trials").exists()


def test_killing_the_driver_and_rerunning_resumes(tmp_path):
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text('job = "evaluate"\n[config]\nenv = "grid-1"\npairs = 64\nseeds = 2\nsteps = 60000\n'
                         'evals = 20\ncheckpoint_every = 1\nmethods = ["q", "sr-nu", "sr-ae"]\n[config.sr]\n'
                         'updates = 20000\n[config.options]\nsteps = 10000\n[grid]\ne = [5, 15, 50]\n')
    out = tmp_path / "sw"
    cmd = [sys.executable, "-m", "warp_sro.cli", "sweep", str(spec_file), "--out", str(out), "--cpus", "1",
           "--quiet", "--no-rrd"]
    driver = subprocess.Popen(cmd, cwd=tmp_path, start_new_session=True)
    t0 = time.time()
    done = []
    while time.time() - t0 < 240:
        states = [(json.loads(p.read_text()).get("state"), p.parent.name) for p in out.glob("trials/*/status.json")]
        done = [n for s, n in states if s == "complete"]
        if done and len(states) >= 2:
            break
        time.sleep(0.2)
    os.killpg(driver.pid, signal.SIGKILL)  # the driver and everything it started
    driver.wait()
    assert done and len(done) < 3, "the kill must land between trials"
    kept = {n: (out / "trials" / n / "summary.json").stat().st_mtime_ns for n in done}
    again = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    rows = _rows(out)
    assert all(r["status"] == "complete" for r in rows) and len(rows) == 3
    for n, mtime in kept.items():  # nothing that had finished was recomputed
        assert (out / "trials" / n / "summary.json").stat().st_mtime_ns == mtime


EV = ["evaluate", "--env", "grid-1", "--pairs", "20", "--seeds", "2", "--steps", "4000", "--evals", "8",
      "--checkpoint-every", "2", "--sr-updates", "200000", "--option-steps", "100000", "--quiet"]


def _same_summary(a, b):
    sa, sb = (json.loads(Path(p).read_text()) for p in (a, b))
    for s in (sa, sb):
        for key in ("seconds", "learner_steps_per_s", "workers"):
            s.pop(key, None)
    return sa == sb


def test_workers_merge_to_the_bytes_of_one_process(tmp_path):
    from warp_sro import cli

    one, two, three = tmp_path / "one", tmp_path / "two", tmp_path / "three"
    assert cli.main([*EV, "--out", str(one)]) == 0
    assert cli.main([*EV, "--out", str(two), "--workers", "2"]) == 0
    assert cli.main([*EV, "--out", str(three), "--workers", "3", "--no-rrd"]) == 0
    for other in (two, three):
        assert (other / "curves.csv").read_bytes() == (one / "curves.csv").read_bytes()
        assert _same_summary(other / "summary.json", one / "summary.json")
    assert json.loads((two / "summary.json").read_text())["workers"] == 2


def test_workers_interrupted_resume_to_the_same_bytes(tmp_path):
    from warp_sro import cli

    one, part = tmp_path / "one", tmp_path / "part"
    ev = [*EV, "--steps", "20000", "--checkpoint-every", "1"]
    assert cli.main([*ev, "--out", str(one), "--no-rrd"]) == 0
    cmd = [sys.executable, "-m", "warp_sro.cli", *ev, "--out", str(part), "--no-rrd", "--workers", "2"]
    run = subprocess.Popen(cmd, cwd=tmp_path, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while not list(part.glob("checkpoint.shard-*")) and time.time() - t0 < 120:
        time.sleep(0.05)
    run.send_signal(signal.SIGINT)
    err = run.communicate(timeout=120)[1]
    assert run.returncode == 130, err[-2000:]
    assert "--resume --workers 2" in err and len(list(part.glob("checkpoint.shard-*-of-2.npz"))) == 2
    assert cli.main(["evaluate", "--resume", str(part), "--workers", "3", "--quiet"]) == 2  # other shards: refused
    assert cli.main(["evaluate", "--resume", str(part), "--workers", "2", "--quiet", "--no-rrd"]) == 0
    assert (part / "curves.csv").read_bytes() == (one / "curves.csv").read_bytes()
    assert _same_summary(part / "summary.json", one / "summary.json")


def test_reproduce_with_workers_gives_the_bytes_of_one_process(tmp_path):
    from warp_sro import cli

    rep = ["reproduce", "--grids", "grid-1,grid-2", "--steps-scale", "0.08", "--pairs", "10", "--seeds", "2",
           "--evals", "4", "--methods", "q,sr,sr-ae", "--sr-updates", "100000", "--option-steps", "50000",
           "--quiet", "--no-rrd"]
    assert cli.main([*rep, "--out", str(tmp_path / "one")]) == 0
    assert cli.main([*rep, "--out", str(tmp_path / "two"), "--workers", "2"]) == 0
    for g in ("grid-1", "grid-2"):
        assert (tmp_path / "one" / g / "curves.csv").read_bytes() == (tmp_path / "two" / g / "curves.csv").read_bytes()
        assert _same_summary(tmp_path / "one" / g / "summary.json", tmp_path / "two" / g / "summary.json")
