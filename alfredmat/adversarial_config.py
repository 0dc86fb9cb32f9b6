"""MAT's settings, `AdversarialConfig`: the perturbation updates and their ε-balls (alfredmat/adversarial.py
runs them). Torch-free, so that the command line, the grid's checks and the report read it without the
model; the choices are `Literal` types defined here once."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Literal, get_args

from alfredmat.condition import MODALITIES, parse_perturb, parse_perturb_text
from alfredmat.defaults import DEFAULT_EPSILON_RATIO
from alfredmat.util.options import CONFIG_ONLY, flag

Optimizer = Literal["mat", "villa", "reference", "rdrop"]
Impl = Literal["auto", "fused", "naive"]
Step = Literal["literal", "scaled"]
OPTIMIZERS: tuple[str, ...] = get_args(Optimizer)
IMPLS: tuple[str, ...] = get_args(Impl)
STEPS: tuple[str, ...] = get_args(Step)


@dataclass(frozen=True)
class AdversarialConfig:
    """Perturbation settings; defaults are the paper's Table 1, except ε, which the paper does not give.

    Attributes:
        perturb: perturbed embeddings: any of l,g,s (a subset, or a string such as "l,g,s"), or none = the
            HLSM baseline (no perturbation).
        alpha: adversarial steps per update (mat, villa, rdrop) or passes (reference).
        optimizer: the perturbation update: mat | villa | reference | rdrop (no adversary, the dropout-only
            consistency control); see alfredmat/adversarial.py.
        eta: perturbation step size η, used by step scaled.
        rho1: first-moment decay ρ1 (mat).
        rho2: second-moment decay ρ2 (mat).
        step: literal: the paper's unit step Δ/‖Δ‖_F | scaled: η·Δ/‖Δ‖_F (both projected on the ε-ball).
        epsilon_ratio: ε-ball radius relative to the clean embedding's norm, ε_m = r·‖φ_m‖_F per episode;
            calibrated, docs/results/epsilon/README.md.
        epsilon_ratio_l: ratio for δ_l only (0 = epsilon-ratio).
        epsilon_ratio_g: ratio for δ_g only (0 = epsilon-ratio).
        epsilon_ratio_s: ratio for δ_s only (0 = epsilon-ratio).
        epsilon: an absolute ε-ball radius for every modality instead of the ratios (0 = relative).
        eps_num: the small constant inside √(v̂ + ε) of the mat update.
        kl_weight: λ of the symmetric KL.
        impl: fused: encoders once per step | naive: whole model per pass | auto: naive for reference and
            rdrop, else fused; `implementation` is the resolved one.
    """

    perturb: tuple[str, ...] = field(default=MODALITIES, metadata=flag(parse=parse_perturb_text))
    alpha: int = field(default=7, metadata=flag(min=1))
    optimizer: Optimizer = field(default="mat", metadata=flag(name="adv_optimizer"))
    eta: float = 1e-3
    rho1: float = 0.9
    rho2: float = 0.999
    step: Step = "literal"
    epsilon_ratio: float = DEFAULT_EPSILON_RATIO
    epsilon_ratio_l: float = 0.0
    epsilon_ratio_g: float = 0.0
    epsilon_ratio_s: float = 0.0
    epsilon: float = 0.0
    eps_num: float = field(default=1e-8, metadata=CONFIG_ONLY)
    kl_weight: float = 1.5
    impl: Impl = field(default="auto", metadata=flag(name="adv_impl"))

    def __post_init__(self) -> None:
        perturb = parse_perturb(self.perturb) if isinstance(self.perturb, str) else tuple(self.perturb)
        object.__setattr__(self, "perturb", perturb)
        bad = set(self.perturb) - set(MODALITIES)
        ratios = [self.epsilon_ratio_l, self.epsilon_ratio_g, self.epsilon_ratio_s]
        checks = [
            (not bad, f"perturb has unknown letters {sorted(bad)} (use l, g, s)"),
            (self.alpha >= 1, f"alpha must be >= 1, got {self.alpha}"),
            (self.optimizer in OPTIMIZERS, f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}"),
            (self.impl in IMPLS, f"impl must be one of {IMPLS}, got {self.impl!r}"),
            (self.step in STEPS, f"step must be one of {STEPS}, got {self.step!r}"),
            (self.eta > 0, f"eta must be > 0, got {self.eta}"),
            (self.epsilon_ratio > 0, f"epsilon_ratio must be > 0, got {self.epsilon_ratio}"),
            (min(ratios) >= 0 and self.epsilon >= 0, "per-modality epsilon ratios and epsilon must be >= 0"),
            (0 <= self.rho1 < 1 and 0 <= self.rho2 < 1, f"rho1, rho2 must be in [0, 1), got {self.rho1}, {self.rho2}"),
            (self.kl_weight >= 0 and self.eps_num > 0, "kl_weight must be >= 0 and eps_num > 0"),
            (not (self.optimizer == "rdrop" and self.impl == "fused"),
             "optimizer rdrop needs impl naive: fused passes share the dropout masks, so they would be identical"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"AdversarialConfig: {message}")

    @property
    def enabled(self) -> bool:
        """False for the HLSM baseline (no perturbation)."""
        return bool(self.perturb)

    @property
    def implementation(self) -> str:
        """fused | naive: `impl` with auto resolved (naive for reference, the code's estimator, and rdrop)."""
        if self.impl != "auto":
            return self.impl
        return "naive" if self.optimizer in ("reference", "rdrop") else "fused"

    @property
    def literal_step(self) -> bool:
        """True for the paper's unit step."""
        return self.step == "literal"

    def ratio(self, modality: str) -> float:
        """r_m: the modality's own ratio, or the shared one."""
        own = getattr(self, f"epsilon_ratio_{modality}")
        return own if own > 0 else self.epsilon_ratio

    def to_dict(self) -> dict:
        """Plain dict (perturb as a list)."""
        d = asdict(self)
        d["perturb"] = list(self.perturb)
        return d
