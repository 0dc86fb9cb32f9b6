"""The two heads that adversarial passes re-run: the action predictor and the LingUNet mask head.

Both follow HLSM's layer structure (docs/training.md lists what still differs). The LingUNet's dropout
sits on its language-independent paths only (the BEV input and the bottleneck of the down path),
which `features` computes once per step, so the fused MAT implementation shares those masks between
passes and the heads themselves are deterministic given the features.

The LingUNet is written for the CPU's convolution library (docs/training.md, "Speed on the CPU"): every
activation stays channels-last (NHWC), the transposed convolutions run without their bias and add it
afterwards (with the bias inside, oneDNN's transposed convolution took 4 × longer on the 61 × 61 level),
and dropout at p = 1/2 draws one random bit per element instead of one random number.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from alfredmat.model.config import ModelConfig


class ActionPredictor(nn.Module):
    """HLSM's chained MLP on x = [φ_s ‖ φ_l ‖ φ_g]: x1 = A(x), x2 = A1(x1), x3 = A2([x1, x2]),
    logits = B([x1, x2, x3]), LeakyReLU after A, A1, A2.

    The raw input (and so δ) enters only the first layer. Returns type logits and a (types × classes)
    table of argument logits: row j = logits of p(arg | type j).
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d = cfg.hidden
        self.cfg = cfg
        self.a = nn.Linear(3 * d, d)
        self.a1 = nn.Linear(d, d)
        self.a2 = nn.Linear(2 * d, d)
        self.b = nn.Linear(3 * d, cfg.num_types * (1 + cfg.num_classes))

    def forward(self, phi_s: torch.Tensor, phi_l: torch.Tensor, phi_g: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, D) ×3 → type logits (N, types), argument logits (N, types, classes)."""
        x = torch.cat([phi_s, phi_l, phi_g], dim=-1)  # (N, 3D)
        x1 = F.leaky_relu(self.a(x))
        x2 = F.leaky_relu(self.a1(x1))
        x3 = F.leaky_relu(self.a2(torch.cat([x1, x2], -1)))
        out = self.b(torch.cat([x1, x2, x3], -1))
        k = self.cfg.num_types
        return out[:, :k], out[:, k:].view(-1, k, self.cfg.num_classes)


class LangKernel(nn.Module):
    """Per-sample 1×1 convolution C_in → C_out whose kernel is a linear function of the L2-normalised φ_l."""

    def __init__(self, hidden: int, c_in: int, c_out: int) -> None:
        super().__init__()
        self.c_in, self.c_out = c_in, c_out
        self.proj = nn.Linear(hidden, c_in * c_out)

    def forward(self, feat: torch.Tensor, phi_l: torch.Tensor) -> torch.Tensor:
        """(N, C_in, H, W), (N, D) → (N, C_out, H, W) channels-last: one batched matrix product on the
        NHWC view (a free view when `feat` is channels-last), so the transposed convolutions that read
        the result need no layout copy."""
        kernel = self.proj(F.normalize(phi_l, dim=-1)).view(-1, self.c_out, self.c_in)
        n, c, h, w = feat.shape
        pixels = feat.permute(0, 2, 3, 1).reshape(n, h * w, c)  # (N, HW, C_in)
        return torch.bmm(pixels, kernel.transpose(1, 2)).view(n, h, w, self.c_out).permute(0, 3, 1, 2)


_BIT_SHIFTS = torch.arange(8, dtype=torch.uint8)


def half_dropout(x: torch.Tensor) -> torch.Tensor:
    """Dropout at p = 1/2: each element kept (×2) with probability 1/2, from one random bit per element.

    The same distribution as `F.dropout(x, 0.5)`, drawn from torch's generator (so seeded and resumed
    alike), 10 × cheaper on the CPU, where bernoulli_ draws a number per element: on the 61 × 61 BEV input
    it was a third of an HLSM step. The mask follows x's memory layout.
    """
    if not (x.is_contiguous() or x.is_contiguous(memory_format=torch.channels_last)):
        x = x.contiguous()
    count = x.numel()
    random_bytes = torch.randint(0, 256, (math.ceil(count / 8),), dtype=torch.uint8, device=x.device)
    bits = random_bytes.unsqueeze(-1).bitwise_right_shift(_BIT_SHIFTS.to(x.device)).bitwise_and_(1).view(-1)
    keep = bits[:count].as_strided(x.size(), x.stride()).to(x.dtype)
    return x * keep.mul_(2.0)


class LingUNetDropout(nn.Dropout):
    """nn.Dropout whose p = 1/2 case is `half_dropout`."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training and self.p == 0.5:
            return half_dropout(x)
        return super().forward(x)


def conv_transpose_sum(layers: list[nn.ConvTranspose2d], inputs: list[torch.Tensor]) -> torch.Tensor:
    """Σ_i layers[i](inputs[i]) as one transposed convolution of the concatenated inputs, bias added after.

    The same function as the sum of the parts (the layers share stride and padding); on the CPU one
    convolution over the concatenation, without the bias inside, ran the 31 → 61 level ~3 × faster than
    two biased convolutions and their sum.
    """
    first = layers[0]
    weight = torch.cat([layer.weight for layer in layers], dim=0) if len(layers) > 1 else first.weight
    x = torch.cat(inputs, dim=1) if len(inputs) > 1 else inputs[0]
    y = F.conv_transpose2d(x, weight, None, first.stride, first.padding, first.output_padding)
    bias = sum(layer.bias for layer in layers if layer.bias is not None)
    return y + bias.view(1, -1, 1, 1) if isinstance(bias, torch.Tensor) else y


