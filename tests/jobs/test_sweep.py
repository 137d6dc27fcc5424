"""Sweeps on Ray Tune: trials as run folders, results.csv, a simulated two-node cluster, resume
after the driver is killed, a failing trial, and specs refused before anything runs."""

import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from warp_sro.jobs import sweep, sweep_spec

BASE = {"env": "grid-1", "pairs": 8, "seeds": 2, "steps": 800, "evals": 4, "methods": ["q", "sr-nu"],
        "sr": {"updates": 20000}, "options": {"steps": 10000}}


def _spec(**extra):
    return {"job": "evaluate", "config": dict(BASE), **extra}


def _rows(out):
    return list(csv.DictReader((Path(out) / "results.csv").open()))


@pytest.mark.slow
def test_a_four_trial_sweep_on_a_local_ray(tmp_path, local_ray):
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


@pytest.mark.slow
def test_the_same_sweep_on_a_two_node_cluster(tmp_path):
    import ray
    from ray.cluster_utils import Cluster

    ray.shutdown()  # the local_ray fixture's, if it is up: this test drives a cluster of its own
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    try:
        spec = _spec(grid={"e": [5, 15]})  # two trials at once, one CPU each: one on each node
        rows = sweep.sweep(sweep.SweepOptions(spec=spec, out=str(tmp_path / "sw"), address=cluster.address,
                                              quiet=True, rrd=False))
        assert all(r["status"] == "complete" for r in rows)
        nodes = {r["node"] for r in _rows(tmp_path / "sw")}
        assert len(nodes) == 2, nodes  # the trials ran on both nodes
        # with no address, a run starts a Ray of its own; it does not join the cluster left running
        # here (ray.init(num_cpus=...) would, and refuse the CPU count)
        ray.shutdown()
        from warp_sro.runs import sharding

        assert sharding.ray_init(None, 2) and ray.get_runtime_context().gcs_address != cluster.address
    finally:
        ray.shutdown()
        cluster.shutdown()


@pytest.mark.slow
def test_a_failing_trial_is_reported_and_the_others_finish(tmp_path, local_ray):
    spec = {"job": "incremental", "config": {"env": "grid-1", "seeds": 1, "incremental": {"iterations": 2, "k": 2}},
            "grid": {"incremental.reach_threshold": [1.0, 1e9]}}
    sweep.sweep(sweep.SweepOptions(spec=spec, out=str(tmp_path / "sw"), cpus=2, quiet=True, rrd=False))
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
    spec = sweep_spec.with_settings(_spec(grid={"seed": [0, 1]}), ["pairs=3", "sr.gamma=0.9", "methods=['q']"])
    assert spec["config"]["pairs"] == 3 and spec["config"]["sr"] == {"updates": 20000, "gamma": 0.9}
    assert spec["config"]["methods"] == ["q"] and BASE["pairs"] == 8  # the spec given is not changed
    _, base, trials, _ = sweep_spec.plan(spec)
    assert (base.pairs, base.sr.gamma, [t.name for t in trials]) == (3, 0.9, ["seed=0", "seed=1"])
    with pytest.raises(ValueError, match="write KEY=VALUE"):
        sweep_spec.with_settings(_spec(), ["pairs"])
    with pytest.raises(ValueError, match="sr.gama"):
        sweep_spec.plan(sweep_spec.with_settings(_spec(), ["sr.gama=0.9"]))
    with pytest.raises(ValueError, match="pairs = 0"):
        sweep_spec.plan(sweep_spec.with_settings(_spec(), ["pairs=0"]))


def test_every_repeated_set_flag_is_kept():
    """--set a=1 --set b=2 keeps both (a plain tuple flag kept only the last one, silently)."""
    import tyro

    opts = tyro.cli(sweep.SweepOptions, args=["spec.toml", "--set", "pairs=3", "--set", "sr.gamma=0.9",
                                                "--set", "seeds=2"])
    assert opts.set == ("pairs=3", "sr.gamma=0.9", "seeds=2")


