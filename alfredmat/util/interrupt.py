"""Stop requests: SIGTERM or Ctrl-C asks a long job to stop at its next safe point instead of dying mid-step.

A machine that is shut down, a scheduler's time limit and a user's Ctrl-C all send a signal; a training run
killed by it loses every step since its last regular checkpoint (up to half an epoch in the regime runs).
`stop_requests()` turns the first SIGTERM or SIGINT into a flag that the loop reads after each step (it then
saves a checkpoint and returns), and passes it on to the request's listeners (the grid forwards it to the
commands it runs); a second one of either restores the default handlers and re-raises, so a hung job can
still be killed. A signal sent to a whole process group (a terminal's Ctrl-C, `kill -- -PGID`) reaches a
grid's commands twice, directly and forwarded by the grid, within milliseconds: a repeat within
`SAME_REQUEST_S` of the first is taken as the same request. Handlers can only be installed from the main thread; elsewhere (a
thread pool, some test runners) the context does nothing and the signals keep their usual meaning.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)
SAME_REQUEST_S = 1.0  # a repeat this soon after the first signal is the same request, delivered twice


@dataclass
class StopRequest:
    """The first stop signal received inside `stop_requests()` (None: none yet), and who is told of it."""

    signal: int | None = None
    at: float = 0.0  # time.monotonic() of the first signal
    listeners: list[Callable[[int], None]] = field(default_factory=list)

    @property
    def name(self) -> str:
        return signal.Signals(self.signal).name if self.signal is not None else ""


@contextmanager
def stop_requests() -> Iterator[StopRequest]:
    """Within the block, the first SIGTERM/SIGINT sets the yielded request instead of ending the process."""
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return
    previous = {s: signal.getsignal(s) for s in STOP_SIGNALS}

    def restore() -> None:
        for s, handler in previous.items():
            signal.signal(s, handler)

    def handler(signum: int, frame) -> None:
        if request.signal is not None:
            if time.monotonic() - request.at < SAME_REQUEST_S:
                return
            restore()  # the second request: stop now, the usual way
            signal.raise_signal(signum)
            return
        request.signal, request.at = signum, time.monotonic()
        for listener in request.listeners:
            listener(signum)

    for s in STOP_SIGNALS:
        signal.signal(s, handler)
    try:
        yield request
    finally:
        restore()
