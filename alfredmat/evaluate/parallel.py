"""Episodes of an evaluation shared out over worker processes, their records returned in the split's order.

    alfredmat eval --run runs/mat --split unseen --alfred-root ~/alfred --workers 2

Each episode is a pure function of (checkpoint, configuration, episode): the world is built from the
trajectory, the perception noise and the sampling are seeded per episode, and a worker holds nothing
that one episode could leave to the next but caches of read-only inputs (the trajectory, the model,
the instruction's language embedding). So splitting the episodes over processes gives the same
records; `records` hands them back in the order of `todo`, so episodes.jsonl is the sequential run's,
line for line; the teacher-forced F1 runs in a worker beside them. Workers are started with `spawn` (a forked copy of a process that has already used
OpenMP threads can hang) and split the parent's torch threads between them (2 threads, 2 workers:
one each), so that they do not oversubscribe the cores.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

from alfredmat.util.memory import keep_freed_memory

T = TypeVar("T")
Evaluate = Callable[[Any], dict[str, Any]]

_evaluate: Evaluate | None = None  # a worker's episode function, set once by _init


def default_workers() -> int:
    """What `--workers 0` means: one worker per CPU core this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _threads_per_worker(workers: int) -> int:
    """The parent's torch threads split between the workers (at least one each)."""
    import torch

    return max(1, torch.get_num_threads() // workers)


def _init(evaluate: Evaluate, threads: int) -> None:
    """Worker start: its torch threads and the episode function (pickled once, not once per episode)."""
    global _evaluate
    import torch

    torch.set_num_threads(threads)
    keep_freed_memory()
    _evaluate = evaluate


def _work(item: Any) -> dict[str, Any]:
    assert _evaluate is not None, "worker not initialised"
    return _evaluate(item)


class _Done:
    """A result computed in this process, when asked for (the sequential path)."""

    def __init__(self, fn: Callable[[], Any]) -> None:
        self.fn = fn

    def get(self) -> Any:
        return self.fn()


def _call(fn: Callable[[], Any]) -> Any:
    return fn()


class Workers:
    """`workers` processes (or, for 1, this process): `map` an episode function over items in order, and
    `submit` a side job (the teacher-forced F1) that runs beside the episodes instead of after them.

    Functions sent to processes must be picklable (module-level functions or functools.partials of
    them). An exception raised in a worker is raised here, as in the sequential loop.
    """

    def __init__(self, workers: int = 1) -> None:
        self.workers = max(1, workers)
        self._pool = None

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.terminate() if exc[0] is not None else self._pool.close()
            self._pool.join()

    def _start(self, evaluate: Evaluate | None) -> Any:
        if self._pool is None:
            ctx = multiprocessing.get_context("spawn")
            self._pool = ctx.Pool(self.workers, initializer=_init,
                                  initargs=(evaluate, _threads_per_worker(self.workers)))
        return self._pool

    def submit(self, fn: Callable[[], Any], evaluate: Evaluate) -> Any:
        """Start fn() (in a worker when there are several); `.get()` returns its result. `evaluate` is the
        episode function `map` will be given (the workers are started with it)."""
        if self.workers == 1:
            return _Done(fn)
        return self._start(evaluate).apply_async(_call, (fn,))

    def map(self, evaluate: Evaluate, todo: Iterable[T]) -> Iterator[dict[str, Any]]:
        """evaluate(item) for each item of `todo`, in that order."""
        items = list(todo)
        if self.workers == 1 or (len(items) < 2 and self._pool is None):
            yield from (evaluate(item) for item in items)
            return
        # chunks of one: the episodes differ in length, and imap keeps the order whatever finishes first
        yield from self._start(evaluate).imap(_work, items, chunksize=1)

