"""The faster paths give the same results as the plain ones (issue 25): evaluation over worker processes,
the predictor's single mask pass, the camera's visibility test, and the encoder split of training.

Each is compared with an independent computation of the same thing: the sequential evaluation loop,
the full model's two passes, the step without the shortcut.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from alfredmat.evaluate.job import EvalConfig, run


@pytest.fixture(scope="module")
def synth_run(tiny_alfred: tuple[Path, Path], tmp_path_factory) -> Path:
    """A tiny-LM model trained a few steps on the generated mini-ALFRED (it acts, some episodes succeed)."""
    from alfredmat.train import resolve_config
    from alfredmat.train import run as train

    out = tmp_path_factory.mktemp("synth-run") / "tiny"
    cfg = resolve_config(str(out), {"data.shards": str(tiny_alfred[1] / "train"), "lm.name": "tiny",
                                    "adversarial.perturb": "none", "max_steps": 8, "data.batch_size": 2,
                                    "progress": False, "seed": 0})
    train(cfg)
    return out


@pytest.mark.parametrize("perception", ["oracle", "high"])
def test_parallel_evaluation_equals_the_sequential_one(synth_run, tiny_alfred, tmp_path, perception) -> None:
    """Two worker processes write episodes.jsonl byte for byte as one process does (and the same results)."""
    root = str(tiny_alfred[0])
    out = {}
    for workers in (1, 2):
        cfg = EvalConfig(root, "unseen", str(tmp_path / f"w{workers}"), "model", run=str(synth_run),
                         perception=perception, perception_seed=4, shards=str(tiny_alfred[1] / "valid_unseen"))
        out[workers] = run(cfg, workers=workers)
    seq = (tmp_path / "w1" / "episodes.jsonl").read_bytes()
    assert len(seq.splitlines()) >= 6
    assert (tmp_path / "w2" / "episodes.jsonl").read_bytes() == seq
    for k in ("successes", "failures", "per_subgoal_f1", "teacher_forced"):
        assert out[1][k] == out[2][k]
    if perception != "oracle":  # the noise really acted (so the seeding per episode was exercised)
        assert out[1]["perception"]["totals"]["missed"] > 0


def test_parallel_evaluation_resumes_like_the_sequential_one(synth_run, tiny_alfred, tmp_path) -> None:
    """A run started sequentially and finished with workers equals one sequential run."""
    root = str(tiny_alfred[0])
    cfg = lambda out, limit=None: EvalConfig(root, "unseen", str(out), "model", run=str(synth_run), limit=limit,
                                            shards=str(tiny_alfred[1] / "valid_unseen"))
    run(cfg(tmp_path / "ref"))
    run(cfg(tmp_path / "mix", limit=2))
    run(cfg(tmp_path / "mix"), workers=2)
    assert (tmp_path / "mix" / "episodes.jsonl").read_bytes() == (tmp_path / "ref" / "episodes.jsonl").read_bytes()


def _two_pass_reference(predictor, instruction, history, state):
    """The predictor as it was: the whole model on the BEV without a proposal (type, argument), then the
    whole model again with the chosen proposal (mask); argmax choices."""
    from alfredmat.alfred.vocab import SUBGOAL_TYPES
    from alfredmat.model.features import PROPOSAL_OFFSET, class_occupancy, voxel_cells

    model = predictor.model
    batch = predictor._batch(instruction, history, state)
    with torch.no_grad():
        out = model.heads(model.encode(batch), batch)
        type_probs = torch.softmax(out.type_logits[0], -1).numpy()
        t = int(np.argmax(type_probs))
        arg_probs = torch.softmax(out.arg_logits[0, t], -1).numpy()
        a = 0 if SUBGOAL_TYPES[t] == "Stop" else int(np.argmax(arg_probs))
        occupied = class_occupancy(state.state_voxels, state.state_classes, a) if a else np.zeros(0, np.int64)
        batch.bev[0, PROPOSAL_OFFSET + t].view(-1)[torch.from_numpy(voxel_cells(occupied))] = 1.0
        mask = torch.softmax(model(batch).mask_logits[0], -1).numpy()
    return type_probs, arg_probs, mask


def test_predictor_single_mask_pass_equals_the_full_model_twice(synth_run, tiny_alfred) -> None:
    """predict() skips the discarded mask pass and caches φ_l: its numbers are the full model's, bit for bit."""
    from alfredmat.alfred.vocab import ARGUMENT_CLASSES, SUBGOAL_TYPES
    from alfredmat.model.predict import PastSubgoal, StateView
    from alfredmat.model.shards import load_split
    from alfredmat.train.checkpoint import load_predictor

    predictor = load_predictor(synth_run)
    split = load_split(tiny_alfred[1] / "valid_unseen")
    sg = split.subgoals
    checked = 0
    for ep in split.episodes[:3]:
        history: list[PastSubgoal] = []
        for r in range(ep.start, ep.stop):
            state = StateView(sg.state_voxels.row(r).astype(np.int64), sg.state_classes.row(r).astype(np.int64),
                              ARGUMENT_CLASSES[int(sg.held[r])] if int(sg.held[r]) else "",
                              sg.state_floor.row(r).astype(np.int64))
            pred = predictor.predict(ep.text, history, state)
            type_probs, arg_probs, mask = _two_pass_reference(predictor, ep.text, history, state)
            assert np.array_equal(pred.type_probs, type_probs) and np.array_equal(pred.arg_probs, arg_probs)
            assert np.array_equal(pred.mask_2d.ravel(), mask)
            history.append(PastSubgoal(SUBGOAL_TYPES[int(sg.action[r])], ARGUMENT_CLASSES[int(sg.argument[r])],
                                       sg.mask_voxels.row(r).astype(np.int64)))
            checked += 1
    assert checked >= 6


