"""The MAT step against the paper's objective written out here, independently of alfredmat.adversarial.

Nothing below uses the adversarial module's losses, KL, update rules or passes: the δ_t sequence and
the objective L = L_cln + (1/α) Σ_t [L_at(δ_t) + λ·KL_sym(f(x), f(x+δ_t))] are computed from the
model's `encode` and `heads` with plain autograd, and the step's parameter gradient must equal
∇_θ L with the δ_t held fixed. Fused-vs-naive equality cannot catch a sign error in the ascent or a
dropped KL term (both share the pass code); this test does (see `test_the_check_tells_ascent_from_descent`).
"""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from alfredmat.adversarial import AdversarialConfig, adversarial_step
from alfredmat.model import Collator, EpisodeDataset, SubgoalModel, load_split
from alfredmat.model.language import build_tiny_lm
from alfredmat.model.synthetic import small_lm_config, small_model_config

ALPHA, RATIO, ETA, RHO1, RHO2, LAM = 3, 0.1, 1e-3, 0.9, 0.999, 1.5


@pytest.fixture(scope="module")
def model_and_episode(synthetic_shards):
    """Small model in eval mode (deterministic) and a batch of one episode (the paper's batch)."""
    torch.manual_seed(0)
    split = load_split(synthetic_shards)
    lm, tok = build_tiny_lm([e.text for e in split.episodes], small_lm_config())
    model = SubgoalModel(small_model_config(), lm).eval()
    return model, Collator(tok)([EpisodeDataset(split)[1]])


def _ce(out, b) -> torch.Tensor:
    """Type CE + CE of p(arg | GT type) + mask CE, each averaged over the episode's steps."""
    rows = torch.arange(len(b.type_target))
    type_ce = F.cross_entropy(out.type_logits, b.type_target)
    arg_ce = F.cross_entropy(out.arg_logits[rows, b.type_target], b.arg_target)
    mask_ce = (-(b.mask_target * F.log_softmax(out.mask_logits, -1)).sum(-1) * b.has_mask).mean()
    return type_ce + arg_ce + mask_ce


def _sym_kl(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per-row KL(p‖q) + KL(q‖p) of two logit tensors."""
    p, q = F.softmax(a, -1), F.softmax(b, -1)
    return (p * (p.log() - q.log())).sum(-1) + (q * (q.log() - p.log())).sum(-1)


def _kl(clean, adv, b) -> torch.Tensor:
    """Symmetric KL of p(type), p(arg | GT type) and (where a mask label exists) the mask, mean over steps."""
    rows = torch.arange(len(b.type_target))
    return (_sym_kl(clean.type_logits, adv.type_logits)
            + _sym_kl(clean.arg_logits[rows, b.type_target], adv.arg_logits[rows, b.type_target])
            + _sym_kl(clean.mask_logits, adv.mask_logits) * b.has_mask).mean()


def _heads(model, emb, deltas, b):
    return model.heads({k: v + deltas[k] if k in deltas else v for k, v in emb.items()}, b)


def paper_deltas(model, b, ascent: float = 1.0) -> list[dict[str, torch.Tensor]]:
    """δ_1..δ_α by the paper's MAT update with ε_m = r·‖φ_m‖_F (one episode: one Frobenius norm)."""
    with torch.no_grad():
        phi = model.encode(b)
    radius = {k: RATIO * phi[k].norm() for k in "lgs"}
    delta = {k: torch.zeros_like(phi[k]) for k in "lgs"}
    m = {k: torch.zeros_like(phi[k]) for k in "lgs"}
    v = {k: torch.zeros_like(phi[k]) for k in "lgs"}
    out = []
    for t in range(1, ALPHA + 1):
        leaf = {k: d.clone().requires_grad_(True) for k, d in delta.items()}
        grads = torch.autograd.grad(_ce(_heads(model, phi, leaf, b), b), [leaf[k] for k in "lgs"])
        for k, g in zip("lgs", grads):
            g = ascent * g
            m[k] = RHO1 * m[k] + (1 - RHO1) * g
            v[k] = RHO2 * v[k] + (1 - RHO2) * g * g
            step = ETA * (m[k] / (1 - RHO1 ** t)) / torch.sqrt(v[k] / (1 - RHO2 ** t) + 1e-8)
            d = delta[k] + step / step.norm()
            delta[k] = d * min(1.0, (radius[k] / d.norm()).item())
        out.append({k: d.clone() for k, d in delta.items()})
    return out


def objective_gradient(model, b, deltas, kl_weight: float = LAM) -> torch.Tensor:
    """∇_θ of the written objective with the δ_t as constants."""
    model.zero_grad(set_to_none=True)
    emb = model.encode(b)
    clean = model.heads(emb, b)
    loss = _ce(clean, b)
    for d in deltas:
        adv = _heads(model, emb, d, b)
        loss = loss + (_ce(adv, b) + kl_weight * _kl(clean, adv, b)) / len(deltas)
    loss.backward()
    return _flat(model)


def _flat(model) -> torch.Tensor:
    return torch.cat([p.grad.flatten() if p.grad is not None else torch.zeros(p.numel()) for p in model.parameters()])


def step_gradient(model, b, impl: str) -> torch.Tensor:
    model.zero_grad(set_to_none=True)
    cfg = AdversarialConfig(alpha=ALPHA, epsilon_ratio=RATIO, eta=ETA, rho1=RHO1, rho2=RHO2, kl_weight=LAM,
                            impl=impl)
    assert cfg.step == "literal" and cfg.optimizer == "mat" and cfg.perturb == ("l", "g", "s")  # the defaults
    adversarial_step(model, b, cfg)
    return _flat(model)


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return ((a - b).norm() / b.norm()).item()


@pytest.mark.parametrize("impl", ["fused", "naive"])
def test_step_gradient_is_the_gradient_of_the_written_objective(model_and_episode, impl: str) -> None:
    model, b = model_and_episode
    expected = objective_gradient(model, b, paper_deltas(model, b))
    assert _rel(step_gradient(model, b, impl), expected) < 1e-4


def test_the_check_tells_ascent_from_descent_and_a_dropped_kl(model_and_episode) -> None:
    """The tolerance above is far below what a sign error or a missing KL term changes."""
    model, b = model_and_episode
    good = objective_gradient(model, b, paper_deltas(model, b))
    descent = objective_gradient(model, b, paper_deltas(model, b, ascent=-1.0))
    no_kl = objective_gradient(model, b, paper_deltas(model, b), kl_weight=0.0)
    assert _rel(descent, good) > 1e-3 and _rel(no_kl, good) > 1e-3  # 10× the tolerance at least