def test_where_ray_runs(monkeypatch):
    from warp_sro.runs import sharding

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert sharding.ray_address(None) == "local" and sharding.ray_address("auto") == "auto"
    monkeypatch.setenv("RAY_ADDRESS", "10.0.0.1:6379")  # a Ray job's driver: its cluster
    assert sharding.ray_address(None) == "10.0.0.1:6379" and sharding.ray_address("ray://h:1") == "ray://h:1"


def test_resources_follow_the_device():
    spec = _spec(resources={"cpu": 2, "gpu": 0.5})
    assert sweep_spec.resources(spec, "cpu") == {"cpu": 2}  # a GPU share asks nothing of CPU trials
    assert sweep_spec.resources(spec, "cuda:0") == {"cpu": 2, "gpu": 0.5}
    assert sweep_spec.resources(_spec(), "cuda") == {"cpu": 1, "gpu": 0.25}


@pytest.mark.slow
def test_trials_asking_more_than_the_cluster_has_are_refused(tmp_path, local_ray):
    with pytest.raises(ValueError) as err:  # Tune would leave them pending for ever
        sweep.sweep(sweep.SweepOptions(spec=_spec(resources={"cpu": 64}), out=str(tmp_path / "sw"), quiet=True,
                                       cpus=2))
    has = int(local_ray.cluster_resources()["CPU"])
    assert f"asks for 64 CPU ([resources] cpu = 64) but the Ray cluster has {has}" in str(err.value)
    assert not (tmp_path / "sw").exists()  # no folder is left behind to refuse the corrected spec


EV = ["evaluate", "--env", "grid-1", "--pairs", "20", "--seeds", "2", "--steps", "4000", "--evals", "8",
      "--checkpoint-every", "2", "--sr-updates", "200000", "--option-steps", "100000", "--quiet"]


def _same_summary(a, b):
    sa, sb = (json.loads(Path(p).read_text()) for p in (a, b))
    for s in (sa, sb):
        for key in ("seconds", "learner_steps_per_s", "workers"):
            s.pop(key, None)
    return sa == sb


@pytest.mark.slow
def test_workers_merge_to_the_bytes_of_one_process(tmp_path, local_ray):
    from warp_sro import cli

    one, two, three = tmp_path / "one", tmp_path / "two", tmp_path / "three"
    assert cli.main([*EV, "--out", str(one)]) == 0
    assert cli.main([*EV, "--out", str(two), "--workers", "2"]) == 0
    assert cli.main([*EV, "--out", str(three), "--workers", "3", "--no-rrd"]) == 0
    for other in (two, three):
        assert (other / "curves.csv").read_bytes() == (one / "curves.csv").read_bytes()
        assert (other / "returns.npz").read_bytes() == (one / "returns.npz").read_bytes()
        assert _same_summary(other / "summary.json", one / "summary.json")
    assert json.loads((two / "summary.json").read_text())["workers"] == 2


@pytest.mark.slow
def test_workers_interrupted_resume_to_the_same_bytes(tmp_path, local_ray):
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
    assert (part / "returns.npz").read_bytes() == (one / "returns.npz").read_bytes()


@pytest.mark.slow
def test_reproduce_with_workers_gives_the_bytes_of_one_process(tmp_path, local_ray):
    from warp_sro import cli

    rep = ["reproduce", "--grids", "grid-1,grid-2", "--steps-scale", "0.08", "--pairs", "10", "--seeds", "2",
           "--evals", "4", "--methods", "q,sr,sr-ae", "--sr-updates", "100000", "--option-steps", "50000",
           "--quiet", "--no-rrd"]
    assert cli.main([*rep, "--out", str(tmp_path / "one")]) == 0
    assert cli.main([*rep, "--out", str(tmp_path / "two"), "--workers", "2"]) == 0
    for g in ("grid-1", "grid-2"):
        assert (tmp_path / "one" / g / "curves.csv").read_bytes() == (tmp_path / "two" / g / "curves.csv").read_bytes()
        assert (tmp_path / "one" / g / "returns.npz").read_bytes() == (tmp_path / "two" / g / "returns.npz").read_bytes()
        assert _same_summary(tmp_path / "one" / g / "summary.json", tmp_path / "two" / g / "summary.json")


