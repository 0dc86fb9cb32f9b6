"""MAT, VILLA and the reference code's update: hand-computed update rules and fused == naive gradients."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from alfredmat.adversarial import (
    AdversarialConfig,
    Moments,
    adversarial_step,
    mat_update,
    parse_perturb,
    project,
    reference_update,
    villa_update,
)
from alfredmat.model import Collator, EpisodeDataset, SubgoalModel, load_split
from alfredmat.model.language import build_tiny_lm
from alfredmat.model.synthetic import small_lm_config, small_model_config

ONE_EPISODE = torch.zeros(1, dtype=torch.long)
G1, G2 = torch.tensor([[3.0, -4.0]]), torch.tensor([[1.0, 2.0]])


def _two_updates(rule, cfg: AdversarialConfig, seg=ONE_EPISODE, grads=(G1, G2)) -> list[torch.Tensor]:
    """δ after each of two updates from δ_0 = 0 with the given gradients."""
    delta, mom, out = torch.zeros_like(grads[0]), Moments(torch.zeros_like(grads[0]), torch.zeros_like(grads[0])), []
    for g in grads:
        if rule is villa_update:
            delta = villa_update(delta, g, cfg, seg, int(seg.max()) + 1)
        elif rule is mat_update:
            delta, mom = mat_update(delta, g, mom, cfg, seg, int(seg.max()) + 1)
        else:
            delta, mom = reference_update(delta, g, mom, cfg)
        out.append(delta)
    return out


def test_mat_update_matches_hand_computed_two_steps() -> None:
    cfg = AdversarialConfig(eta=0.1, rho1=0.9, rho2=0.999, eps_num=1e-8, epsilon=10.0, step="scaled")
    d1, d2 = _two_updates(mat_update, cfg)
    # Step 1: m̂ = g1, v̂ = g1², Δ ∝ sign(g1) = (1, -1); normalised and scaled by η.
    np.testing.assert_allclose(d1.numpy(), [[0.1 / np.sqrt(2), -0.1 / np.sqrt(2)]], rtol=1e-6)
    # Step 2 by the paper's formulas, written out.
    m = 0.9 * (0.1 * np.array([3.0, -4.0])) + 0.1 * np.array([1.0, 2.0])
    v = 0.999 * (0.001 * np.array([9.0, 16.0])) + 0.001 * np.array([1.0, 4.0])
    step = 0.1 * (m / (1 - 0.9 ** 2)) / np.sqrt(v / (1 - 0.999 ** 2) + 1e-8)
    expected = d1.numpy()[0] + 0.1 * step / np.linalg.norm(step)
    np.testing.assert_allclose(d2.numpy()[0], expected, rtol=1e-5)
    np.testing.assert_allclose(d2.numpy()[0], [0.16634035, -0.09995047], rtol=1e-5)  # pinned


def test_mat_literal_step_is_unit_and_projected_on_the_episode_ball() -> None:
    d1, _ = _two_updates(mat_update, AdversarialConfig(eta=0.1, step="literal", epsilon=10.0))
    assert d1.norm().item() == pytest.approx(1.0, rel=1e-6)  # η cancels in the paper's literal formula
    d1, d2 = _two_updates(mat_update, AdversarialConfig(eta=0.1, step="literal", epsilon=0.5))
    assert d1.norm().item() == pytest.approx(0.5, rel=1e-6) and d2.norm().item() == pytest.approx(0.5, rel=1e-6)


def test_norms_and_projection_are_per_episode() -> None:
    seg = torch.tensor([0, 0, 1])
    grads = torch.tensor([[3.0, 0.0], [0.0, 4.0], [1.0, 1.0]])
    delta = villa_update(torch.zeros(3, 2), grads, AdversarialConfig(eta=1.0, epsilon=10.0, step="scaled"), seg, 2)
    np.testing.assert_allclose(delta.numpy(), [[0.6, 0.0], [0.0, 0.8], [2 ** -0.5, 2 ** -0.5]], rtol=1e-6)
    projected = project(torch.tensor([[3.0, 0.0], [0.0, 4.0], [0.1, 0.0]]), 1.0, seg, 2)
    np.testing.assert_allclose(projected.numpy(), [[0.6, 0.0], [0.0, 0.8], [0.1, 0.0]], rtol=1e-6)


def test_villa_update_is_normalised_gradient_ascent() -> None:
    d1, d2 = _two_updates(villa_update, AdversarialConfig(eta=0.1, epsilon=10.0, step="scaled"))
    np.testing.assert_allclose(d1.numpy(), [[0.06, -0.08]], rtol=1e-6)
    np.testing.assert_allclose(d2.numpy(), [[0.06 + 0.1 / np.sqrt(5), -0.08 + 0.2 / np.sqrt(5)]], rtol=1e-6)


def test_reference_update_matches_hand_computed_code_rule() -> None:
    cfg = AdversarialConfig(eta=0.1, rho1=0.9, rho2=0.999)  # the code uses rho1 for both moments
    d1, d2 = _two_updates(reference_update, cfg)
    # t=1: ĝ = (0.6, -0.8); m̂ = ĝ, v̂ = ĝ², written back; step = η m̂ / ‖v̂‖₂ (no elementwise sqrt).
    np.testing.assert_allclose(d1.numpy()[0], 0.1 * np.array([0.6, -0.8]) / np.sqrt(0.36 ** 2 + 0.64 ** 2), rtol=1e-6)
    # t=2: the corrected buffers are decayed again and corrected by 1 - 0.9² (the compounding bug).
    g2 = np.array([1.0, 2.0]) / np.sqrt(5)
    m = (0.9 * np.array([0.6, -0.8]) + 0.1 * g2) / 0.19
    v = (0.9 * np.array([0.36, 0.64]) + 0.1 * g2 ** 2) / 0.19
    np.testing.assert_allclose(d2.numpy()[0], d1.numpy()[0] + 0.1 * m / np.linalg.norm(v), rtol=1e-5)
    np.testing.assert_allclose(d2.numpy()[0], [0.16064938, -0.1940741], rtol=1e-5)  # pinned


@pytest.mark.parametrize("text,expected", [("l,g,s", ("l", "g", "s")), ("sl", ("l", "s")), ("none", ()),
                                           ("G", ("g",))])
def test_parse_perturb(text: str, expected: tuple) -> None:
    assert parse_perturb(text) == expected
    assert AdversarialConfig(perturb=text).perturb == expected


@pytest.mark.parametrize("kwargs", [{"alpha": 0}, {"optimizer": "adam"}, {"impl": "fast"}, {"perturb": ("x",)},
                                    {"rho1": 1.0}, {"epsilon": -1.0}, {"step": "big"},
                                    {"epsilon_ratio": 0.0}])
def test_bad_adversarial_config_names_the_field(kwargs: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        AdversarialConfig(**kwargs)
    with pytest.raises(ValueError, match="unknown perturbation"):
        parse_perturb("l,q")


@pytest.fixture(scope="module")
def model_and_batch(synthetic_shards):
    """Small model in eval mode (dropout off) and a batch of three episodes."""
    torch.manual_seed(0)
    split = load_split(synthetic_shards)
    lm, tok = build_tiny_lm([e.text for e in split.episodes], small_lm_config())
    model = SubgoalModel(small_model_config(), lm).eval()
    ds = EpisodeDataset(split)
    return model, Collator(tok)([ds[i] for i in range(3)])


def _grads(model: SubgoalModel, batch, cfg: AdversarialConfig) -> tuple[torch.Tensor, float]:
    model.zero_grad(set_to_none=True)
    result = adversarial_step(model, batch, cfg)
    flat = torch.cat([p.grad.flatten() if p.grad is not None else torch.zeros(p.numel()) for p in model.parameters()])
    return flat, result.loss


SUBSETS = [s for r in (1, 2, 3) for s in itertools.combinations("lgs", r)]


@pytest.mark.parametrize("optimizer", ["mat", "villa"])
@pytest.mark.parametrize("perturb", SUBSETS, ids=["".join(s) for s in SUBSETS])
def test_fused_equals_naive_gradients(model_and_batch, optimizer: str, perturb: tuple) -> None:
    model, batch = model_and_batch
    kw = {"perturb": perturb, "optimizer": optimizer, "alpha": 3, "step": "literal", "epsilon_ratio": 0.1}
    fused, loss_f = _grads(model, batch, AdversarialConfig(impl="fused", **kw))
    naive, loss_n = _grads(model, batch, AdversarialConfig(impl="naive", **kw))
    assert fused.norm() > 0
    assert ((fused - naive).norm() / naive.norm()).item() <= 1e-4
    assert loss_f == pytest.approx(loss_n, rel=1e-5)


def test_fused_equals_naive_for_reference_and_paper_defaults(model_and_batch) -> None:
    model, batch = model_and_batch
    for kw in ({"optimizer": "reference"}, {"optimizer": "mat"}, {"optimizer": "mat", "step": "scaled"}):  # α = 7
        fused, _ = _grads(model, batch, AdversarialConfig(impl="fused", **kw))
        naive, _ = _grads(model, batch, AdversarialConfig(impl="naive", **kw))
        assert ((fused - naive).norm() / naive.norm()).item() <= 1e-4


def test_perturbation_changes_the_gradient(model_and_batch) -> None:
    """MAT is not the clean step in disguise: the adversarial terms move the gradient."""
    model, batch = model_and_batch
    clean, _ = _grads(model, batch, AdversarialConfig(perturb=()))
    mat, loss = _grads(model, batch, AdversarialConfig(alpha=2))
    assert ((mat - 2 * clean).norm() / clean.norm()).item() > 1e-3  # L ≈ 2 L_cln at δ → 0
    assert loss > 0


def test_fused_runs_encoders_once_and_heads_per_pass(model_and_batch, monkeypatch) -> None:
    model, batch = model_and_batch
    calls = {"encode": 0, "heads": 0}
    for name in calls:
        original = getattr(model, name)

        def counted(*a, _orig=original, _name=name, **k):
            calls[_name] += 1
            return _orig(*a, **k)
        monkeypatch.setattr(model, name, counted)
    for impl, optimizer, encodes, heads in (("fused", "mat", 1, 8), ("naive", "mat", 8, 8),
                                            ("fused", "reference", 1, 7), ("naive", "reference", 7, 7),
                                            ("naive", "rdrop", 8, 8)):
        calls.update(encode=0, heads=0)
        _grads(model, batch, AdversarialConfig(alpha=7, impl=impl, optimizer=optimizer))
        assert calls == {"encode": encodes, "heads": heads}, (impl, optimizer)


@pytest.mark.parametrize("ratio", [0.1, 1e-3])
@pytest.mark.parametrize("impl", ["fused", "naive"])
def test_perturbation_survives_bf16_autocast(model_and_batch, ratio: float, impl: str) -> None:
    """Under CPU bf16 autocast (the CUDA path's simulation) the heads still see δ: the change of the
    action predictor's first layer between the clean and each perturbed pass is W·δ (cosine ≥ 0.99)."""
    model, batch = model_and_batch
    seen: list[tuple[torch.Tensor, torch.Tensor]] = []
    hook = model.action.a.register_forward_hook(lambda mod, inp, out: seen.append((inp[0].detach(), out.detach())))
    try:
        adversarial_step(model, batch, AdversarialConfig(alpha=3, epsilon_ratio=ratio, impl=impl), amp=torch.bfloat16)
    finally:
        hook.remove()
        model.zero_grad(set_to_none=True)
    (x0, y0), perturbed = seen[0], seen[1:]
    assert len(perturbed) == 3
    weight = model.action.a.weight.detach().float()
    for x, y in perturbed:
        intended = (x.float() - x0.float()) @ weight.T
        cos = F.cosine_similarity((y.float() - y0.float()).flatten(), intended.flatten(), dim=0).item()
        assert cos >= 0.99, cos


def test_defaults_perturb_each_embedding_by_the_ratio_and_none_by_nothing(model_and_batch) -> None:
    model, batch = model_and_batch
    from alfredmat.defaults import DEFAULT_EPSILON_RATIO as R

    res = adversarial_step(model, batch, AdversarialConfig())
    model.zero_grad(set_to_none=True)
    for k in "lgs":  # unit steps are longer than every radius here, so δ ends on its ε-ball
        assert getattr(res, f"delta_ratio_{k}") == pytest.approx(R, rel=1e-4)
    assert res.kl > 0 and res.adv_gain > 0
    res = adversarial_step(model, batch, AdversarialConfig(perturb="l,s", epsilon_ratio_s=0.3))
    model.zero_grad(set_to_none=True)
    assert (res.delta_ratio_l, res.delta_ratio_g) == (pytest.approx(R, rel=1e-4), 0.0)
    assert res.delta_ratio_s == pytest.approx(0.3, rel=1e-4)
    res = adversarial_step(model, batch, AdversarialConfig(perturb="none"))
    model.zero_grad(set_to_none=True)
    assert (res.delta_ratio_l, res.delta_ratio_g, res.delta_ratio_s, res.kl, res.adv_gain) == (0, 0, 0, 0, 0)


def test_rdrop_is_dropout_consistency_without_an_adversary(model_and_batch) -> None:
    _, batch = model_and_batch
    torch.manual_seed(0)
    lm, _ = build_tiny_lm(["a b"], small_lm_config())
    model = SubgoalModel(small_model_config(unet_dropout=0.5), lm).eval()  # HLSM's LingUNet dropout
    model.language = model_and_batch[0].language  # the batch's tokenizer
    assert AdversarialConfig(optimizer="rdrop").implementation == "naive"
    assert AdversarialConfig(optimizer="reference").implementation == "naive"  # the public code's estimator
    assert AdversarialConfig(optimizer="reference", impl="fused").implementation == "fused"
    with pytest.raises(ValueError, match="rdrop needs impl naive"):
        AdversarialConfig(optimizer="rdrop", impl="fused")
    model.train()
    try:
        torch.manual_seed(0)
        res = adversarial_step(model, batch, AdversarialConfig(optimizer="rdrop", alpha=2))
    finally:
        model.eval()
        model.zero_grad(set_to_none=True)
    assert (res.delta_ratio_l, res.delta_ratio_g, res.delta_ratio_s) == (0, 0, 0)
    assert res.kl > 0  # the passes differ by their dropout masks only
    res = adversarial_step(model, batch, AdversarialConfig(optimizer="rdrop", alpha=2))  # eval: no dropout
    model.zero_grad(set_to_none=True)
    assert res.kl == pytest.approx(0.0, abs=1e-10)


@pytest.mark.parametrize("kw", [{"perturb": ()}, {"optimizer": "mat", "alpha": 3, "epsilon_ratio": 0.1},
                                {"optimizer": "rdrop", "alpha": 2}, {"optimizer": "mat", "impl": "naive", "alpha": 2}],
                         ids=["hlsm", "mat", "rdrop", "mat-naive"])
def test_mask_head_on_labelled_rows_only_gives_the_gradients_of_all_rows(model_and_batch, monkeypatch, kw) -> None:
    """Training runs the LingUNet on the steps with a mask label only (not on Stop): the same loss and
    gradients as running it on every step, whose unlabelled rows the mask CE and KL multiply by 0."""
    import alfredmat.adversarial as adversarial

    model, batch = model_and_batch
    labelled = int(batch.has_mask.sum())
    assert 0 < labelled < len(batch.has_mask)
    decoded, decode = [], model.mask.decode

    def counting_decode(feats, phi_l):
        decoded.append(phi_l.shape[0])
        return decode(feats, phi_l)
    monkeypatch.setattr(model.mask, "decode", counting_decode)
    cfg = AdversarialConfig(**kw)
    subset, loss_subset = _grads(model, batch, cfg)
    assert decoded and set(decoded) == {labelled}
    monkeypatch.setattr(adversarial, "labelled_mask_rows", lambda b: None)  # every row, as before issue 25
    decoded.clear()
    every, loss_every = _grads(model, batch, cfg)
    assert set(decoded) == {len(batch.has_mask)}
    assert every.norm() > 0
    assert ((subset - every).norm() / every.norm()).item() <= 1e-5
    assert loss_subset == pytest.approx(loss_every, rel=1e-6)


def test_reference_runs_the_mask_head_on_every_row(model_and_batch, monkeypatch) -> None:
    """The public code's KL compares mask logits at unlabelled steps too, so `reference` keeps them."""
    model, batch = model_and_batch
    decoded, decode = [], model.mask.decode
    monkeypatch.setattr(model.mask, "decode", lambda feats, phi_l: decoded.append(phi_l.shape[0]) or decode(feats, phi_l))
    _grads(model, batch, AdversarialConfig(optimizer="reference", alpha=2))
    assert set(decoded) == {len(batch.has_mask)}
