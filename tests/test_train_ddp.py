"""Data parallelism: two gloo ranks on CPU give the single-process gradients of the same global batch."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from alfredmat.adversarial import AdversarialConfig, adversarial_step
from alfredmat.model import Collator, EpisodeDataset, SubgoalModel, load_split
from alfredmat.model.language import build_tiny_lm
from alfredmat.model.synthetic import small_lm_config, small_model_config
from alfredmat.train import allreduce_gradients, resolve_config, run

ADV = AdversarialConfig(alpha=3, step="literal")
GLOBAL_EPISODES = [0, 1, 2, 3]


def _model_and_batch(shards: str):
    """The same seeded model and global batch in every process."""
    torch.manual_seed(0)
    split = load_split(shards)
    lm, tok = build_tiny_lm([e.text for e in split.episodes], small_lm_config())
    model = SubgoalModel(small_model_config(), lm).eval()
    ds = EpisodeDataset(split)
    return model, Collator(tok)([ds[i] for i in GLOBAL_EPISODES])


def _flat_grads(model: SubgoalModel) -> torch.Tensor:
    return torch.cat([p.grad.flatten() for p in model.parameters() if p.grad is not None])


def _rank_worker(rank: int, world: int, shards: str, store: str, out: str) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{store}", rank=rank, world_size=world)
    model, batch = _model_and_batch(shards)
    mine = GLOBAL_EPISODES[rank::world]
    adversarial_step(model, batch.select(mine), ADV)
    allreduce_gradients(list(model.parameters()), world)
    if rank == 0:
        torch.save(_flat_grads(model), out)
    dist.barrier()  # no rank tears gloo down while another still uses it
    dist.destroy_process_group()
    # Skip the interpreter's finalisation: gloo threads still alive then abort the process (seen twice
    # under load, SIGABRT after this rank's work was done); the result file is already written.
    os._exit(0)


def test_two_ranks_match_single_process_gradients(tmp_path, synthetic_shards) -> None:
    out = tmp_path / "grads.pt"
    mp.spawn(_rank_worker, args=(2, str(synthetic_shards), str(tmp_path / "store"), str(out)), nprocs=2)
    model, batch = _model_and_batch(str(synthetic_shards))
    adversarial_step(model, batch, ADV)
    single, ranks = _flat_grads(model), torch.load(out)
    assert ((ranks - single).norm() / single.norm()).item() <= 1e-5


def test_torchrun_two_processes_match_single_process(tmp_path, synthetic_shards) -> None:
    """The real entry point under torchrun: same losses as one process on the same global batches."""
    small = tmp_path / "small.toml"
    small.write_text("[model]\nunet_channels = 8\nunet_up_channels = 8\ndropout = 0.0\nunet_dropout = 0.0\n"
                     "[lm.tiny]\nhidden = 32\nlayers = 1\nintermediate = 64\ndropout = 0.0\n")
    args = ["--shards", str(synthetic_shards), "--lm", "tiny", "--batch-size", "2", "--max-steps", "3",
            "--alpha", "2", "--device", "cpu", "--no-progress", "--config", str(small)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "alfredmat", "train", "--out", str(tmp_path / "ddp"), *args]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run(resolve_config(str(tmp_path / "one"), {"data.shards": str(synthetic_shards), "lm.name": "tiny",
                                                 "data.batch_size": 2, "max_steps": 3, "adversarial.alpha": 2,
                                                 "device": "cpu", "progress": False}, str(small)))
    read = lambda d: [json.loads(x) for x in (tmp_path / d / "metrics.jsonl").read_text().splitlines()]
    ddp, one = read("ddp"), read("one")
    assert [m["episodes"] for m in ddp] == [2, 2, 2]
    for a, b in zip(ddp, one):
        assert a["loss"] == pytest.approx(b["loss"], rel=1e-5) and a["clean"] == pytest.approx(b["clean"], rel=1e-5)
    assert sorted(p.name for p in (tmp_path / "ddp" / "checkpoints").iterdir()) == ["last", "step_00000003"]