def pointwise_conv(layer: nn.Conv2d, x: torch.Tensor) -> torch.Tensor:
    """A 1 × 1 convolution to one channel, flattened: (N, C, H, W) → (N, H·W), as a matrix-vector product
    on the NHWC view (its backward is cheaper than the convolution's)."""
    n, c, h, w = x.shape
    pixels = x.permute(0, 2, 3, 1).reshape(n * h * w, c)
    return torch.mv(pixels, layer.weight.view(c)).view(n, h * w) + layer.bias


def instance_norm(layer: nn.InstanceNorm2d, x: torch.Tensor) -> torch.Tensor:
    """`layer(x)`, returned channels-last (InstanceNorm2d computes on an NCHW copy and returns NCHW)."""
    return layer(x).contiguous(memory_format=torch.channels_last)


class DownBlock(nn.Module):
    """Two 3×3 convs (the first stride 2), LeakyReLU after each, then InstanceNorm."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, 2, 1)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1)
        self.norm = nn.InstanceNorm2d(c_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, C_in, H, W) → (N, C_out, ⌈H/2⌉, ⌈W/2⌉)."""
        return instance_norm(self.norm, F.leaky_relu(self.conv2(F.leaky_relu(self.conv1(x)))))


class LingUNet(nn.Module):
    """A 3-level LingUNet over the 61×61 BEV with language-filtered skips; → one logit per cell.

    Down 61 → 31 → 16 → 8 (two convs per level, InstanceNorm), dropout on the input and on the
    bottleneck, a φ_l-conditioned 1×1 kernel (32 → 16 channels) on each level's features, transposed
    convs back up to 61 (InstanceNorm between them) and a 1×1 output conv. The up path's "conv of a
    concatenation" keeps one parameter per part (`up2` + `up2_skip`, `up1` + `up1_skip`) and runs as one
    convolution over the concatenation (`conv_transpose_sum`).
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        c, u, k = cfg.unet_channels, cfg.unet_up_channels, cfg.unet_lang_channels
        self.down = nn.ModuleList([DownBlock(cfg.bev_channels, c), DownBlock(c, c), DownBlock(c, c)])
        self.dropout = LingUNetDropout(cfg.unet_dropout)
        self.kernels = nn.ModuleList([LangKernel(cfg.hidden, c, k) for _ in range(3)])
        self.up3 = nn.ConvTranspose2d(k, u, 4, 2, 1)  # 8 → 16
        self.up2 = nn.ConvTranspose2d(u, u, 3, 2, 1)  # 16 → 31, from the deeper level
        self.up2_skip = nn.ConvTranspose2d(k, u, 3, 2, 1, bias=False)  # 16 → 31, from the skip
        self.up1 = nn.ConvTranspose2d(u, u, 3, 2, 1)  # 31 → 61
        self.up1_skip = nn.ConvTranspose2d(k, u, 3, 2, 1, bias=False)
        self.norm3, self.norm2 = nn.InstanceNorm2d(u), nn.InstanceNorm2d(u)
        self.out = nn.Conv2d(u, 1, 1)
        self.to(memory_format=torch.channels_last)  # NHWC: faster convolutions on CPU (oneDNN) and GPU

    def features(self, bev: torch.Tensor) -> list[torch.Tensor]:
        """Everything that depends on the BEV only (so adversarial passes can share it, dropout masks
        included): (N, C_in, 61, 61) → [(N, C, 31, 31), (N, C, 16, 16), (N, C, 8, 8)]."""
        x = self.dropout(bev.contiguous(memory_format=torch.channels_last))
        feats = []
        for conv in self.down:
            x = conv(x)
            feats.append(x)
        feats[-1] = self.dropout(feats[-1])  # the bottleneck
        return feats

    def decode(self, feats: list[torch.Tensor], phi_l: torch.Tensor) -> torch.Tensor:
        """Language-filtered skips and the up path → (N, 61*61) logits of the 2-D argument distribution."""
        skips = [kern(f, phi_l) for kern, f in zip(self.kernels, feats)]
        y = instance_norm(self.norm3, F.leaky_relu(conv_transpose_sum([self.up3], [skips[2]])))
        y = instance_norm(self.norm2, F.leaky_relu(conv_transpose_sum([self.up2, self.up2_skip], [y, skips[1]])))
        y = F.leaky_relu(conv_transpose_sum([self.up1, self.up1_skip], [y, skips[0]]))
        return pointwise_conv(self.out, y)

    def forward(self, bev: torch.Tensor, phi_l: torch.Tensor) -> torch.Tensor:
        """(N, C_in, 61, 61), (N, D) → (N, 61*61) logits."""
        return self.decode(self.features(bev), phi_l)