# ---------------------------------------------------------------- refusals before anything runs


def _cli(argv, capsys):
    from warp_sro import cli

    code = cli.main(argv)
    return code, capsys.readouterr().err.strip()


SPEC_HEAD = ('job = "evaluate"\n[config]\nenv = "grid-1"\npairs = 8\nseeds = 2\nsteps = 800\nevals = 4\n'
             'methods = ["q", "sr-nu"]\n[config.sr]\nupdates = 20000\n[config.options]\nsteps = 10000\n')


@pytest.mark.parametrize("axes,setting,where", [
    ('[grid]\nk = [2, 4]\n', "k=3", "[grid] k = [2, 4]"),
    ('[grid]\n"sr.gamma" = [0.9, 0.99]\n', "sr.gamma=0.5", "[grid] sr.gamma = [0.9, 0.99]"),
    ('[grid]\n"sr.gamma" = [0.9, 0.99]\n', "sr={gamma = 0.5}", "[grid] sr.gamma = [0.9, 0.99]"),
    ('[[zip]]\nk = [2, 4]\ne = [5, 15]\n', "k=3", "[[zip]] k = [2, 4]"),
    ('[[variants]]\nk = 2\n[[variants]]\ne = 15\n', "k=3", "[[variants]] k = 2"),
])
def test_set_on_an_axis_of_the_spec_is_refused_naming_the_axis(tmp_path, capsys, axes, setting, where):
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(SPEC_HEAD + axes)
    code, err = _cli(["sweep", str(spec_file), "--out", str(tmp_path / "sw"), "--set", setting, "--quiet"], capsys)
    assert code == 2 and "\n" not in err, err
    assert err.startswith(f"warp-sro sweep: error: --set {setting}: ") and where in err and "axis" in err, err
    assert not (tmp_path / "sw").exists()


@pytest.mark.parametrize("resources,flags,needle", [
    ({"cpu": -1}, {}, "resources.cpu = -1: must be a finite number > 0"),
    ({"cpu": 0}, {}, "resources.cpu = 0: must be a finite number > 0"),
    ({"cpu": float("inf")}, {}, "resources.cpu = inf"),
    ({"cpu": "2"}, {}, "resources.cpu = '2'"),
    ({"cpu": True}, {}, "resources.cpu = True"),
    ({"gpu": -0.5}, {}, "resources.gpu = -0.5"),
    ({"gpu": float("nan")}, {}, "resources.gpu = nan"),
    ({"cpus": 2}, {}, "resources.cpus = 2: unknown resource; a trial's resources are cpu, gpu"),
    ({}, {"cpus": -1}, "--cpus = -1: must be an integer >= 1"),
    ({}, {"cpus": 0}, "--cpus = 0: must be an integer >= 1"),
    ({}, {"max_concurrent": 0}, "--max-concurrent = 0: must be an integer >= 1"),
])
def test_bad_resources_are_refused_with_the_spec_before_any_folder(tmp_path, resources, flags, needle):
    spec = _spec(grid={"e": [5, 15]}, resources=resources)
    with pytest.raises(ValueError) as err:
        sweep.sweep(sweep.SweepOptions(spec=spec, out=str(tmp_path / "sw"), quiet=True, **flags))
    assert needle in str(err.value)
    assert not (tmp_path / "sw").exists()


