"""The evaluation directory: config record, append-only episodes.jsonl (one record per episode, however
often the run was interrupted or started), atomic JSON writes, and the one reader of each file in it."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from alfredmat.util.errors import read_json, read_toml
from alfredmat.util.jsonl import appender, read_jsonl
from alfredmat.util.log import get_logger
from alfredmat.util.provenance import record as provenance

log = get_logger(__name__)

RESULTS_FILE = "results.json"  # the evaluation's result, ALFRED's layout (evaluate/metrics.py)
F1_FILE = "f1.json"  # the teacher-forced figures beside it (`eval --policy model`)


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
        old = self.identity()
        if old is not None:
            diff = sorted(k for k in set(old) | set(clean) if not _same_value(old.get(k), clean.get(k)))
            if diff:
                raise RunDirError(f"{self.path} holds a run with different {', '.join(diff)}; use another --out")
            return
        self.write_json(ident, clean)
        (self.path / "config.toml").write_text(tomli_w.dumps(_tomlable(config)))
        self.write_json(self.path / "run.json", provenance())

    def identity(self) -> dict[str, Any] | None:
        """The recorded identity (identity.json), None before the first `record`; the one reader of that file."""
        ident = self.path / "identity.json"
        if not ident.exists():
            return None
        return read_json(ident, "delete it to start this evaluation afresh")

    def config(self) -> dict[str, Any]:
        """The recorded settings (config.toml as `record` wrote them); the one reader of that file."""
        return read_toml(self.path / "config.toml")

    def results(self, name: str = RESULTS_FILE) -> dict[str, Any]:
        """The evaluation's result as its job wrote it: results.json, or `eval --subgoals`'s
        subgoal_results.json (`name`) in its own directory; the one reader of those files. A damaged one is
        an UnreadableFileError naming it; a missing one an OSError."""
        return read_json(self.path / name, "evaluate again with the same --out to write it anew")

    def f1(self) -> dict[str, Any] | None:
        """The teacher-forced figures (f1.json), None when the evaluation scored none; the one reader of that file."""
        path = self.path / F1_FILE
        return read_json(path, "evaluate again with the same --out to write it anew") if path.is_file() else None

    def finished(self) -> set[tuple[str, int]]:
        """(task, repeat_idx) of every recorded episode."""
        return {(r["task"], r["repeat_idx"]) for r in self.records()}

    def records(self) -> list[dict[str, Any]]:
        """One record per episode (task, repeat_idx), the first written: a torn last line from a crash is
        ignored, and a duplicate (from a run before the lock existed) is dropped with a warning."""
        out: dict[tuple[str, int], dict[str, Any]] = {}
        dropped = 0
        for r in read_jsonl(self.path / "episodes.jsonl"):
            key = (r.get("task"), r.get("repeat_idx"))
            if key in out:
                dropped += 1
            else:
                out[key] = r
        if dropped:
            log.warning(f"alfredmat: {self.path / 'episodes.jsonl'}: {dropped} duplicate episode record(s) "
                        "ignored (each episode counts once)")
        return list(out.values())

    @contextlib.contextmanager
    def appender(self) -> Iterator[Callable[[dict[str, Any]], None]]:
        """A function that appends one record as a line and flushes it (a torn tail is repaired first)."""
        with appender(self.path / "episodes.jsonl") as append:
            yield append

    @staticmethod
    def write_json(path: Path, obj: Any) -> None:
        """Write JSON atomically (temporary name, then rename)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(obj, indent=2, ensure_ascii=False, allow_nan=False), encoding="utf-8")
        os.replace(tmp, path)


def _same_value(recorded: Any, given: Any) -> bool:
    """Equal, or two spellings of one existing path (relative and absolute, through a link): a resume from
    another directory or with the path written out is the same run."""
    if recorded == given:
        return True
    if isinstance(recorded, str) and isinstance(given, str) and recorded and given:
        try:
            return os.path.samefile(recorded, given)
        except OSError:
            return False
    return False


def _tomlable(d: dict[str, Any]) -> dict[str, Any]:
    """TOML has no null: drop None values (nested too)."""
    return {k: _tomlable(v) if isinstance(v, dict) else v for k, v in d.items() if v is not None}
