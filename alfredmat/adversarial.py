"""Adversarial training of the subgoal model: perturbation updates (mat, villa, reference, rdrop) and the step.

`adversarial_step(model, batch, cfg)` is a pure function of its inputs apart from accumulating
parameter gradients (`.grad`); the caller owns the optimiser. Perturbations δ_l, δ_g, δ_s are
(N, 128) tensors, one row per subgoal step, added to φ_l, φ_g, φ_s (docs/training.md, "MAT: the paper
versus the public code"):

* `mat`, `villa` (the paper): L = L_cln + (1/α) Σ_{t=1..α} (L_at(δ_t) + λ·symKL(f(x), f(x+δ_t))),
  δ_0 = 0, each δ_t one update from δ_{t-1} using ∇_δ CE at δ_{t-1} (so α updates, α+1 head passes,
  the first of which is the clean one). Norms and the ε-ball are per episode (Frobenius norm of the
  episode's (T, 128) block), which for the paper's batch of one episode is exactly its formula.
* `reference` (the public code): α passes at δ_0 = 0, δ_1, …, δ_{α-1}; each back-propagates
  (CE + λ·KL_mean)/α; KL against the detached first pass; the update of §3.
* `rdrop` (a control arm, no adversary): the `mat` objective with δ_t = 0, so that its α passes
  differ only by their independent dropout masks (R-Drop); it isolates the consistency-regularisation
  part of MAT from the adversarial part.

Step and radius (mat, villa): the paper's unit step δ ← Π_ε(δ + Δ/‖Δ‖_F) by default (`step="literal"`),
or η·Δ/‖Δ‖_F (`step="scaled"`). The radius of each modality's ε-ball is relative to the clean embedding
it perturbs, ε_m = r_m · ‖φ_m‖_F per episode (detached), so δ_l, δ_g and δ_s perturb their inputs by
the same relative amount; an absolute `epsilon` > 0 replaces it for all three.

`impl="fused"` runs the encoders once and only the heads per pass, accumulating gradients on detached
encoder outputs and back-propagating them through the encoders once at the end; `impl="naive"` re-runs
the whole model per pass. With dropout off both give the same parameter gradients; in train mode they
are different estimators (naive draws new dropout masks per pass, so its KL also measures dropout
noise). `reference` and `rdrop` default to naive (the public code's estimator, and the only one under
which rdrop's passes differ). The δ-dependent head passes always run in fp32, also under bf16 autocast,
so that rounding does not swamp δ.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass

import torch

from alfredmat.adversarial_config import (  # noqa: F401 (re-exported: the settings' old home)
    IMPLS,
    OPTIMIZERS,
    STEPS,
    AdversarialConfig,
)
from alfredmat.condition import MODALITIES, parse_perturb  # noqa: F401 (parse_perturb re-exported)
from alfredmat.defaults import DEFAULT_EPSILON_RATIO  # noqa: F401 (re-exported)
from alfredmat.model.data import Batch
from alfredmat.model.subgoal import Outputs, SubgoalModel, episode_mean, labelled_mask_rows, task_loss

Deltas = dict[str, torch.Tensor]


# --- per-episode norms -----------------------------------------------------------------------------
def episode_norm(x: torch.Tensor, episode_of: torch.Tensor, num_episodes: int) -> torch.Tensor:
    """(N, D) → (N, 1): the Frobenius norm of each row's episode block."""
    sq = torch.zeros(num_episodes, dtype=x.dtype, device=x.device).index_add_(0, episode_of, x.pow(2).sum(-1))
    return sq.sqrt()[episode_of].unsqueeze(-1)


def project(delta: torch.Tensor, epsilon: float | torch.Tensor, episode_of: torch.Tensor,
            num_episodes: int) -> torch.Tensor:
    """Π onto the ε-ball, per episode: rescale blocks whose Frobenius norm exceeds ε (a number, or an
    (N, 1) radius per row, equal within an episode)."""
    norm = episode_norm(delta, episode_of, num_episodes)
    return delta * torch.clamp(epsilon / norm.clamp_min(1e-30), max=1.0)


