"""A run stopped by SIGINT in its 4th training block, in this process (tests of resuming)."""

import os
import signal

from warp_sro import cli
from warp_sro.tabular import evaluate


def sigint_in_training(monkeypatch, argv: list[str], block: int = 4) -> int:
    """Run the CLI with ``argv``, sending SIGINT during training block ``block`` (blocks of 64
    steps a launch); returns the exit code (130 when it stopped). Training is restored after."""
    calls = {"n": 0}
    original = evaluate.SMDPLearners.train

    def train(self, nstep, per_launch=256, stop=None):
        calls["n"] += int((self.spec.goal >= 0).all())
        if calls["n"] == block:
            os.kill(os.getpid(), signal.SIGINT)
        return original(self, nstep, 64, stop)

    monkeypatch.setattr(evaluate.SMDPLearners, "train", train)
    try:
        return cli.main(argv)
    finally:
        monkeypatch.setattr(evaluate.SMDPLearners, "train", original)
