"""Stopping a long loop at a safe point: the ``StopToken`` an algorithm is given as ``stop=``.

An algorithm never looks for signals itself: whoever runs it (a job, a notebook, a Ray shard)
passes a token, or any callable that returns True once the loop should stop. Loops poll it at
their safe points (where the state and the step counter agree) and either return early (the SMDP
learners) or raise ``Interrupted`` (SR, options, incremental), which a job turns into a checkpoint
and a resume hint. ``warp_sro.runs.interrupts`` sets the process's token from SIGINT and SIGTERM.
"""

from __future__ import annotations

from typing import Callable, Union


class Interrupted(Exception):
    """A loop stopped at a safe point because its stop token was set; ``message`` says what was kept."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


class StopToken:
    """A stop request: ``token()`` is True once ``request(reason)`` was called; ``check(where)``
    raises ``Interrupted`` then. ``clear()`` withdraws it."""

    def __init__(self):
        self.reason: str | None = None

    def __call__(self) -> bool:
        return self.reason is not None

    @property
    def requested(self) -> bool:
        return self.reason is not None

    def request(self, reason: str = "a stop request"):
        self.reason = reason

    def clear(self):
        self.reason = None

    def check(self, where: str = ""):
        if self.reason is not None:
            raise Interrupted(f"stopped by {self.reason} {where}".strip())


Stop = Union[StopToken, Callable[[], bool], None]


def check(stop: Stop, where: str = ""):
    """Raise ``Interrupted`` when ``stop`` (a token, a callable or None) asks to stop."""
    if stop is None:
        return
    if isinstance(stop, StopToken):
        stop.check(where)
    elif stop():
        raise Interrupted(f"stopped {where}".strip())
