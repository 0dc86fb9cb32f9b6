"""Shape settings of the subgoal model (`ModelConfig`) and of the `--lm tiny` language model
(`TinyLMConfig`); torch-free, so that the command line and the run directories' readers load them without
the model."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal, get_args

from alfredmat.alfred.vocab import NUM_CLASSES, SUBGOAL_TYPES

NUM_TYPES = len(SUBGOAL_TYPES)
AFFORDANCE_CHANNELS: tuple[str, ...] = (
    "observed", "obstacle", "pickable", "receptacle", "togglable", "openable", "ground",
)
NUM_AFFORDANCE = len(AFFORDANCE_CHANNELS)
# BEV layout (model/features.py): affordances, then past masks by subgoal type, then the argument proposal by type.
PAST_OFFSET = NUM_AFFORDANCE
PROPOSAL_OFFSET = NUM_AFFORDANCE + NUM_TYPES
NUM_BEV_CHANNELS = NUM_AFFORDANCE + 2 * NUM_TYPES

LMReadout = Literal["cls", "mean"]
LM_READOUTS: tuple[str, ...] = get_args(LMReadout)


@dataclass(frozen=True)
class ModelConfig:
    """HLSM high-level controller sizes (docs/training.md, "The model"); defaults are the paper's.

    Attributes:
        hidden: width of φ_l, φ_g, φ_s and of every layer outside the language model.
        num_types: subgoal types (7 interactions + Stop).
        num_classes: argument classes, index 0 = none.
        history_layers / history_heads / history_ff: the subgoal-history transformer.
        dropout: dropout of the history transformer.
        unet_channels: LingUNet width on the way down.
        unet_up_channels: LingUNet width on the way up.
        unet_lang_channels: output channels of the language-conditioned 1×1 kernels (HLSM: 32 → 16).
        unet_dropout: LingUNet dropout on its input and bottleneck (HLSM: 0.5; language-independent, so
            adversarial passes of the fused implementation share the masks).
        bev_channels: mask-head input channels (affordances, past masks, proposal).
        max_text_len: instruction length in tokens after truncation.
        lm_frozen: keep the language model fixed and cache its instruction vectors.
        lm_readout: the instruction vector, read from the LM's last layer: cls (HLSM: the first token's) |
            mean (over the instruction's tokens, padding excluded: all-MiniLM-L6-v2 was trained to be read
            this way).
    """

    hidden: int = 128
    num_types: int = NUM_TYPES
    num_classes: int = NUM_CLASSES
    history_layers: int = 2
    history_heads: int = 8
    history_ff: int = 128
    dropout: float = 0.1
    unet_channels: int = 32
    unet_up_channels: int = 16
    unet_lang_channels: int = 16
    unet_dropout: float = 0.5
    bev_channels: int = NUM_BEV_CHANNELS
    max_text_len: int = 50
    lm_frozen: bool = False
    lm_readout: LMReadout = "cls"

    def __post_init__(self) -> None:
        for name in ("hidden", "history_layers", "history_heads", "unet_channels", "unet_up_channels",
                     "unet_lang_channels"):
            if getattr(self, name) < 1:
                raise ValueError(f"ModelConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.hidden % self.history_heads:
            raise ValueError(f"ModelConfig.hidden={self.hidden} must be divisible by history_heads={self.history_heads}")
        for name in ("dropout", "unet_dropout"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"ModelConfig.{name} must be in [0, 1), got {getattr(self, name)}")
        if self.lm_readout not in LM_READOUTS:
            raise ValueError(f"ModelConfig.lm_readout must be one of {LM_READOUTS}, got {self.lm_readout!r}")

    def to_dict(self) -> dict:
        """Plain dict (for checkpoints and config.toml)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> ModelConfig:
        """Inverse of to_dict; unknown keys are an error so a foreign checkpoint cannot load silently."""
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown ModelConfig keys: {sorted(unknown)}")
        return cls(**data)


@dataclass(frozen=True)
class TinyLMConfig:
    """Size of the `--lm tiny` BERT and its tokenizer (alfredmat/model/language.py builds it).

    Attributes:
        vocab_size: WordPiece vocabulary size, learnt from the training instructions.
        hidden: hidden width.
        layers: transformer layers.
        heads: attention heads.
        intermediate: feed-forward width.
        max_positions: longest input in tokens.
        dropout: dropout of the BERT layers.
    """

    vocab_size: int = 2000
    hidden: int = 128
    layers: int = 2
    heads: int = 2
    intermediate: int = 256
    max_positions: int = 64
    dropout: float = 0.1
