"""Episode samples from shards and their collation into model batches.

One sample = one (task_id, repeat_idx) annotation with its trajectory's subgoal rows in order. Every
step-dependent input (history, past-mask channels) is built inside its own episode, so a batch of
several episodes never leaks history between them (the reference code's batching does).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch
from torch.utils.data import Dataset

from alfredmat.model.features import (
    GRID_X,
    GRID_Z,
    NUM_BEV_CHANNELS,
    NUM_CELLS,
    NUM_TYPES,
    cell_map,
    mask_target,
    state_vector,
    step_bev,
    voxel_cells,
)
from alfredmat.model.shards import SplitData


@dataclass
class EpisodeSample:
    """Numpy inputs and labels of one episode of T subgoal steps."""

    text: str
    types: np.ndarray  # (T,) int64
    args: np.ndarray  # (T,) int64
    state: np.ndarray  # (T, 2*NUM_CLASSES) float32
    bev: np.ndarray  # (T, NUM_BEV_CHANNELS, NUM_CELLS) bool
    mask_target: np.ndarray  # (T, NUM_CELLS) float32, rows sum to 1 or 0
    has_mask: np.ndarray  # (T,) float32


def build_episode(split: SplitData, index: int) -> EpisodeSample:
    """Dense arrays of one episode; past masks accumulate over this episode's GT subgoals only."""
    ref, sg = split.episodes[index], split.subgoals
    rows = range(ref.start, ref.stop)
    t = len(rows)
    bev = np.zeros((t, NUM_BEV_CHANNELS, NUM_CELLS), dtype=bool)
    target = np.zeros((t, NUM_CELLS), dtype=np.float32)
    has = np.zeros(t, dtype=np.float32)
    state = np.stack([state_vector(sg.state_classes.row(r), int(sg.held[r])) for r in rows])
    past = np.zeros((NUM_TYPES, NUM_CELLS), dtype=bool)
    for k, r in enumerate(rows):
        vox, cls = sg.state_voxels.row(r), sg.state_classes.row(r)
        typ = int(sg.action[r])
        bev[k] = step_bev(vox, cls, sg.state_floor.row(r), past, typ, int(sg.argument[r]))
        target[k], has[k] = mask_target(sg.mask_voxels.row(r), bev[k, 0])
        past[typ] |= cell_map(voxel_cells(sg.mask_voxels.row(r)))
    return EpisodeSample(ref.text, sg.action[ref.start:ref.stop].copy(), sg.argument[ref.start:ref.stop].copy(),
                         state, bev, target, has)


class EpisodeDataset(Dataset):
    """Map-style dataset of EpisodeSample over a loaded split."""

    def __init__(self, split: SplitData) -> None:
        self.split = split

    def __len__(self) -> int:
        return len(self.split.episodes)

    def __getitem__(self, index: int) -> EpisodeSample:
        return build_episode(self.split, index)


@dataclass
class Batch:
    """A batch of E episodes with N subgoal steps in total (steps flattened episode by episode)."""

    input_ids: torch.Tensor  # (E, L)
    attention_mask: torch.Tensor  # (E, L)
    texts: list[str]
    episode_of: torch.Tensor  # (N,) episode of each step
    step_of: torch.Tensor  # (N,) index of the step inside its episode
    hist_types: torch.Tensor  # (E, Tmax) GT types, padded with 0 (never attended: causal)
    hist_args: torch.Tensor  # (E, Tmax)
    state: torch.Tensor  # (N, 2*NUM_CLASSES)
    bev: torch.Tensor  # (N, NUM_BEV_CHANNELS, 61, 61)
    type_target: torch.Tensor  # (N,)
    arg_target: torch.Tensor  # (N,)
    mask_target: torch.Tensor  # (N, NUM_CELLS)
    has_mask: torch.Tensor  # (N,)

    @property
    def num_episodes(self) -> int:
        """E."""
        return self.input_ids.shape[0]

    def to(self, device: torch.device | str) -> Batch:
        """A copy with every tensor on `device`."""
        moved = {f.name: getattr(self, f.name) for f in fields(self)}
        return Batch(**{k: v.to(device) if torch.is_tensor(v) else v for k, v in moved.items()})

    def select(self, episodes: list[int]) -> Batch:
        """The sub-batch of the given (ascending) episodes, e.g. one rank's share of a global batch."""
        assert episodes == sorted(episodes), "episodes must be ascending"
        keep = torch.isin(self.episode_of, torch.tensor(episodes))
        renum = torch.full((self.num_episodes,), -1, dtype=torch.long)
        renum[torch.tensor(episodes)] = torch.arange(len(episodes))
        idx = torch.tensor(episodes)
        step = {k: getattr(self, k)[keep] for k in ("step_of", "state", "bev", "type_target", "arg_target",
                                                     "mask_target", "has_mask")}
        return Batch(self.input_ids[idx], self.attention_mask[idx], [self.texts[i] for i in episodes],
                     renum[self.episode_of[keep]], hist_types=self.hist_types[idx], hist_args=self.hist_args[idx],
                     **step)


class Collator:
    """Tokenises the instructions and concatenates episode steps into a Batch."""

    def __init__(self, tokenizer, max_length: int = 50) -> None:
        self.tokenizer = tokenizer
        self.max_length = max_length

    def tokenize(self, texts: list[str]) -> dict[str, torch.Tensor]:
        """The batch's instructions as token ids and attention mask, padded to the batch's longest."""
        return self.tokenizer(texts, padding=True, truncation=True, max_length=self.max_length, return_tensors="pt")

    def __call__(self, samples: list[EpisodeSample]) -> Batch:
        texts = [s.text for s in samples]
        tok = self.tokenize(texts)
        lengths = [len(s.types) for s in samples]
        tmax = max(lengths)
        hist_t = torch.zeros(len(samples), tmax, dtype=torch.long)
        hist_a = torch.zeros(len(samples), tmax, dtype=torch.long)
        for e, s in enumerate(samples):
            hist_t[e, : len(s.types)] = torch.from_numpy(s.types)
            hist_a[e, : len(s.args)] = torch.from_numpy(s.args)
        cat = lambda name: torch.from_numpy(np.concatenate([getattr(s, name) for s in samples]))
        return Batch(
            input_ids=tok["input_ids"], attention_mask=tok["attention_mask"], texts=texts,
            episode_of=torch.repeat_interleave(torch.arange(len(samples)), torch.tensor(lengths)),
            step_of=torch.cat([torch.arange(n) for n in lengths]), hist_types=hist_t, hist_args=hist_a,
            state=cat("state"), bev=cat("bev").view(-1, NUM_BEV_CHANNELS, GRID_X, GRID_Z).float(),
            type_target=cat("types"), arg_target=cat("args"), mask_target=cat("mask_target"),
            has_mask=cat("has_mask"),
        )
