"""The method a run was trained with: one type for the grid's cells and the report's rows (no torch).

A condition is the perturbation set, α, the optimiser, MAT's step rule and ε. The HLSM baseline (no
perturbation) has none of the others, so they are normalised away here, once: a grid's baseline cell
and a report's baseline row are the same value whatever α or optimiser they were given.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

MODALITIES: tuple[str, ...] = ("l", "g", "s")  # the perturbable embeddings: language, goal, state
NONE = "none"
OPTIMIZER_NAMES = {"mat": "MAT", "villa": "VILLA update", "reference": "MAT (reference code)",
                   "rdrop": "R-Drop control (δ = 0, fresh dropout masks per pass)"}
# How the α + 1 passes of a step run (adversarial.py): fused = encoders once, the heads per pass, so every
# pass shares the step's dropout masks; naive = the whole model per pass, fresh dropout masks each pass.
IMPLS: tuple[str, ...] = ("fused", "naive")
IMPL_NAMES = {"fused": "fused (shared dropout masks)", "naive": "naive (fresh dropout masks per pass)"}


def default_impl(optimizer: str) -> str:
    """The implementation `impl = auto` resolves to: naive for the reference code's estimator and for
    rdrop (the only one under which its passes differ), fused otherwise (adversarial.py's rule)."""
    return "naive" if optimizer in ("reference", "rdrop") else "fused"


def parse_perturb(value: str | Iterable[str]) -> tuple[str, ...]:
    """'l,g,s' / 'lgs' / 'l' / ['s', 'l'] / 'none' → ('l', 'g', 's') etc. in that order; unknown letters
    raise ValueError. The one reading of a perturbation set (options, grid cells, config files)."""
    text = (value if isinstance(value, str) else ",".join(value)).strip().lower()
    if text in (NONE, ""):
        return ()
    letters = [c for c in text.replace(",", "").replace(" ", "")]
    bad = sorted(set(letters) - set(MODALITIES))
    if bad:
        raise ValueError(f"unknown perturbation {''.join(bad)!r} in {text!r}: use any of l, g, s (e.g. l,g,s) or none")
    return tuple(m for m in MODALITIES if m in letters)


def parse_perturb_text(value: str) -> tuple[str, ...]:
    """`parse_perturb` of an option's text, where an empty value (an unset shell variable) is an error, not
    the baseline."""
    if not value.strip():
        raise ValueError("empty: give any of l, g, s (e.g. l,g,s), or none for no perturbation")
    return parse_perturb(value)


@dataclass(frozen=True)
class Condition:
    """A grid cell without its seed, a report row without its seeds: what distinguishes two methods.

    `perturb` is kept as its canonical text ("l,g,s", "g,s", ..., "none"); for the baseline α is 0, the
    optimiser "-", the step literal and ε the default, whatever was given.
    """

    perturb: str
    alpha: int = 0
    optimizer: str = "mat"
    step: str = "literal"  # literal: the paper's unit step; scaled: η × the unit direction
    epsilon_ratio: float = 0.0  # ε_m = r·‖φ_m‖_F; 0: train's default ratio
    epsilon: float = 0.0  # an absolute ε for every modality (runs before the ratio); 0: the ratio
    impl: str = "auto"  # fused | naive (IMPLS); auto: the optimiser's default (`default_impl`); "-" for the baseline

    def __post_init__(self) -> None:
        perturb = ",".join(parse_perturb(self.perturb)) or NONE
        object.__setattr__(self, "perturb", perturb)
        if perturb == NONE:
            for name, value in (("alpha", 0), ("optimizer", "-"), ("step", "literal"), ("epsilon_ratio", 0.0),
                                ("epsilon", 0.0), ("impl", "-")):
                object.__setattr__(self, name, value)
            return
        if self.impl == "auto":
            object.__setattr__(self, "impl", default_impl(self.optimizer))
        if self.impl not in IMPLS:
            raise ValueError(f"unknown implementation {self.impl!r}: use one of {', '.join(IMPLS)} or auto")

    def __setstate__(self, state: dict) -> None:
        """A condition pickled before `impl` existed (a queued submitit job's) loads with the one it ran."""
        if "impl" not in state:
            state = {**state, "impl": "-" if state.get("perturb") == NONE else default_impl(state.get("optimizer", ""))}
        self.__dict__.update(state)

    @property
    def baseline(self) -> bool:
        """True for HLSM, the run without a perturbation."""
        return self.perturb == NONE

    @property
    def epsilon_text(self) -> str:
        """ε when it is not the default ratio ("r=0.1", "abs=1"), else ""."""
        if self.epsilon:
            return f"abs={self.epsilon:g}"
        return f"r={self.epsilon_ratio:g}" if self.epsilon_ratio else ""

    @property
    def name(self) -> str:
        """A grid cell's directory name before its seed: readable, unique within a grid."""
        if self.baseline:
            return "hlsm"
        eta = "-eta" if self.step == "scaled" else ""
        ratio = f"-r{self.epsilon_ratio:g}" if self.epsilon_ratio else ""
        impl = f"-{self.impl}" if self.impl != default_impl(self.optimizer) else ""
        return f"{self.optimizer}-{self.perturb.replace(',', '')}-a{self.alpha}{eta}{ratio}{impl}"

    @property
    def label(self) -> str:
        """A report row's label, in the paper's vocabulary."""
        if self.baseline:
            return "HLSM (no perturbation)"
        eta = ", η-scaled step" if self.step == "scaled" else ""
        eps = f", ε {self.epsilon_text}" if self.epsilon_text else ""
        impl = f", {IMPL_NAMES[self.impl]}" if self.impl != default_impl(self.optimizer) else ""
        return (f"{OPTIMIZER_NAMES.get(self.optimizer, self.optimizer)} δ={{{self.perturb}}} α={self.alpha}"
                f"{eta}{eps}{impl}")
