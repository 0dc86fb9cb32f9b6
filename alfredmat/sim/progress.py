"""A rich progress bar that reports episodes per second, as a `progress(done, total)` callback."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

from rich.progress import BarColumn, MofNCompleteColumn, Progress, ProgressColumn, Task, TimeElapsedColumn
from rich.text import Text


class _RateColumn(ProgressColumn):
    def render(self, task: Task) -> Text:
        return Text(f"{task.speed or 0.0:.1f} ep/s")


@contextlib.contextmanager
def episode_bar(label: str) -> Iterator[Callable[[int, int], None]]:
    """Yield a callback that moves the bar to `done` of `total` episodes."""
    with Progress("[bold]" + label, BarColumn(), MofNCompleteColumn(), _RateColumn(), TimeElapsedColumn(),
                  transient=False) as bar:
        task = bar.add_task(label, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)
        yield update
