"""manifest.json: the typed, versioned description of one split's shards (one reader, one writer)."""

from __future__ import annotations

import json
import warnings
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from alfredmat.alfred import geometry as g
from alfredmat.alfred.vocab import ARGUMENT_CLASSES, SUBGOAL_TYPES
from alfredmat.preprocess.schema import FORMAT_VERSION
from alfredmat.sim import WORLD_VERSION
from alfredmat.util.errors import UnreadableFileError, read_json
from alfredmat.util.io import atomic_write_text

MANIFEST_FILE = "manifest.json"


class ManifestError(UnreadableFileError):
    """A manifest that cannot be used by this version of alfredmat (damaged, or another shard format): the
    one-line error naming the file."""


def grid_constants() -> dict:
    """The voxel-grid constants recorded with every shard set."""
    return {"size_xz": g.GRID_XZ, "size_y": g.GRID_Y, "voxel_m": g.VOXEL_M, "half_extent_m": g.GRID_HALF_M,
            "y0": 0.0, "flat_index": "(ix * 61 + iz) * 10 + iy"}


def _parse_version(version: str) -> tuple[int, int] | None:
    major, dot, minor = version.partition(".")
    return (int(major), int(minor)) if dot and major.isdigit() and minor.isdigit() else None


def check_version(version: str, path: Path) -> None:
    """Shards this alfredmat can read: MAJOR.MINOR with our major and a minor up to ours (a minor
    version only adds to the format; a newer minor may hold what this reader would drop)."""
    ours, theirs = _parse_version(FORMAT_VERSION), _parse_version(version)
    if theirs is None or theirs[0] != ours[0] or theirs[1] > ours[1]:
        raise ManifestError(path, f"shard format {version}, this alfredmat reads {FORMAT_VERSION}; "
                            "re-run `alfredmat preprocess`" + (" with a newer alfredmat" if theirs and theirs > ours
                                                              else ""))


@dataclass
class Manifest:
    """What a split directory holds and how it was made."""

    split: str
    source_root: str
    has_plans: bool
    format_version: str = FORMAT_VERSION
    grid: dict = field(default_factory=grid_constants)
    subgoal_types: list[str] = field(default_factory=lambda: list(SUBGOAL_TYPES))
    argument_classes: list[str] = field(default_factory=lambda: list(ARGUMENT_CLASSES))
    counts: dict[str, int] = field(default_factory=dict)
    shards: dict[str, list[dict]] = field(default_factory=dict)
    rejected: list[dict] = field(default_factory=list)
    config: dict = field(default_factory=dict)
    inventory: dict = field(default_factory=dict)  # the static-object inventory used: file, digest, provenance
    note: str = ""
    perception: dict = field(default_factory=dict)  # the maps' noisy perception profile; {} (absent): the oracle
    world_version: int = WORLD_VERSION  # the world's rules the maps were replayed in (absent: 1, before numbering)

    def write(self, directory: Path) -> None:
        """Write atomically (last, after every shard); oracle shards carry no `perception` key, as before."""
        d = asdict(self)
        if not d["perception"]:
            d.pop("perception")
        atomic_write_text(Path(directory) / MANIFEST_FILE, json.dumps(d, indent=1) + "\n")

    @classmethod
    def read(cls, directory: str | Path) -> Manifest:
        """Read and check the version (`check_version`); unknown keys warn. The one reader of manifest.json
        (the model's loader, the evaluation's inputs and the learning curve go through it): a missing,
        damaged or foreign file is a ManifestError naming it."""
        path = Path(directory) / MANIFEST_FILE
        try:
            raw = read_json(path, "re-run `alfredmat preprocess`")
        except UnreadableFileError as e:
            raise ManifestError(path, e.reason) from None
        except OSError as e:
            raise ManifestError(path, f"cannot read manifest ({e})") from None
        check_version(str(raw.get("format_version", "0")), path)
        raw.setdefault("world_version", 1)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - known)
        if unknown:
            warnings.warn(f"{path}: ignoring unknown manifest keys {unknown}", stacklevel=2)
        try:
            return cls(**{k: v for k, v in raw.items() if k in known})
        except TypeError as e:  # a required field missing
            raise ManifestError(path, f"not a shard manifest ({e}); re-run `alfredmat preprocess`") from None