def _inline_encode(self, batch, mask_rows=None):
    """SubgoalModel.encode as it was before issue 25 (no encode_vectors), on the same BEV rows."""
    phi_l = self.language(batch.input_ids, batch.attention_mask, batch.texts)
    hist = self.history(batch.hist_types, batch.hist_args)
    emb = {"l": phi_l[batch.episode_of], "g": hist[batch.episode_of, batch.step_of], "s": self.state(batch.state)}
    bev = batch.bev if mask_rows is None else batch.bev[mask_rows]
    emb.update({f"bev{i}": f for i, f in enumerate(self.mask.features(bev))})
    return emb


def _train_state(shards: Path, out: Path, perturb: str, **extra) -> dict[str, torch.Tensor]:
    """Train a few steps (MAT or HLSM, tiny LM, one thread) and return the checkpoint's tensors."""
    from alfredmat.train import resolve_config
    from alfredmat.train import run as train
    from alfredmat.train.checkpoint import read_checkpoint

    cfg = resolve_config(str(out), {"data.shards": str(shards), "lm.name": "tiny", "adversarial.perturb": perturb,
                                    "adversarial.alpha": 3, "max_steps": 6, "data.batch_size": 2,
                                    "progress": False, "seed": 1, **extra})
    train(cfg)
    payload = read_checkpoint(out)
    tensors = dict(payload["model"])
    for k, v in payload["optimizer"]["state"].items():
        tensors.update({f"opt.{k}.{name}": t for name, t in v.items() if torch.is_tensor(t)})
    return tensors


@pytest.mark.parametrize("perturb", ["l,g,s", "none"])
def test_training_shortcuts_give_bit_identical_checkpoints(synthetic_shards, tmp_path, monkeypatch, perturb) -> None:
    """The encoder split (encode_vectors, shared with the predictor) gives the checkpoint of the inline
    encode it replaced, bit for bit (weights and Adam moments after MAT or HLSM steps)."""
    from alfredmat.model.subgoal import SubgoalModel

    torch.set_num_threads(1)
    new = _train_state(synthetic_shards, tmp_path / "new", perturb)
    monkeypatch.setattr(SubgoalModel, "encode", _inline_encode)
    old = _train_state(synthetic_shards, tmp_path / "old", perturb)
    assert new.keys() == old.keys() and len(new) > 20
    differ = [k for k in new if not torch.equal(new[k], old[k])]
    assert not differ, f"{len(differ)} tensors differ, e.g. {differ[:3]}"


