"""ALFRED checkout discovery and the splits file (one entry = one episode = (task, repeat_idx))."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from alfredmat.alfred.trajectory import TrajectoryError, load_json

SPLITS = ("train", "valid_seen", "valid_unseen", "tests_seen", "tests_unseen")
SPLIT_ALIASES = {"seen": "valid_seen", "unseen": "valid_unseen"}


class AlfredRootError(ValueError):
    """An ALFRED root that lacks the expected layout."""


@dataclass(frozen=True)
class Episode:
    """One (trajectory, annotation) pair of a split."""

    split: str
    task: str  # "<task folder>/<trial id>" (tests: "<trial id>")
    repeat_idx: int


@dataclass(frozen=True)
class AlfredRoot:
    """An ALFRED checkout: data/json_2.1.0, data/splits/oct21.json, gen/layouts."""

    root: Path

    @classmethod
    def find(cls, root: str | Path) -> AlfredRoot:
        """Check the layout; raises AlfredRootError naming what is missing."""
        r = Path(root).expanduser()
        for need in ("data/json_2.1.0", "data/splits/oct21.json", "gen/layouts"):
            if not (r / need).exists():
                raise AlfredRootError(f"{r}: not an ALFRED root ({need} is missing)")
        return cls(r)

    @property
    def layouts(self) -> Path:
        """The gen/layouts directory."""
        return self.root / "gen" / "layouts"

    def traj_path(self, split: str, task: str) -> Path:
        """Path of an episode's traj_data.json."""
        return self.root / "data" / "json_2.1.0" / split / task / "traj_data.json"

    def episodes(self, split: str) -> list[Episode]:
        """The split's episodes from oct21.json, in file order."""
        split = SPLIT_ALIASES.get(split, split)
        path = self.root / "data" / "splits" / "oct21.json"
        try:
            data = load_json(path)
        except TrajectoryError as e:
            raise AlfredRootError(f"{path}: {e}") from None
        if not isinstance(data, dict) or split not in data:
            raise AlfredRootError(f"{path}: no split {split!r} (has {sorted(data) if isinstance(data, dict) else []})")
        out = []
        for i, e in enumerate(data[split]):
            if not (isinstance(e, dict) and isinstance(e.get("task"), str) and isinstance(e.get("repeat_idx"), int)):
                raise AlfredRootError(f"{path}: {split}[{i}] is not {{task, repeat_idx}}")
            out.append(Episode(split, e["task"], e["repeat_idx"]))
        return out


def group_by_task(episodes: list[Episode]) -> dict[str, list[int]]:
    """Episodes → {task: [repeat_idx, ...]} keeping first-seen task order."""
    out: dict[str, list[int]] = {}
    for e in episodes:
        out.setdefault(e.task, []).append(e.repeat_idx)
    return out