def test_a_negative_cpu_resource_is_one_line_and_exit_2(tmp_path, capsys):
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(SPEC_HEAD + "[grid]\ne = [5, 15]\n[resources]\ncpu = -1\n")
    code, err = _cli(["sweep", str(spec_file), "--out", str(tmp_path / "sw"), "--quiet"], capsys)
    assert (code, err) == (2, "warp-sro sweep: error: resources.cpu = -1: must be a finite number > 0 (the CPUs "
                              "each trial asks of Ray)")
    spec_file.write_text(SPEC_HEAD + "[grid]\ne = [5, 15]\n")
    code, err = _cli(["sweep", str(spec_file), "--out", str(tmp_path / "sw"), "--cpus", "-1", "--quiet"], capsys)
    assert (code, err) == (2, "warp-sro sweep: error: --cpus = -1: must be an integer >= 1 (the CPUs of the local Ray)")
    assert not (tmp_path / "sw").exists()


# ---------------------------------------------------------------- map files named relative to the spec


GRID1 = "############\n" + "#..........#\n" * 6 + "#####.######\n" + "#..........#\n" * 6 + "############\n"


def test_a_missing_relative_map_is_refused_up_front_naming_where_it_was_looked_for(tmp_path, monkeypatch):
    specdir, elsewhere = tmp_path / "specs", tmp_path / "elsewhere"
    specdir.mkdir(), elsewhere.mkdir()
    (elsewhere / "rel.txt").write_text(GRID1)  # in the working folder, not beside the spec: not used
    spec_file = specdir / "spec.toml"
    spec_file.write_text(SPEC_HEAD.replace('env = "grid-1"\n', "") + '[grid]\nenv = ["grid-1", "rel.txt"]\n')
    monkeypatch.chdir(elsewhere)
    with pytest.raises(ValueError) as err:
        sweep.sweep(sweep.SweepOptions(spec=str(spec_file), out=str(tmp_path / "sw"), quiet=True))
    assert f"env = 'rel.txt': no map file {specdir / 'rel.txt'}" in str(err.value)
    assert "trial env=rel.txt" in str(err.value)
    assert not (tmp_path / "sw").exists()


@pytest.fixture(scope="module")
def relative_map_sweep(tmp_path_factory, ray_for_module):
    from warp_sro.runs import sharding

    sharding.ray_init(None, 2)  # the local_ray fixture's Ray (a module fixture cannot take a function's)
    """A finished sweep whose spec names a map file beside it (``env = ["grid-1", "rel.txt"]``),
    run from the spec's folder (the Ray workers run elsewhere)."""
    root = tmp_path_factory.mktemp("relmap")
    (root / "rel.txt").write_text(GRID1)
    spec_file = root / "spec.toml"
    spec_file.write_text(SPEC_HEAD.replace('env = "grid-1"\n', "") + '[grid]\nenv = ["grid-1", "rel.txt"]\n')
    here = os.getcwd()
    os.chdir(root)
    try:
        rows = sweep.sweep(sweep.SweepOptions(spec="spec.toml", out="sw", cpus=2, quiet=True, rrd=False))
    finally:
        os.chdir(here)
    return root, rows


@pytest.mark.slow
def test_a_relative_map_path_is_read_from_the_spec_folder(relative_map_sweep):
    root, rows = relative_map_sweep
    assert [(r["trial"], r["status"], r["error"]) for r in rows] == [("env=grid-1", "complete", ""),
                                                                      ("env=rel.txt", "complete", "")]
    record = json.loads((root / "sw" / "trials" / "env=rel.txt" / "config.json").read_text())
    assert record["config"]["env"] == str(root / "rel.txt")
    for r in rows:  # each trial names the node it ran on
        assert isinstance(json.loads((root / "sw" / r["folder"] / "ray_node.json").read_text())["node_id"], str)


