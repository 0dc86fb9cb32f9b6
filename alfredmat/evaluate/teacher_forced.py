"""Teacher-forced metrics on a split's shards: per-type precision / recall / F1, argument accuracy,
and how often the mask head picks the right instance.

Counted per episode (every (trajectory, annotation) pair is a sample, as in the paper's Table 4), with
the ground-truth history, state and proposal, so that the numbers isolate the subgoal model from
the closed-loop dynamics.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch.utils.data import DataLoader

from alfredmat.alfred.vocab import SUBGOAL_TYPES
from alfredmat.model.data import Collator, EpisodeDataset
from alfredmat.model.features import PROPOSAL_OFFSET
from alfredmat.model.predict import SubgoalPredictor
from alfredmat.model.shards import load_split
from alfredmat.util.progress import progress_bar


@dataclass
class TypeScore:
    """Precision, recall and F1 of one subgoal type, with its ground-truth count."""

    precision: float
    recall: float
    f1: float
    support: int


@dataclass
class TeacherForced:
    """All teacher-forced figures of one split."""

    per_type: dict[str, TypeScore]
    type_accuracy: float
    argument_accuracy: float
    mask_instance_accuracy: float
    steps: int
    episodes: int

    def to_dict(self) -> dict:
        """JSON-ready."""
        return asdict(self)


def per_type_scores(truth: np.ndarray, pred: np.ndarray) -> dict[str, TypeScore]:
    """P / R / F1 per type over paired label arrays (types absent from the truth are left out)."""
    out = {}
    for i, name in enumerate(SUBGOAL_TYPES):
        tp = int(((pred == i) & (truth == i)).sum())
        fp = int(((pred == i) & (truth != i)).sum())
        fn = int(((pred != i) & (truth == i)).sum())
        if tp + fn == 0:
            continue
        p = tp / (tp + fp) if tp + fp else 0.0
        r = tp / (tp + fn)
        out[name] = TypeScore(round(p, 6), round(r, 6), round(2 * p * r / (p + r) if p + r else 0.0, 6), tp + fn)
    return out


@torch.no_grad()
def _batch_outcomes(predictor: SubgoalPredictor, batch) -> tuple[np.ndarray, ...]:
    out = predictor.model(batch.to(predictor.device))
    types = out.type_logits.argmax(-1)
    rows = torch.arange(len(batch.type_target), device=types.device)
    args = out.arg_logits[rows, batch.type_target].argmax(-1)
    proposal = batch.bev[rows, PROPOSAL_OFFSET + batch.type_target].flatten(1) > 0
    scores = torch.where(proposal, torch.softmax(out.mask_logits.float(), -1), torch.full_like(out.mask_logits, -1.0))
    chosen = scores.argmax(-1)
    hit = batch.mask_target[rows, chosen] > 0
    scorable = (batch.has_mask > 0) & proposal.any(-1)
    return (batch.type_target.cpu().numpy(), types.cpu().numpy(), batch.arg_target.cpu().numpy(),
            args.cpu().numpy(), hit.cpu().numpy(), scorable.cpu().numpy())


def teacher_forced(predictor: SubgoalPredictor, split_dir: str, batch_episodes: int = 16,
                   limit_episodes: int | None = None, show_progress: bool = True) -> TeacherForced:
    """Score the model on every episode of a shard split."""
    ds = EpisodeDataset(load_split(split_dir, limit_episodes=limit_episodes))
    loader = DataLoader(ds, batch_size=batch_episodes, shuffle=False,
                        collate_fn=Collator(predictor.tokenizer, predictor.model.cfg.max_text_len))
    parts: list[tuple[np.ndarray, ...]] = []
    with progress_bar("teacher-forced", len(ds), "ep", enabled=show_progress) as advance:
        for batch in loader:
            parts.append(_batch_outcomes(predictor, batch))
            advance(batch.num_episodes)
    t, tp, a, ap, hit, ok = (np.concatenate(x) for x in zip(*parts))
    has_arg = a > 0
    return TeacherForced(per_type_scores(t, tp), float((t == tp).mean()),
                         float((a[has_arg] == ap[has_arg]).mean()) if has_arg.any() else 0.0,
                         float(hit[ok].mean()) if ok.any() else 0.0, len(t), len(ds))
