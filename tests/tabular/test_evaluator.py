"""The training/evaluation loop (warp_sro.tabular.evaluator): the evaluation horizon, shards and resumes that give
one process's bytes, evaluations queued ahead, evaluators joining while others train, and every method
learning on small grids."""

import numpy as np
import pytest

from warp_sro.tabular import gridworld, smdp


@pytest.mark.parametrize("env", ["grid-1", "grid-2"])
def test_every_method_improves_with_training(env):
    from warp_sro.jobs.evaluate import Evaluation
    from warp_sro.tabular.evaluate import EvaluateConfig
    from warp_sro.tabular.options import OptionConfig
    from warp_sro.tabular.sr import SRConfig

    cfg = EvaluateConfig(env=env, pairs=40, seeds=2, steps=12_000, evals=6, checkpoint_every=0,
                         sr=SRConfig(updates=300_000), options=OptionConfig(steps=200_000))
    ev = Evaluation(cfg, None, "cpu", record=False, progress=False)  # in memory
    summary = ev.run()
    curves = ev.curves.mean(axis=1)  # (methods, evals)
    for j, m in enumerate(ev.cfg.methods):
        assert curves[j, -2:].mean() > curves[j, :2].mean(), (m, curves[j])
    # Exploration with more primitive actions (1 : e, 1 : 500) spreads visits away from the sub-goals.
    vis = summary["visitation"]
    assert vis["near_subgoal_share"][0] > vis["near_subgoal_share"][1] > vis["near_subgoal_share"][2]
    assert vis["entropy"][0] < vis["entropy"][2]


def test_evaluator_uses_eval_horizon(monkeypatch):
    from warp_sro.tabular.evaluate import EvaluateConfig
    from warp_sro.tabular.evaluator import Evaluator

    w = gridworld.load("grid-1")
    seen = []
    original = smdp.SMDPLearners.evaluate_launch

    def evaluate(self, horizon, into=None):
        seen.append(horizon)
        return original(self, horizon, into)

    monkeypatch.setattr(smdp.SMDPLearners, "evaluate_launch", evaluate)
    for horizon, want in [(7, 7), (None, 2 * int(w.distances().max()))]:
        seen.clear()
        cfg = EvaluateConfig(env="grid-1", methods=("q",), pairs=4, seeds=1, steps=20, evals=2,
                             eval_horizon=horizon).resolved(w)
        cfg.validate(w)
        Evaluator(w, cfg, {}, "cpu").run()
        assert seen == [want, want]


def test_random_rules_give_the_same_bytes_in_shards_and_after_a_resume():
    # Evaluation's stream derives from each learner's own training stream, which shards keep
    # (rand_init(seed, index in the whole batch)) and checkpoints hold.
    from warp_sro.tabular.evaluate import EvaluateConfig, OptionSet
    from warp_sro.tabular.evaluator import Evaluator

    w = gridworld.load("grid-2")
    rng = np.random.default_rng(4)
    seeds, K = 2, 3
    sets = {"sr": OptionSet(rng.integers(1, 5, (seeds, K, w.nstate)).astype(np.int32),
                            (rng.random((seeds, K, w.nstate)) < 0.3).astype(np.int32),
                            np.ones((seeds, K), np.float32))}
    cfg = EvaluateConfig(env="grid-2", methods=("q", "sr-nu"), pairs=6, seeds=seeds, steps=300, evals=3, e=2.0,
                         k=K, smdp=smdp.SMDPConfig(tie_rule_train="random", tie_rule_eval="random",
                                                   option_choice="no-immediate")).resolved(w)
    cfg.validate(w)
    whole = Evaluator(w, cfg, sets, "cpu")
    whole.run()
    parts = [Evaluator(w, cfg, sets, "cpu", shard=s) for s in [(0, 7), (7, whole.total)]]
    for p in parts:
        p.run()
    assert np.concatenate([p.returns for p in parts], axis=1).tobytes() == whole.returns.tobytes()
    first = Evaluator(w, cfg, sets, "cpu")
    assert first.run(stop=lambda: True) is False and first.evals_done == 1
    resumed = Evaluator(w, cfg, sets, "cpu")
    resumed.load_state_dict(first.state_dict())
    resumed.run()
    assert resumed.returns.tobytes() == whole.returns.tobytes()
    assert (whole.returns > 0).any()


def _small_protocol(env="grid-2", steps=400, evals=6):
    from warp_sro.tabular.evaluate import EvaluateConfig, OptionSet

    w = gridworld.load(env)
    rng = np.random.default_rng(7)
    seeds, K = 2, 3
    sets = {"sr": OptionSet(rng.integers(1, 5, (seeds, K, w.nstate)).astype(np.int32),
                            (rng.random((seeds, K, w.nstate)) < 0.3).astype(np.int32),
                            np.ones((seeds, K), np.float32))}
    cfg = EvaluateConfig(env=env, methods=("q", "sr-nu"), pairs=5, seeds=seeds, steps=steps, evals=evals, e=2.0,
                         k=K).resolved(w)
    cfg.validate(w)
    return w, cfg, sets