@pytest.mark.slow
def test_an_old_bad_ray_node_file_does_not_stop_a_rerun(relative_map_sweep, tmp_path, local_ray):
    import shutil

    root, rows = relative_map_sweep
    shutil.copytree(root, tmp_path / "copy")
    sw = tmp_path / "copy" / "sw"
    (sw / "trials" / "env=grid-1" / "ray_node.json").write_text('{"node_id": null}')
    (sw / "trials" / "env=rel.txt" / "ray_node.json").write_text('{"node_id": ')
    again = sweep.sweep(sweep.SweepOptions(spec=str(tmp_path / "copy" / "spec.toml"), out=str(sw), quiet=True))
    assert [(r["status"], r["node"]) for r in again] == [("complete", ""), ("complete", "")]
    assert [r["sr-nu.auc"] for r in again] == [r["sr-nu.auc"] for r in rows]
    assert _rows(sw)[0]["node"] == ""


# ---------------------------------------------------------------- the sweep driver killed at three points


CRASH_SPEC = SPEC_HEAD + "[grid]\ne = [5, 15]\n"
CRASH_CMD = [sys.executable, "-m", "warp_sro.cli", "sweep", "spec.toml", "--out", "sw", "--cpus", "1", "--no-rrd"]
VARIABLE = ("node",)  # results.csv's columns that differ between two runs of one sweep: the Ray node of a trial


def _child_names(pid: int) -> list[str]:
    names = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        comm, rest = text[text.index("(") + 1:text.rindex(")")], text[text.rindex(")") + 2:].split()
        if int(rest[1]) == pid:
            names.append(comm)
    return names


def _trial_states(sw: Path, since_ns: int = 0) -> list[str]:
    """The states of the trials whose status.json was written since ``since_ns``."""
    out = []
    for p in sw.glob("trials/*/status.json"):
        try:
            if p.stat().st_mtime_ns >= since_ns:
                out.append(json.loads(p.read_text())["state"])
        except (OSError, ValueError, KeyError):
            pass
    return out


# kill points: (name, trigger(driver pid, sweep folder, start time in ns) -> True once the point is reached)
POINTS = [
    ("while Ray starts", lambda pid, sw, t0: bool({"gcs_server", "raylet"} & set(_child_names(pid)))),
    ("while a trial runs", lambda pid, sw, t0: "running" in _trial_states(sw, t0)),
    ("after a trial finished", lambda pid, sw, t0: "complete" in _trial_states(sw, t0)
     and _trial_states(sw).count("complete") < 2),
]
# Where each signal is sent. SIGKILL at every point. SIGTERM while Ray starts (ray.init answers it
# with sys.exit there) and while a trial runs; SIGINT after a trial finished (while the other runs).
# Once Ray is up both are the driver's own handler, which only sets its stop flag.
KILL_POINTS = {signal.SIGINT: [POINTS[2]], signal.SIGTERM: [POINTS[0], POINTS[1]], signal.SIGKILL: POINTS}


def _table(path: Path) -> str:
    """results.csv less its VARIABLE columns, as CSV text."""
    import io

    rows = list(csv.reader(path.open()))
    keep = [i for i, name in enumerate(rows[0]) if name not in VARIABLE]
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([[r[i] for i in keep] for r in rows])
    return buf.getvalue()


def _driver(folder: Path) -> subprocess.Popen:
    log = {k: (folder / f"driver.{k}").open("a") for k in ("out", "err")}
    return subprocess.Popen(CRASH_CMD, cwd=folder, stdout=log["out"], stderr=log["err"], start_new_session=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})


def _end(driver: subprocess.Popen, timeout: float = 120) -> int:
    try:
        return driver.wait(timeout=timeout)
    finally:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(driver.pid, signal.SIGKILL)  # what a killed driver's Ray left behind (its agents)


def _uninterrupted(folder: Path) -> int:
    folder.mkdir()
    (folder / "spec.toml").write_text(CRASH_SPEC)
    return _end(_driver(folder), 240)