# --- update rules (pure) -----------------------------------------------------------------------------
@dataclass
class Moments:
    """Running first/second moments and the number t of updates made so far."""

    m: torch.Tensor
    v: torch.Tensor
    t: int = 0


def mat_update(delta: torch.Tensor, grad: torch.Tensor, mom: Moments, cfg: AdversarialConfig,
               episode_of: torch.Tensor, num_episodes: int, radius: float | torch.Tensor | None = None
               ) -> tuple[torch.Tensor, Moments]:
    """The paper's MAT update: moments, bias correction, m̂/√(v̂+ε), normalised step, projection on
    the ball of `radius` (default: cfg.epsilon)."""
    t = mom.t + 1
    m = cfg.rho1 * mom.m + (1 - cfg.rho1) * grad
    v = cfg.rho2 * mom.v + (1 - cfg.rho2) * grad.pow(2)
    m_hat, v_hat = m / (1 - cfg.rho1 ** t), v / (1 - cfg.rho2 ** t)
    step = cfg.eta * m_hat / torch.sqrt(v_hat + cfg.eps_num)
    direction = step / episode_norm(step, episode_of, num_episodes).clamp_min(1e-30)
    scale = 1.0 if cfg.literal_step else cfg.eta
    radius = cfg.epsilon if radius is None else radius
    return project(delta + scale * direction, radius, episode_of, num_episodes), Moments(m, v, t)


def villa_update(delta: torch.Tensor, grad: torch.Tensor, cfg: AdversarialConfig,
                 episode_of: torch.Tensor, num_episodes: int, radius: float | torch.Tensor | None = None
                 ) -> torch.Tensor:
    """VILLA's update: normalised gradient ascent δ ← Π(δ + g/‖g‖_F) (η·g/‖g‖_F with step="scaled")."""
    direction = grad / episode_norm(grad, episode_of, num_episodes).clamp_min(1e-30)
    scale = 1.0 if cfg.literal_step else cfg.eta
    radius = cfg.epsilon if radius is None else radius
    return project(delta + scale * direction, radius, episode_of, num_episodes)


def reference_update(delta: torch.Tensor, grad: torch.Tensor, mom: Moments, cfg: AdversarialConfig
                     ) -> tuple[torch.Tensor, Moments]:
    """The public code's rule (docs/training.md, the `reference` column), bugs included.

    Row-normalised gradient, both decays `rho1`, bias-corrected values written back into the buffers
    (so the correction compounds), step η·m̂/‖v̂_row‖₂ (a scalar per row), no projection.
    """
    t = mom.t + 1
    g = grad / grad.norm(dim=-1, keepdim=True).clamp_min(1e-30)
    m = (cfg.rho1 * mom.m + (1 - cfg.rho1) * g) / (1 - cfg.rho1 ** t)
    v = (cfg.rho1 * mom.v + (1 - cfg.rho1) * g.pow(2)) / (1 - cfg.rho1 ** t)
    step = cfg.eta * m / v.norm(dim=-1, keepdim=True).clamp_min(1e-30)
    return delta + step, Moments(m, v, t)


def embedding_norms(emb: Deltas, batch: Batch) -> Deltas:
    """(N, 1) Frobenius norm of each row's episode block of each clean embedding (detached)."""
    return {k: episode_norm(v.detach().float(), batch.episode_of, batch.num_episodes) for k, v in emb.items()}


