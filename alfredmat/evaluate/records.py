"""The evaluation directory: config record, append-only episodes.jsonl, atomic JSON writes."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from alfredmat.util.provenance import record as provenance


class RunDirError(ValueError):
    """An output directory that holds a different run."""


@dataclass
class RunDir:
    """An eval output directory; `record` must succeed before any episode runs."""

    path: Path

    def record(self, identity: dict[str, Any], config: dict[str, Any]) -> None:
        """Write config.toml and run.json (the provenance record: command, commit, versions), or check a
        resumed run's identity against them."""
        self.path.mkdir(parents=True, exist_ok=True)
        ident = self.path / "identity.json"
        clean = json.loads(json.dumps(identity))
        if ident.exists():
            old = json.loads(ident.read_text())
            if old != clean:
                diff = sorted(k for k in set(old) | set(clean) if old.get(k) != clean.get(k))
                raise RunDirError(f"{self.path} holds a run with different {', '.join(diff)}; use another --out")
            return
        self.write_json(ident, clean)
        (self.path / "config.toml").write_text(tomli_w.dumps(_tomlable(config)))
        self.write_json(self.path / "run.json", provenance())

    def finished(self) -> set[tuple[str, int]]:
        """(task, repeat_idx) of every recorded episode."""
        return {(r["task"], r["repeat_idx"]) for r in self.records()}

    def records(self) -> list[dict[str, Any]]:
        """Every complete line of episodes.jsonl (a torn last line from a crash is ignored)."""
        f = self.path / "episodes.jsonl"
        if not f.exists():
            return []
        out = []
        for line in f.read_bytes().splitlines():
            with contextlib.suppress(json.JSONDecodeError, UnicodeDecodeError):
                out.append(json.loads(line))
        return out

    @contextlib.contextmanager
    def appender(self) -> Iterator[Callable[[dict[str, Any]], None]]:
        """A function that appends one record as a line and flushes it."""
        with open(self.path / "episodes.jsonl", "ab") as f:
            def append(rec: dict[str, Any]) -> None:
                f.write(json.dumps(rec, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode() + b"\n")
                f.flush()
            yield append

    @staticmethod
    def write_json(path: Path, obj: Any) -> None:
        """Write JSON atomically (temporary name, then rename)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(obj, indent=2, ensure_ascii=False, allow_nan=False), encoding="utf-8")
        os.replace(tmp, path)


def _tomlable(d: dict[str, Any]) -> dict[str, Any]:
    """TOML has no null: drop None values (nested too)."""
    return {k: _tomlable(v) if isinstance(v, dict) else v for k, v in d.items() if v is not None}
