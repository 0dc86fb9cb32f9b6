"""`alfredmat synth`'s settings, `SynthConfig`; light (no numpy), so that the command line generates its
options from the fields (alfredmat/cli_options.py)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SynthConfig:
    """A generated mini-ALFRED: how many rooms and demonstrations, from which seed.

    Attributes:
        out: root to write (data/json_2.1.0, data/splits/oct21.json, gen/layouts).
        scenes: rooms to generate; the last quarter is the unseen split.
        episodes_per_scene: expert trajectories per room (3 annotations each).
        seed: random seed: the same seed writes byte-identical files.
        targets_per_kind: draw task targets only from the first N pickupable classes of each room kind's pool
            (0: the whole pool). Distractors and movable receptacles still come from the whole pool. A small
            mini-ALFRED with the whole pool asks its held-out rooms for classes no training task named.
    """

    out: str  # a Path works too
    scenes: int = 8
    episodes_per_scene: int = 6
    seed: int = 0
    targets_per_kind: int = 0

    def __post_init__(self) -> None:
        if self.scenes < 1 or self.episodes_per_scene < 1:
            raise ValueError("--scenes and --episodes-per-scene must be at least 1")
        if self.targets_per_kind < 0:
            raise ValueError("--targets-per-kind must be 0 (the whole pool) or more")