class Perturbation:
    """δ for each perturbed modality, its optimiser state and ε-ball; `update` applies the configured rule.

    `norms` are the clean embeddings' per-episode norms (`embedding_norms`): they set the radii
    ε_m = r_m·‖φ_m‖_F and the logged ratios ‖δ_m‖_F / ‖φ_m‖_F.
    """

    def __init__(self, cfg: AdversarialConfig, hidden: int, batch: Batch, norms: Deltas) -> None:
        self.cfg, self.batch, self.norms = cfg, batch, norms
        rows, device = batch.episode_of.shape[0], batch.episode_of.device
        self.deltas = {k: torch.zeros(rows, hidden, device=device) for k in cfg.perturb}
        self.moments = {k: Moments(torch.zeros_like(d), torch.zeros_like(d)) for k, d in self.deltas.items()}
        self.radius = {k: cfg.epsilon if cfg.epsilon > 0 else cfg.ratio(k) * norms[k] for k in cfg.perturb}

    def update(self, grads: Deltas) -> None:
        """One update of every δ from its gradient (rdrop: δ stays 0)."""
        seg, e = self.batch.episode_of, self.batch.num_episodes
        for k in self.cfg.perturb:
            d, g = self.deltas[k], grads[k].float()
            if self.cfg.optimizer == "mat":
                self.deltas[k], self.moments[k] = mat_update(d, g, self.moments[k], self.cfg, seg, e, self.radius[k])
            elif self.cfg.optimizer == "villa":
                self.deltas[k] = villa_update(d, g, self.cfg, seg, e, self.radius[k])
            elif self.cfg.optimizer == "reference":
                self.deltas[k], self.moments[k] = reference_update(d, g, self.moments[k], self.cfg)

    def leaves(self) -> Deltas:
        """Fresh leaf copies of the current δ that collect ∇_δ on backward."""
        return {k: d.detach().clone().requires_grad_(True) for k, d in self.deltas.items()}

    def ratios(self) -> dict[str, float]:
        """delta_ratio_<m>: ‖δ_m‖_F / ‖φ_m‖_F of the current δ, mean over the batch's episodes (0 if unperturbed)."""
        seg, e = self.batch.episode_of, self.batch.num_episodes
        out = {}
        for k in MODALITIES:
            if k in self.deltas:
                ratio = episode_norm(self.deltas[k], seg, e) / self.norms[k].clamp_min(1e-30)  # (N, 1), per episode
                out[f"delta_ratio_{k}"] = episode_mean(ratio[:, 0], self.batch).mean().item()
            else:
                out[f"delta_ratio_{k}"] = 0.0
        return out