def test_in_view_equals_the_projection_formula() -> None:
    """Camera.in_view (no intermediate stacks) passes exactly the points that project() and
    np.linalg.norm let through, on the 0.25 m lattice where borderline points are common."""
    from alfredmat.alfred.geometry import IMAGE_SIZE, VIEW_DEPTH_M, Camera, Pose

    rng = np.random.default_rng(0)
    seen = 0
    for _ in range(300):
        cam = Camera(Pose(float(rng.integers(-20, 20)) * 0.25, float(rng.integers(-20, 20)) * 0.25,
                          int(rng.integers(0, 4)) * 90, int(rng.integers(-2, 5)) * 15), 0.9)
        pts = np.round(rng.uniform(-6, 6, size=(200, 3)) * 4) / 4
        uv, depth = cam.project(pts)
        ref = ((uv >= 0).all(1) & (uv < IMAGE_SIZE).all(1) & (depth > 0)
               & (np.linalg.norm(pts - cam.centre, axis=1) <= VIEW_DEPTH_M))
        assert np.array_equal(cam.in_view(pts), ref)
        seen += int(ref.sum())
    assert seen > 1000


# --- the LingUNet's CPU-friendly form (issue 25) -------------------------------------------------------------
def _reference_decode(net, feats: list[torch.Tensor], phi_l: torch.Tensor) -> torch.Tensor:
    """The up path written with the modules' own forward calls: einsum kernels, biased transposed
    convolutions summed per part, nn.InstanceNorm2d and the 1 × 1 nn.Conv2d (the form before issue 25)."""
    import torch.nn.functional as F

    skips = []
    for kern, f in zip(net.kernels, feats):
        kernel = kern.proj(F.normalize(phi_l, dim=-1)).view(-1, kern.c_out, kern.c_in)
        skips.append(torch.einsum("nchw,ndc->ndhw", f, kernel))
    y = net.norm3(F.leaky_relu(net.up3(skips[2])))
    y = net.norm2(F.leaky_relu(net.up2(y) + net.up2_skip(skips[1])))
    y = F.leaky_relu(net.up1(y) + net.up1_skip(skips[0]))
    return net.out(y).flatten(1)


def _reference_features(net, bev: torch.Tensor) -> list[torch.Tensor]:
    """The down path with the modules' own calls (no dropout: eval mode)."""
    import torch.nn.functional as F

    x, feats = bev, []
    for block in net.down:
        x = block.norm(F.leaky_relu(block.conv2(F.leaky_relu(block.conv1(x)))))
        feats.append(x)
    return feats


def test_lingunet_equals_the_module_by_module_computation() -> None:
    """Features, mask logits and their gradients equal the plain modules' computation (to fp32 rounding)."""
    from alfredmat.model import ModelConfig
    from alfredmat.model.heads import LingUNet

    torch.manual_seed(0)
    net = LingUNet(ModelConfig()).eval()
    for p in net.parameters():  # non-zero biases everywhere, so a dropped or doubled bias shows
        torch.nn.init.normal_(p, std=0.2)
    bev = (torch.rand(5, ModelConfig().bev_channels, 61, 61) < 0.1).float()
    phi = torch.randn(5, 128, requires_grad=True)
    feats = net.features(bev)
    ref_feats = _reference_features(net, bev)
    for f, r in zip(feats, ref_feats):
        torch.testing.assert_close(f, r, rtol=1e-5, atol=1e-5)
    fast, ref = net.decode(feats, phi), _reference_decode(net, ref_feats, phi)
    torch.testing.assert_close(fast, ref, rtol=1e-4, atol=1e-4)
    weights = torch.randn_like(ref)
    grads = [torch.autograd.grad((out * weights).sum(), [phi, net.up1.bias, net.up1_skip.weight, net.out.weight])
             for out in (fast, ref)]
    for g_fast, g_ref in zip(*grads):
        torch.testing.assert_close(g_fast, g_ref, rtol=1e-4, atol=1e-4)


def test_half_dropout_keeps_each_element_independently_with_probability_one_half() -> None:
    """The kept fraction, the values, the independence of neighbouring bits, the layout and the seeding."""
    from alfredmat.model.heads import half_dropout

    torch.manual_seed(3)
    x = torch.rand(8, 23, 61, 61).add_(0.5).contiguous(memory_format=torch.channels_last)
    torch.manual_seed(4)
    y = half_dropout(x)
    kept = y != 0
    assert y.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(y[kept], 2 * x[kept])
    n = kept.numel()
    assert abs(kept.float().mean().item() - 0.5) < 4 * 0.5 / n ** 0.5  # 4 standard errors
    flat = kept.permute(0, 2, 3, 1).reshape(-1).float()  # memory order: neighbours share a random byte
    for lag in (1, 7, 8, 9):
        agree = (flat[lag:] == flat[:-lag]).float().mean().item()
        assert abs(agree - 0.5) < 4 * 0.5 / n ** 0.5, (lag, agree)
    torch.manual_seed(4)
    torch.testing.assert_close(half_dropout(x), y)


