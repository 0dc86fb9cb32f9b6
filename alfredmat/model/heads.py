"""The two heads that adversarial passes re-run: the action predictor and the LingUNet mask head.

Neither has dropout, so the fused MAT implementation (heads only per pass) and the naive one (whole
model per pass) compute the same function.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from alfredmat.model.config import ModelConfig


class ActionPredictor(nn.Module):
    """MLP on [φ_s ‖ φ_l ‖ φ_g]: three LeakyReLU layers, each fed the input again (skip concatenation).

    Returns type logits and a (types × classes) table of argument logits: row j = logits of p(arg | type j).
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d_in, d = 3 * cfg.hidden, cfg.hidden
        self.cfg = cfg
        self.l1 = nn.Linear(d_in, d)
        self.l2 = nn.Linear(d_in + d, d)
        self.l3 = nn.Linear(d_in + d, d)
        self.out = nn.Linear(d_in + d, cfg.num_types * (1 + cfg.num_classes))

    def forward(self, phi_s: torch.Tensor, phi_l: torch.Tensor, phi_g: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, D) ×3 → type logits (N, types), argument logits (N, types, classes)."""
        x = torch.cat([phi_s, phi_l, phi_g], dim=-1)  # (N, 3D)
        h = F.leaky_relu(self.l1(x))
        h = F.leaky_relu(self.l2(torch.cat([x, h], -1)))
        h = F.leaky_relu(self.l3(torch.cat([x, h], -1)))
        out = self.out(torch.cat([x, h], -1))
        k = self.cfg.num_types
        return out[:, :k], out[:, k:].view(-1, k, self.cfg.num_classes)


class LangKernel(nn.Module):
    """Per-sample 1×1 convolution whose (C × C) kernel is a linear function of φ_l (LingUNet's filters)."""

    def __init__(self, hidden: int, channels: int) -> None:
        super().__init__()
        self.channels = channels
        self.proj = nn.Linear(hidden, channels * channels)

    def forward(self, feat: torch.Tensor, phi_l: torch.Tensor) -> torch.Tensor:
        """(N, C, H, W), (N, D) → (N, C, H, W)."""
        kernel = self.proj(phi_l).view(-1, self.channels, self.channels)
        kernel = F.normalize(kernel.flatten(1), dim=1).view_as(kernel)
        return F.leaky_relu(torch.einsum("nchw,ndc->ndhw", feat, kernel))


class LingUNet(nn.Module):
    """A 3-level U-Net over the 61×61 BEV with language-conditioned skips; → one logit per cell.

    Sizes: 61 → 31 → 16 → 8 on the way down (stride-2 3×3 convs), transposed convs back up to 61. Each
    "conv of a concatenation" is written as a sum of convs over the parts (the same function), which
    lets the BEV-only parts (the down path and the BEV's share of the output layer) be computed once in
    `features` and shared by every adversarial pass, and avoids concatenations in the backward pass.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        c, u = cfg.unet_channels, cfg.unet_up_channels
        self.down = nn.ModuleList([nn.Conv2d(cfg.bev_channels, c, 3, 2, 1), nn.Conv2d(c, c, 3, 2, 1),
                                   nn.Conv2d(c, c, 3, 2, 1)])
        self.kernels = nn.ModuleList([LangKernel(cfg.hidden, c) for _ in range(3)])
        self.up3 = nn.ConvTranspose2d(c, u, 4, 2, 1)  # 8 → 16
        self.up2 = nn.ConvTranspose2d(u, u, 3, 2, 1)  # 16 → 31, from the deeper level
        self.up2_skip = nn.ConvTranspose2d(c, u, 3, 2, 1, bias=False)  # 16 → 31, from the skip
        self.up1 = nn.ConvTranspose2d(u, u, 3, 2, 1)  # 31 → 61
        self.up1_skip = nn.ConvTranspose2d(c, u, 3, 2, 1, bias=False)
        self.out = nn.Conv2d(u, 1, 1)
        self.out_bev = nn.Conv2d(cfg.bev_channels, 1, 1, bias=False)
        self.to(memory_format=torch.channels_last)  # NHWC: faster convolutions on CPU (oneDNN) and GPU

    def features(self, bev: torch.Tensor) -> list[torch.Tensor]:
        """Everything that depends on the BEV only (so adversarial passes can share it).

        (N, C_in, 61, 61) → [(N, C, 31, 31), (N, C, 16, 16), (N, C, 8, 8), (N, 1, 61, 61)].
        """
        bev = bev.contiguous(memory_format=torch.channels_last)
        feats, x = [], bev
        for conv in self.down:
            x = F.leaky_relu(conv(x))
            feats.append(x)
        return feats + [self.out_bev(bev)]

    def decode(self, feats: list[torch.Tensor], phi_l: torch.Tensor) -> torch.Tensor:
        """Language-filtered skips and the up path → (N, 61*61) logits of the 2-D argument distribution."""
        skips = [kern(f, phi_l) for kern, f in zip(self.kernels, feats[:3])]
        y = F.leaky_relu(self.up3(skips[2]))
        y = F.leaky_relu(self.up2(y) + self.up2_skip(skips[1]))
        y = F.leaky_relu(self.up1(y) + self.up1_skip(skips[0]))
        return (self.out(y) + feats[3]).flatten(1)

    def forward(self, bev: torch.Tensor, phi_l: torch.Tensor) -> torch.Tensor:
        """(N, C_in, 61, 61), (N, D) → (N, 61*61) logits."""
        return self.decode(self.features(bev), phi_l)