# --- KL terms ------------------------------------------------------------------------------------------
def _sym_kl(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Elementwise terms of KL(p‖q) + KL(q‖p) = Σ (p − q)(log p − log q) for logits a, b (softmax on -1)."""
    la, lb = torch.log_softmax(a.float(), -1), torch.log_softmax(b.float(), -1)
    return (la.exp() - lb.exp()) * (la - lb)


def paper_kl(clean: Outputs, adv: Outputs, batch: Batch) -> torch.Tensor:
    """(E,) symmetric KL of type, p(arg | GT type) and (where a mask label exists) mask distributions."""
    rows = torch.arange(batch.type_target.shape[0], device=batch.type_target.device)
    per_step = (_sym_kl(clean.type_logits, adv.type_logits).sum(-1)
                + _sym_kl(clean.arg_logits[rows, batch.type_target], adv.arg_logits[rows, batch.type_target]).sum(-1)
                + _sym_kl(clean.mask_logits, adv.mask_logits).sum(-1) * batch.has_mask)
    return episode_mean(per_step, batch)


def reference_kl(clean: Outputs, adv: Outputs, batch: Batch) -> torch.Tensor:
    """(E,) the code's KL: type, whole type×arg table and mask, each averaged over its elements."""
    per_step = (_sym_kl(clean.type_logits, adv.type_logits).mean(-1)
                + _sym_kl(clean.arg_logits, adv.arg_logits).mean((-2, -1))
                + _sym_kl(clean.mask_logits, adv.mask_logits).mean(-1))
    return episode_mean(per_step, batch)


# --- the step ---------------------------------------------------------------------------------------------
ZERO_RATIOS = {f"delta_ratio_{k}": 0.0 for k in MODALITIES}


@dataclass
class StepResult:
    """Scalar diagnostics of one step (the gradients are in the parameters' .grad)."""

    loss: float  # the objective that was back-propagated
    clean: float
    type: float
    arg: float
    mask: float
    adv: float = 0.0  # mean perturbed CE over the passes
    kl: float = 0.0  # mean KL over the passes
    adv_gain: float = 0.0  # mean over the perturbed passes of L_at(δ_t) − L_cln (> 0: δ is adversarial)
    delta_ratio_l: float = 0.0  # ‖δ_m‖_F / ‖φ_m‖_F of the last δ, mean over episodes (0: not perturbed)
    delta_ratio_g: float = 0.0
    delta_ratio_s: float = 0.0
    type_acc: float = 0.0  # clean pass: argmax type == ground truth, over steps
    arg_acc: float = 0.0  # clean pass: argmax p(arg | GT type) == ground truth, over steps with an argument


def _detached(out: Outputs, requires_grad: bool) -> Outputs:
    """Outputs cut from the graph (optionally as leaves that collect the KL gradient)."""
    return Outputs(*(t.detach().requires_grad_(requires_grad) for t in (out.type_logits, out.arg_logits,
                                                                          out.mask_logits)))


def _accuracies(out: Outputs, batch: Batch) -> tuple[float, float]:
    """Teacher-forced type and argument accuracy of the clean pass (for metrics.jsonl)."""
    with torch.no_grad():
        type_ok = (out.type_logits.argmax(-1) == batch.type_target).float().mean().item()
        rows = torch.arange(len(batch.type_target), device=batch.type_target.device)
        has_arg = batch.arg_target > 0
        arg_pred = out.arg_logits[rows, batch.type_target].argmax(-1)
        arg_ok = (arg_pred == batch.arg_target)[has_arg].float().mean().item() if has_arg.any() else 0.0
    return type_ok, arg_ok


def _result(clean_out: Outputs, clean_terms, batch: Batch, loss: float, adv: list[float], kl: list[float],
            ratios: dict[str, float], gains: list[float]) -> StepResult:
    """Collect floats for logging."""
    mean = lambda xs: sum(xs) / len(xs) if xs else 0.0
    type_acc, arg_acc = _accuracies(clean_out, batch)
    return StepResult(loss, clean_terms.total.item(), clean_terms.type.mean().item(), clean_terms.arg.mean().item(),
                      clean_terms.mask.mean().item(), mean(adv), mean(kl), mean(gains), type_acc=type_acc,
                      arg_acc=arg_acc, **ratios)


Forward = Callable[[Deltas], tuple[Outputs, Deltas]]  # δ → (outputs, the clean embeddings φ of this pass)


def _paper_passes(forward: Forward, batch: Batch, cfg: AdversarialConfig,
                  hidden: int) -> tuple[StepResult, Outputs, Outputs, torch.Tensor]:
    """mat/villa/rdrop: clean pass, then α updates each followed by a perturbed pass; all backwards done.

    Returns the diagnostics, the clean outputs (with graph), their KL-gradient leaves and the clean
    loss: the caller back-propagates L_cln and the accumulated KL gradient through the clean graph in
    one backward (`_push_clean`).
    """
    ascend = cfg.optimizer != "rdrop"  # rdrop: no adversary, δ stays 0
    zero = {k: torch.zeros(batch.episode_of.shape[0], hidden, device=batch.episode_of.device,
                           requires_grad=ascend) for k in cfg.perturb}
    clean, emb = forward(zero)
    pert = Perturbation(cfg, hidden, batch, embedding_norms({k: emb[k] for k in cfg.perturb}, batch))
    clean_terms = task_loss(clean, batch)
    grads = (dict(zip(zero, torch.autograd.grad(clean_terms.per_episode.sum(), list(zero.values()),
                                                retain_graph=True))) if ascend else {})  # ∇_δ Σ_e CE at δ = 0
    clean_ref = _detached(clean, requires_grad=True)
    total, adv_log, kl_log = clean_terms.total.item(), [], []
    for t in range(1, cfg.alpha + 1):
        if ascend:
            pert.update(grads)
        deltas = pert.leaves() if ascend else {}
        adv, _ = forward(deltas)
        adv_terms, kl = task_loss(adv, batch), paper_kl(clean_ref, adv, batch)
        if ascend and t < cfg.alpha:
            grads = dict(zip(deltas, torch.autograd.grad(adv_terms.per_episode.sum(), list(deltas.values()),
                                                         retain_graph=True)))
        objective = (adv_terms.total + cfg.kl_weight * kl.mean()) / cfg.alpha
        objective.backward()
        total += objective.item()
        adv_log.append(adv_terms.total.item()), kl_log.append(kl.mean().item())
    gains = [a - clean_terms.total.item() for a in adv_log]
    ratios = pert.ratios() if ascend else dict(ZERO_RATIOS)
    return (_result(clean, clean_terms, batch, total, adv_log, kl_log, ratios, gains), clean, clean_ref,
            clean_terms.total)


def _reference_passes(forward: Forward, batch: Batch, cfg: AdversarialConfig, hidden: int) -> StepResult:
    """reference: α passes from δ = 0, each back-propagating (CE + λ KL)/α, α−1 updates in between."""
    pert, clean_ref, clean_terms, total, adv_log, kl_log = None, None, None, 0.0, [], []
    for t in range(cfg.alpha):
        deltas = pert.leaves() if pert else {k: torch.zeros(batch.episode_of.shape[0], hidden,
                                                            device=batch.episode_of.device, requires_grad=True)
                                             for k in cfg.perturb}
        out, emb = forward(deltas)
        if pert is None:
            pert = Perturbation(cfg, hidden, batch, embedding_norms({k: emb[k] for k in cfg.perturb}, batch))
        terms = task_loss(out, batch)
        if clean_ref is None:
            clean_ref, clean_terms = _detached(out, requires_grad=False), terms
        kl = reference_kl(clean_ref, out, batch)
        objective = (terms.total + cfg.kl_weight * kl.mean()) / cfg.alpha
        objective.backward()
        total += objective.item()
        adv_log.append(terms.total.item()), kl_log.append(kl.mean().item())
        if t < cfg.alpha - 1:
            pert.update({k: d.grad for k, d in deltas.items()})
    gains = [a - adv_log[0] for a in adv_log[1:]]  # the perturbed passes against the first (clean) one
    return _result(clean_ref, clean_terms, batch, total, adv_log, kl_log, pert.ratios(), gains)


def _push_clean(clean: Outputs, clean_ref: Outputs, clean_loss: torch.Tensor) -> None:
    """One backward through the clean graph: L_cln plus the KL gradient accumulated on the clean outputs."""
    pairs = [(o, r.grad) for o, r in zip((clean.type_logits, clean.arg_logits, clean.mask_logits),
                                         (clean_ref.type_logits, clean_ref.arg_logits, clean_ref.mask_logits))
             if r.grad is not None]
    torch.autograd.backward([clean_loss] + [p[0] for p in pairs], [None] + [p[1] for p in pairs])


def _autocast(batch: Batch, dtype: torch.dtype | None):
    """Autocast context for the encoders (bf16 on CUDA), or a no-op."""
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device_type=batch.input_ids.device.type, dtype=dtype)


