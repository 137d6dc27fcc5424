"""Run ``warp-sro`` and send this process a signal at a chosen point, deterministically.

    python crash_driver.py POINT N SIGNAL -- warp-sro arguments...

POINT names where the N-th event sends SIGNAL (INT, TERM or KILL) to the process itself:
  sr        the N-th block of SR TD updates (option discovery)
  options   the N-th block of option Q-learning (option discovery)
  train     the N-th poll of the stop flag between two training launches of the evaluation
  eval      right after the N-th greedy evaluation is read
  save      the N-th atomic file write, after the temporary file is written, before the rename
  figure    the N-th figure (the end of the run)
With SIGINT/SIGTERM the run stops at its next safe point; SIGKILL ends it at once. The tests
then resume the run and compare its files with an uninterrupted run's.
"""

import os
import signal
import sys

POINT, N, SIG = sys.argv[1], int(sys.argv[2]), getattr(signal, "SIG" + sys.argv[3])
ARGS = sys.argv[sys.argv.index("--") + 1:]
count = {"n": 0}


def hit():
    count["n"] += 1
    if count["n"] == N:
        os.kill(os.getpid(), SIG)


def wrap(owner, name, before=False):
    original = getattr(owner, name)

    def wrapped(*a, **k):
        if before:
            hit()
        out = original(*a, **k)
        if not before:
            hit()
        return out

    setattr(owner, name, wrapped)


from warp_sro import cli, figures  # noqa: E402
from warp_sro.runs import files  # noqa: E402
from warp_sro.tabular import evaluator, options, smdp, sr  # noqa: E402

if POINT == "sr":
    wrap(sr.SRLearner, "_body")
elif POINT == "options":
    wrap(options.OptionLearner, "_body")
elif POINT == "train":
    original_train = smdp.SMDPLearners.train

    def train(self, nstep, per_launch=256, stop=None):
        def polled():
            if (self.spec.goal >= 0).all():  # the evaluation's learners (not Figure 4b's walkers)
                hit()
            return stop() if stop is not None else False

        return original_train(self, nstep, 128, polled)

    smdp.SMDPLearners.train = train
elif POINT == "eval":
    wrap(evaluator.Evaluator, "collect")
elif POINT == "save":
    original_replace = os.replace

    def replace(src, dst):
        if "/." in str(src) and ".tmp" in str(src):  # files.atomic's temporary files
            hit()
        return original_replace(src, dst)

    files.os.replace = replace
elif POINT == "figure":
    wrap(figures, "curve", before=True)
else:
    raise SystemExit(f"unknown point {POINT}")

sys.exit(cli.main(ARGS))
