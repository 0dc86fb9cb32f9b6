"""Subgoal-history and state encoders (hlsm-mat.md §1): φ_g and φ_s, both 128-d per subgoal step."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from alfredmat.model.config import ModelConfig


def sinusoidal_positions(length: int, dim: int) -> torch.Tensor:
    """(length, dim) fixed sine/cosine position table of the original transformer."""
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    table = torch.zeros(length, dim)
    table[:, 0::2] = torch.sin(pos * freq)
    table[:, 1::2] = torch.cos(pos * freq)
    return table


class HistoryEncoder(nn.Module):
    """Causal 2-layer transformer over [start, g_1, ..., g_{T-1}]; output row k encodes subgoals < k.

    Uses the standard pre-residual layer (the reference omits the residual around attention, a bug we do
    not reproduce). Each episode is its own sequence, so episodes in a batch never see each other.
    """

    def __init__(self, cfg: ModelConfig, max_len: int = 128) -> None:
        super().__init__()
        self.cfg = cfg
        self.type_proj = nn.Linear(cfg.num_types, cfg.hidden)
        self.arg_proj = nn.Linear(cfg.num_classes, cfg.hidden)
        self.start = nn.Parameter(torch.randn(cfg.hidden) * 0.02)
        self.register_buffer("positions", sinusoidal_positions(max_len, cfg.hidden), persistent=False)
        layer = nn.TransformerEncoderLayer(cfg.hidden, cfg.history_heads, cfg.history_ff, cfg.dropout,
                                           batch_first=True)
        self.layers = nn.TransformerEncoder(layer, cfg.history_layers, enable_nested_tensor=False)

    def forward(self, hist_types: torch.Tensor, hist_args: torch.Tensor) -> torch.Tensor:
        """(E, T) GT subgoal types/args → (E, T, hidden)."""
        e, t = hist_types.shape
        past = (self.type_proj(F.one_hot(hist_types[:, :-1], self.cfg.num_types).float())
                + self.arg_proj(F.one_hot(hist_args[:, :-1], self.cfg.num_classes).float()))  # (E, T-1, D)
        seq = torch.cat([self.start.expand(e, 1, -1), past], dim=1) + self.positions[:t]  # (E, T, D)
        causal = nn.Transformer.generate_square_subsequent_mask(t, device=seq.device, dtype=seq.dtype)
        return self.layers(seq, mask=causal, is_causal=True)


class StateEncoder(nn.Module):
    """[classes seen anywhere (global max-pool of V_t) ‖ held multi-hot] → Linear → φ_s."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.proj = nn.Linear(2 * cfg.num_classes, cfg.hidden)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """(N, 2C) → (N, hidden)."""
        return self.proj(state)