def test_evaluations_queued_ahead_give_the_same_bytes_and_snapshots_in_stream_order(device):
    # A window of queued evaluations changes when the host reads, never what is computed: the
    # returns, and each kept snapshot is the state right after its evaluation, however far the
    # training was queued beyond it (compared with a run stopped exactly there).
    from warp_sro.tabular.evaluator import Evaluator

    w, cfg, sets = _small_protocol()
    one = Evaluator(w, cfg, sets, device, window=1)
    one.run()
    ahead = Evaluator(w, cfg, sets, device, window=5)
    ahead.keep_snapshots(3)
    assert ahead.window == 3  # a snapshot is read before the next one is taken
    kept, depth = {}, []

    def on_eval(i):
        depth.append(ahead.queued)
        state = ahead.checkpoint_after(i)
        if state is not None:
            kept[i] = {k: np.array(v) for k, v in state[0].arrays().items()}

    ahead.run(on_eval)
    assert ahead.returns.tobytes() == one.returns.tobytes()
    assert max(depth) == 2  # evaluations were queued behind the one being read
    assert sorted(kept) == [2]  # after evaluation 3 of 6 (the last one is never a checkpoint)
    upto = Evaluator(w, cfg, sets, device, window=1)
    stop_after = {"n": 0}

    def stop():
        stop_after["n"] += 1
        return stop_after["n"] >= 3  # polled once per evaluation read

    assert upto.run(stop=stop) is False and upto.evals_done == 3
    for name, a in upto.learners.state_dict().items():
        assert kept[2][name].tobytes() == a.tobytes(), name


def test_evaluators_joining_while_others_train_give_their_own_results(device):
    from warp_sro.tabular.evaluator import Evaluator, Together

    alone = {}
    for env, steps in (("grid-2", 400), ("grid-1", 300)):
        w, cfg, sets = _small_protocol(env, steps)
        ev = Evaluator(w, cfg, sets, device)
        ev.run()
        alone[env] = ev.returns.tobytes()
    together, done, evs = Together(), [], {}
    for env, steps in (("grid-2", 400), ("grid-1", 300)):
        w, cfg, sets = _small_protocol(env, steps)
        evs[env] = Evaluator(w, cfg, sets, device, window=3)
        together.add(evs[env], on_done=lambda env=env: done.append(env))
        together.launch()  # grid-2 is queued before grid-1 joins
    assert together.run() is True
    assert sorted(done) == ["grid-1", "grid-2"]
    assert all(evs[env].returns.tobytes() == alone[env] for env in alone)


def test_a_stop_with_evaluations_queued_reads_them_and_resumes_to_the_same_bytes(device):
    # stop() while evaluations are queued ahead: nothing more is launched, what is queued is read
    # (evals_done catches up with what was launched), and the state resumes to the bytes of an
    # uninterrupted run.
    from warp_sro.tabular.evaluator import Evaluator

    w, cfg, sets = _small_protocol()
    whole = Evaluator(w, cfg, sets, device, window=1)
    whole.run()
    first = Evaluator(w, cfg, sets, device, window=4)
    # polled after the first read, with 3 evaluations queued behind it (one interval is a single
    # training launch, so train() polls nothing)
    assert first.run(stop=lambda: True) is False
    assert first.queued == 0 and first.evals_done == 4 < cfg.evals
    resumed = Evaluator(w, cfg, sets, device, window=4)
    resumed.load_state_dict(first.state_dict())
    assert resumed.run() is True
    assert resumed.returns.tobytes() == whole.returns.tobytes()


def _snapshot_points(every=0, seconds=0.0, tick=0.0, evals=6):
    """The evaluations after which ``keep_snapshots`` takes a snapshot, on a clock where each
    evaluation launched takes ``tick`` seconds (the snapshots consumed as a checkpoint would)."""
    from warp_sro.tabular.evaluate import EvaluateConfig
    from warp_sro.tabular.evaluator import Evaluator

    w = gridworld.load("grid-1")
    cfg = EvaluateConfig(env="grid-1", methods=("q",), pairs=4, seeds=1, steps=60, evals=evals).resolved(w)
    ev = Evaluator(w, cfg, {}, "cpu")
    ev.keep_snapshots(every, seconds=seconds, clock=lambda: ev.launched * tick)
    taken = []
    ev.run(on_eval=lambda i: taken.append(i) if ev.checkpoint_after(i) is not None else None)
    return taken


def test_checkpoints_fall_by_time_and_by_count():
    # seconds: a snapshot once that much time has passed since the last (never after the last evaluation)
    assert _snapshot_points(seconds=60.0, tick=61.0) == [0, 1, 2, 3, 4]
    assert _snapshot_points(seconds=60.0, tick=25.0) == [2]  # at 75 s; the next would fall at 150 s
    assert _snapshot_points(seconds=60.0, tick=1.0) == []  # a run shorter than the time: none
    assert _snapshot_points(seconds=0.0, tick=100.0) == []  # 0: none by time
    assert _snapshot_points(every=2) == [1, 3]  # by count, as before
    assert _snapshot_points(every=4, seconds=60.0, tick=31.0) == [1, 3]  # whichever comes first