def _fp32(batch: Batch):
    """Autocast off: the δ-dependent head passes run in fp32 (bf16 rounding of φ + δ would swamp δ)."""
    return torch.autocast(device_type=batch.input_ids.device.type, enabled=False)


def _with_deltas(emb: Deltas, deltas: Deltas) -> Deltas:
    """emb + δ for the perturbed modalities."""
    return {k: v + deltas[k] if k in deltas else v for k, v in emb.items()}


def run_heads(model: SubgoalModel, emb: Deltas, batch: Batch, deltas: Deltas | None = None,
              mask_rows: torch.Tensor | None = None) -> Outputs:
    """The heads on φ (+ δ), in fp32 whatever the surrounding autocast."""
    with _fp32(batch):
        return model.heads(_with_deltas({k: v.float() for k, v in emb.items()}, deltas or {}), batch, mask_rows)


def _mask_rows(batch: Batch, cfg: AdversarialConfig) -> torch.Tensor | None:
    """The rows the mask head must run on: the labelled ones (`labelled_mask_rows`), except for
    `reference`, whose KL also compares the mask logits of unlabelled steps (the public code's)."""
    return None if cfg.optimizer == "reference" else labelled_mask_rows(batch)


def _fused_step(model: SubgoalModel, batch: Batch, cfg: AdversarialConfig, amp: torch.dtype | None) -> StepResult:
    """Encoders once; heads per pass on detached encoder outputs; one backward through the encoders."""
    rows = _mask_rows(batch, cfg)
    with _autocast(batch, amp):
        enc = model.encode(batch, rows)
    leaves = {k: v.detach().float().requires_grad_(True) for k, v in enc.items()}

    def forward(deltas: Deltas) -> tuple[Outputs, Deltas]:
        return run_heads(model, leaves, batch, deltas, rows), leaves

    if cfg.optimizer == "reference":
        result = _reference_passes(forward, batch, cfg, model.cfg.hidden)
    else:
        result, *clean = _paper_passes(forward, batch, cfg, model.cfg.hidden)
        _push_clean(*clean)
    pairs = [(enc[k], leaves[k].grad) for k in enc if leaves[k].grad is not None and enc[k].requires_grad]
    torch.autograd.backward([p[0] for p in pairs], [p[1].to(p[0].dtype) for p in pairs])
    return result