def _killed_at_each_point(folder: Path, sig: signal.Signals) -> tuple[list[str], list[tuple[str, str]], dict]:
    """The same sweep command killed with ``sig`` at each of its kill points in turn (each run continues the
    sweep the last one left), then run to the end. Returns what went wrong ([] if nothing), the
    results.csv each stopped run left, and the summary.json times of the trials that had finished
    before the last run."""
    folder.mkdir()
    (folder / "spec.toml").write_text(CRASH_SPEC)
    sw, problems, left = folder / "sw", [], []
    for point, reached in KILL_POINTS[sig]:
        err_start = (folder / "driver.err").stat().st_size if (folder / "driver.err").exists() else 0
        t0 = time.time_ns()
        driver = _driver(folder)
        while driver.poll() is None and not reached(driver.pid, sw, t0):
            time.sleep(0.02)
        if driver.poll() is not None:
            _end(driver)
            return problems + [f"{sig.name} {point}: the sweep ended (exit {driver.returncode}) before the point"], left, {}
        os.kill(driver.pid, sig)
        code = _end(driver)
        err = (folder / "driver.err").read_text()[err_start:]
        if sig == signal.SIGKILL:
            if code != -signal.SIGKILL:
                problems.append(f"{sig.name} {point}: exit {code}")
            continue
        last = err.strip().splitlines()[-1] if err.strip() else ""
        if code != 130 or not last.startswith(f"warp-sro sweep: stopped by {sig.name}") \
                or "rerun the same command" not in last or "Traceback" in err or "*** " in err:
            problems.append(f"{sig.name} {point}: exit {code}, stderr {err[-1500:]!r}")
        elif not (sw / "results.csv").exists():
            problems.append(f"{sig.name} {point}: no results.csv")
        else:
            left.append((f"{sig.name} {point}", _table(sw / "results.csv")))
        for node in sw.glob("trials/*/ray_node.json"):
            if not isinstance(json.loads(node.read_text()).get("node_id"), str):
                problems.append(f"{sig.name} {point}: {node} names no node")
    kept = {p.parent.name: p.stat().st_mtime_ns for p in sw.glob("trials/*/summary.json")}
    code = _end(_driver(folder), 240)
    if code != 0:
        problems.append(f"{sig.name}: the rerun exited {code}: {(folder / 'driver.err').read_text()[-1500:]}")
    return problems, left, kept


@pytest.mark.slow
def test_the_sweep_driver_killed_at_three_points_resumes_to_the_same_results(tmp_path):
    """SIGINT, SIGTERM and SIGKILL to the driver of a two-trial sweep while Ray starts, while a
    trial runs and after a trial finished (KILL_POINTS: which signal where), each signal's runs one
    after another on one folder.
    SIGINT/SIGTERM stop it cleanly (exit 130, one last line that says to rerun the command, a
    results.csv whose complete rows are the uninterrupted sweep's); rerunning the same command
    ends with the results.csv (less the node column) and curves of an uninterrupted sweep, and
    no trial that had finished is run again."""
    from concurrent.futures import ThreadPoolExecutor

    base = tmp_path / "uninterrupted"
    with ThreadPoolExecutor(4) as pool:
        first = pool.submit(_uninterrupted, base)
        chains = {s: pool.submit(_killed_at_each_point, tmp_path / s.name, s)
                  for s in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)}
        assert first.result() == 0, (base / "driver.err").read_text()[-3000:]
        outcomes = {s: c.result() for s, c in chains.items()}
    want = _table(base / "sw" / "results.csv")
    complete = {r[0]: r for r in csv.reader(want.splitlines())}
    problems = []
    for sig, (found, left, kept) in outcomes.items():
        problems += found
        sw = tmp_path / sig.name / "sw"
        for label, table in left:  # what a stopped driver wrote: the finished trials' rows, exactly
            rows = list(csv.reader(table.splitlines()))
            if rows[0] != complete["trial"][:len(rows[0])]:
                problems.append(f"{label}: results.csv has the columns {rows[0]}")
            for r in rows[1:]:
                if r[1] == "complete" and r != complete[r[0]]:
                    problems.append(f"{label}: trial {r[0]}'s row differs from the uninterrupted sweep's: {r}")
                elif r[1] not in ("complete", "interrupted", "not run"):
                    problems.append(f"{label}: trial {r[0]} is {r[1]}")
        if not found and _table(sw / "results.csv") != want:
            problems.append(f"{sig.name}: results.csv differs:\n{_table(sw / 'results.csv')}\n{want}")
        for curves in (base / "sw" / "trials").glob("*/curves.csv"):
            mine = sw / "trials" / curves.parent.name / "curves.csv"
            if not mine.exists() or mine.read_bytes() != curves.read_bytes():
                problems.append(f"{sig.name}: trial {curves.parent.name}'s curves.csv differs")
        for name, mtime in kept.items():  # a trial that had finished was not run again
            if (sw / "trials" / name / "summary.json").stat().st_mtime_ns != mtime:
                problems.append(f"{sig.name}: finished trial {name} was run again")
    assert not problems, "\n".join(problems)


