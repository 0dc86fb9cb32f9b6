"""The live table of a grid's cell states (rich), shared by the local launcher and the scheduler's."""

from __future__ import annotations

import threading


class LiveTable:
    """A rich Live table of cell states, refreshed from a background thread."""

    def __init__(self, states: dict[str, str], enabled: bool) -> None:
        self.states, self.enabled = states, enabled
        self._stop = threading.Event()

    def _render(self):
        from rich.table import Table

        t = Table(title="alfredmat grid")
        t.add_column("cell")
        t.add_column("state")
        colours = {"done": "green", "finished": "green", "failed": "red", "stopped": "magenta", "training": "yellow", "running": "yellow"}
        for name, st in self.states.items():
            t.add_row(name, f"[{colours.get(st.split(' ')[0], 'white')}]{st}")
        return t

    def __enter__(self) -> LiveTable:
        if self.enabled:
            from rich.console import Console
            from rich.live import Live

            self._live = Live(self._render(), console=Console(stderr=True), refresh_per_second=2)
            self._live.__enter__()
            self._thread = threading.Thread(target=self._loop, daemon=True)
            self._thread.start()
        return self

    def _loop(self) -> None:
        while not self._stop.wait(0.5):
            self._live.update(self._render())

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self._stop.set()
            self._live.update(self._render())
            self._live.__exit__(*exc)
