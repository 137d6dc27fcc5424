"""SIGINT and SIGTERM as stop requests: the process's ``STOP`` token (``warp_sro.base.stop``).

Inside ``with interrupts():`` the first SIGINT or SIGTERM sets ``STOP`` instead of raising inside
a kernel loop; jobs pass ``STOP`` as ``stop=`` to the algorithms, which stop at their next safe
point, and the job saves its checkpoint. A second SIGINT raises KeyboardInterrupt at once. Outside
the main thread (a Ray worker, a notebook's thread) nothing is installed.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

from warp_sro.base.stop import Interrupted, StopToken

STOP = StopToken()  # the process's stop request (set by the handlers below)

__all__ = ["STOP", "Interrupted", "interrupts"]


@contextlib.contextmanager
def interrupts():
    """SIGINT/SIGTERM set ``STOP``; a second SIGINT raises KeyboardInterrupt at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    STOP.clear()

    def handler(signum, frame):
        if STOP.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        STOP.request(signal.Signals(signum).name)
        print(f"\n{STOP.reason}: stopping at the next safe point (Ctrl-C again to stop at once)",
              file=sys.stderr, flush=True)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        STOP.clear()