def _naive_step(model: SubgoalModel, batch: Batch, cfg: AdversarialConfig, amp: torch.dtype | None) -> StepResult:
    """The whole model, language model included, re-run for every pass (the reference's cost)."""
    rows = _mask_rows(batch, cfg)

    def forward(deltas: Deltas) -> tuple[Outputs, Deltas]:
        with _autocast(batch, amp):
            emb = model.encode(batch, rows)
        return run_heads(model, emb, batch, deltas, rows), emb

    if cfg.optimizer == "reference":
        return _reference_passes(forward, batch, cfg, model.cfg.hidden)
    result, *clean = _paper_passes(forward, batch, cfg, model.cfg.hidden)
    _push_clean(*clean)
    return result


def clean_step(model: SubgoalModel, batch: Batch, amp: torch.dtype | None = None) -> StepResult:
    """HLSM baseline: task loss, one backward (the heads in fp32, as in the adversarial passes); the mask
    head on the labelled rows only."""
    rows = labelled_mask_rows(batch)
    with _autocast(batch, amp):
        emb = model.encode(batch, rows)
    out = run_heads(model, emb, batch, mask_rows=rows)
    terms = task_loss(out, batch)
    terms.total.backward()
    return _result(out, terms, batch, terms.total.item(), [], [], dict(ZERO_RATIOS), [])


def adversarial_step(model: SubgoalModel, batch: Batch, cfg: AdversarialConfig,
                     amp: torch.dtype | None = None) -> StepResult:
    """Accumulate the gradients of one training step into the parameters' .grad; returns diagnostics."""
    if not cfg.enabled:
        return clean_step(model, batch, amp)
    return (_fused_step if cfg.implementation == "fused" else _naive_step)(model, batch, cfg, amp)