@pytest.mark.slow
def test_a_subgoals_sweep_reads_each_trials_subgoals_json(tmp_path, local_ray):
    """A subgoals run's results are subgoals.json: its trials are complete with their numbers. Its k
    is drawn from a [space] (one draw, crossed with two seeds): the drawn trials run like any other."""
    spec = {"job": "subgoals", "config": {"env": "grid-1", "sr": {"updates": 20000}, "options": {"steps": 10000}},
            "grid": {"seed": [0, 1]}, "space": {"k": {"randint": [2, 5]}}, "search": {"type": "random", "samples": 1}}
    rows = sweep.sweep(sweep.SweepOptions(spec=spec, out=str(tmp_path / "sw"), cpus=2, quiet=True, rrd=False))
    assert [r["status"] for r in rows] == ["complete", "complete"]
    k = sweep_spec.plan(spec)[2][0].overrides["k"]
    assert 2 <= k < 5 and [r["trial"] for r in rows] == [f"seed=0,k={k}", f"seed=1,k={k}"]
    for r in _rows(tmp_path / "sw"):
        assert json.loads((tmp_path / "sw" / r["folder"] / "config.json").read_text())["config"]["k"] == k
        got = json.loads((tmp_path / "sw" / r["folder"] / "subgoals.json").read_text())
        assert float(r["sr_error"]) == got["sr_error"] and r["terminates"] == str(got["options_terminate_from_every_state"])


@pytest.mark.parametrize("text,field", [("- job: evaluate\n", "spec"), ("job: evaluate\ngrid: 5\n", "grid"),
                                        ("job: evaluate\nzip: [1]\n", "zip")])
def test_a_spec_of_the_wrong_shape_is_named(tmp_path, capsys, text, field):
    from warp_sro import cli

    spec = tmp_path / "spec.yaml"
    spec.write_text(text)
    assert cli.main(["sweep", str(spec), "--list"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("warp-sro sweep: error: ") and field in err and "Traceback" not in err


def test_a_huge_search_is_refused_before_it_is_planned(tmp_path, capsys):
    from warp_sro import cli

    spec = tmp_path / "spec.toml"
    spec.write_text('job = "evaluate"\n[space]\n"sr.alpha" = {uniform = [0.01, 0.5]}\n'
                    '[search]\ntype = "random"\nsamples = 100000000\n')
    assert cli.main(["sweep", str(spec), "--list"]) == 2
    assert "search.samples" in capsys.readouterr().err
    spec.write_text('job = "evaluate"\n[grid]\nseed = ' + str(list(range(200))) + '\npairs = ' + str(list(range(1, 101)))
                    + "\n")
    assert cli.main(["sweep", str(spec), "--list"]) == 2
    assert "20,000 trials; a sweep holds at most 10,000" in capsys.readouterr().err