def test_keep_freed_memory_keeps_a_freed_large_block_in_the_heap() -> None:
    """glibc's own counters (mallinfo2), in a fresh process: a freed 16 MB block stays in the heap."""
    import subprocess
    import sys

    probe = """
import ctypes, sys
from alfredmat.util.memory import keep_freed_memory
class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                             "fsmblks", "uordblks", "fordblks", "keepcost")]
libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = Info
if sys.argv[1] == "on":
    assert keep_freed_memory()
libc.malloc.restype = ctypes.c_void_p
block = libc.malloc(16 * 1024 * 1024)
libc.free(ctypes.c_void_p(block))
print(libc.mallinfo2().fordblks)
"""
    free_bytes = {mode: int(subprocess.run([sys.executable, "-c", probe, mode], capture_output=True, text=True,
                                            check=True).stdout) for mode in ("off", "on")}
    assert free_bytes["on"] >= 16 * 1024 * 1024 > free_bytes["off"], free_bytes


def test_map_kept_per_pose_equals_looking_again_at_every_step() -> None:
    """The runner skips the floor test at a pose it has stood at and reuses the objects in view at a pose
    since the last interaction; the map equals one built by testing every view from scratch."""
    from sim_helpers import oid, runner, tiny_world

    from alfredmat.alfred.observe import visible

    w = tiny_world()
    r = runner(w, observe=True)
    floor_xz = np.array(sorted(w.floor), dtype=np.float64) * 0.25
    floor_pts = np.column_stack([floor_xz[:, 0], np.zeros(len(floor_xz)), floor_xz[:, 1]])
    floor_flat = r.grid.flat_cells_2d(floor_xz)
    ref_floor: set[int] = set()
    ref_seen: dict[str, tuple[str, tuple[float, ...]]] = {}

    def look_from_scratch() -> None:
        cam = w.camera()
        cells = floor_flat[cam.in_view(floor_pts)]
        ref_floor.update(int(c) for c in cells if c >= 0)
        ids = [i for i in w.objects if i not in w.removed and not w.in_hand(i)]
        pos = np.array([w.objects[i].position for i in ids])
        for i in visible(cam, ids, pos, {i for i in ids if w.hidden(i)}):
            ref_seen[i] = (w.objects[i].object_type, tuple(w.objects[i].position))

    look_from_scratch()
    walk = ["RotateLeft_90"] * 4 + ["MoveAhead_25", "RotateRight_90", "RotateLeft_90", "LookDown_15", "LookUp_15"] \
        + ["RotateLeft_90"] * 4
    for a in walk:
        r.step(a)
        look_from_scratch()
    r.step("OpenObject", oid(w, "Fridge"))  # an interaction: the mug comes into view from a pose seen before
    look_from_scratch()
    for a in ["RotateLeft_90"] * 4:
        r.step(a)
        look_from_scratch()
    assert r.seen is not None
    assert r.seen.floor == ref_floor
    assert {k: (t, tuple(p)) for k, (t, p) in r.seen.seen.items()} == ref_seen
    assert oid(w, "Mug") in ref_seen  # the interaction mattered: a stale view would have missed it


def test_cached_path_to_a_cell_is_the_breadth_first_search() -> None:
    from alfredmat.alfred.geometry import Pose
    from alfredmat.sim.navigation import nearest_goal, path_to_cell

    cells = frozenset((i, j) for i in range(9) for j in range(9)) - {(4, j) for j in range(1, 9)}
    for start, goal in [((0, 0, 0), (8, 8)), ((8, 8, 3), (0, 0)), ((2, 5, 1), (6, 2))]:
        found = nearest_goal(cells, Pose(start[0] * 0.25, start[1] * 0.25, start[2] * 90, 30),
                             lambda s, g=goal: s[:2] == g)
        assert found is not None
        assert path_to_cell(cells, start, goal) == (found[0], tuple(found[1]))
