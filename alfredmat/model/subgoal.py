"""The HLSM subgoal model, split at the embeddings that MAT perturbs.

`encode` runs everything that no perturbation can reach once: the three encoders, giving φ_l, φ_g,
φ_s (one 128-d row per subgoal step), and the LingUNet's down path, which sees only the BEV. `heads`
maps (possibly perturbed) embeddings to type, argument and mask logits; `forward` is the two in
sequence. Keeping the split explicit is what lets the adversarial step re-run only the heads.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from alfredmat.model.config import ModelConfig
from alfredmat.model.data import Batch
from alfredmat.model.encoders import HistoryEncoder, StateEncoder
from alfredmat.model.features import NUM_CELLS
from alfredmat.model.heads import ActionPredictor, LingUNet
from alfredmat.model.language import LanguageEncoder


@dataclass
class Outputs:
    """Logits for N subgoal steps."""

    type_logits: torch.Tensor  # (N, types)
    arg_logits: torch.Tensor  # (N, types, classes)
    mask_logits: torch.Tensor  # (N, 61*61)


@dataclass
class LossTerms:
    """Per-episode means (E,) of each task loss and their sum."""

    type: torch.Tensor
    arg: torch.Tensor
    mask: torch.Tensor

    @property
    def per_episode(self) -> torch.Tensor:
        """(E,) type CE + argument CE + mask CE, weight 1 each."""
        return self.type + self.arg + self.mask

    @property
    def total(self) -> torch.Tensor:
        """Scalar batch loss: mean over episodes of each episode's mean over its steps."""
        return self.per_episode.mean()


def episode_mean(values: torch.Tensor, batch: Batch) -> torch.Tensor:
    """(N,) per-step values → (E,) mean over each episode's steps.

    Averaging per episode first makes the loss independent of how episodes are grouped into batches or
    ranks (and equals the paper's batch-of-one-episode loss).
    """
    e = batch.num_episodes
    sums = torch.zeros(e, dtype=values.dtype, device=values.device).index_add_(0, batch.episode_of, values)
    counts = torch.bincount(batch.episode_of, minlength=e).to(values.dtype)
    return sums / counts


def labelled_mask_rows(batch: Batch) -> torch.Tensor:
    """Indices of the steps with a mask label (every step but the final Stop in ALFRED's demos, 86.6 % on train: scripts/unlabelled-steps).

    The mask CE and the paper's mask KL are zero at the other steps whatever their logits, so training
    runs the LingUNet, its most expensive part, on these rows only (docs/training.md, "Speed on the CPU")."""
    return batch.has_mask.nonzero().squeeze(1)


def step_losses(out: Outputs, batch: Batch) -> dict[str, torch.Tensor]:
    """(N,) CE on type, CE on p(arg | GT type), CE of the 2-D mask distribution (0 where no mask)."""
    rows = torch.arange(out.type_logits.shape[0], device=out.type_logits.device)
    arg_given_type = out.arg_logits[rows, batch.type_target]  # (N, classes)
    mask_logp = F.log_softmax(out.mask_logits.float(), dim=-1)
    return {
        "type": F.cross_entropy(out.type_logits.float(), batch.type_target, reduction="none"),
        "arg": F.cross_entropy(arg_given_type.float(), batch.arg_target, reduction="none"),
        "mask": -(batch.mask_target * mask_logp).sum(-1) * batch.has_mask,
    }


def task_loss(out: Outputs, batch: Batch) -> LossTerms:
    """Per-episode task losses of a batch."""
    steps = step_losses(out, batch)
    return LossTerms(**{k: episode_mean(v, batch) for k, v in steps.items()})


class SubgoalModel(nn.Module):
    """HLSM high-level controller: language, history and state encoders, action predictor, LingUNet."""

    def __init__(self, cfg: ModelConfig, lm: nn.Module) -> None:
        super().__init__()
        self.cfg = cfg
        self.language = LanguageEncoder(lm, cfg.hidden, frozen=cfg.lm_frozen, readout=cfg.lm_readout)
        self.history = HistoryEncoder(cfg)
        self.state = StateEncoder(cfg)
        self.action = ActionPredictor(cfg)
        self.mask = LingUNet(cfg)

    def lm_parameters(self) -> list[nn.Parameter]:
        """Parameters of the pretrained language model (its own learning rate)."""
        return [p for p in self.language.lm.parameters() if p.requires_grad]

    def other_parameters(self) -> list[nn.Parameter]:
        """Every trainable parameter outside the language model."""
        lm = {id(p) for p in self.language.lm.parameters()}
        return [p for p in self.parameters() if id(p) not in lm and p.requires_grad]

    def encode_vectors(self, batch: Batch, phi_l: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """φ_l, φ_g, φ_s as (N, hidden) rows keyed by modality letter (`phi_l`: the (E, D) language
        embeddings when the caller already has them, e.g. cached across an episode's decisions)."""
        if phi_l is None:
            phi_l = self.language(batch.input_ids, batch.attention_mask, batch.texts)  # (E, D)
        hist = self.history(batch.hist_types, batch.hist_args)  # (E, T, D)
        return {"l": phi_l[batch.episode_of], "g": hist[batch.episode_of, batch.step_of],
                "s": self.state(batch.state)}

    def encode(self, batch: Batch, mask_rows: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """φ_l, φ_g, φ_s as (N, hidden) rows keyed by modality letter, and the BEV features `bev0..2`
        (of the rows `mask_rows` only, when given: see `labelled_mask_rows`)."""
        emb = self.encode_vectors(batch)
        bev = batch.bev if mask_rows is None else batch.bev[mask_rows]
        emb.update({f"bev{i}": f for i, f in enumerate(self.mask.features(bev))})
        return emb

    def heads(self, emb: dict[str, torch.Tensor], batch: Batch, mask_rows: torch.Tensor | None = None) -> Outputs:
        """Logits from (possibly perturbed) embeddings; φ_l is also the LingUNet's language context.

        With `mask_rows` (the rows `encode` computed BEV features for), the mask head runs on those rows
        only and every other row's mask logits are 0."""
        type_logits, arg_logits = self.action(emb["s"], emb["l"], emb["g"])
        feats = [emb[f"bev{i}"] for i in range(len(self.mask.down))]
        if mask_rows is None:
            return Outputs(type_logits, arg_logits, self.mask.decode(feats, emb["l"]))
        masks = type_logits.new_zeros(type_logits.shape[0], NUM_CELLS)
        if mask_rows.numel():
            masks = masks.index_copy(0, mask_rows, self.mask.decode(feats, emb["l"][mask_rows]))
        return Outputs(type_logits, arg_logits, masks)

    def forward(self, batch: Batch, deltas: dict[str, torch.Tensor] | None = None) -> Outputs:
        """Full model; `deltas` (modality → (N, hidden)) are added to the embeddings first."""
        emb = self.encode(batch)
        if deltas:
            emb = {k: v + deltas[k] if k in deltas else v for k, v in emb.items()}
        return self.heads(emb, batch)
