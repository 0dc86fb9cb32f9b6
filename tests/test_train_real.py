"""Real-shard checks (slow; run with -m slow): preprocessed ALFRED shards train and predict.

The model trains on the real valid_seen shards (preprocessed from ../shared/alfred by the
`valid_shards` fixture; train's 21k episodes are not needed to see the loss fall) and predicts on
valid_unseen, which it has not seen.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from alfredmat.train import load_predictor, resolve_config, run

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def real_run(valid_shards: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("real") / "run"
    run(resolve_config(str(out), {"data.shards": str(valid_shards / "valid_seen"), "lm.name": "tiny",
                                  "data.limit_episodes": 400, "data.batch_size": 2, "max_steps": 200,
                                  "optim.lm_warmup_steps": 50, "device": "cpu", "progress": False}))
    return out


def test_tiny_lm_lowers_the_loss_on_real_shards(real_run: Path) -> None:
    clean = [json.loads(x)["clean"] for x in (real_run / "metrics.jsonl").read_text().splitlines()]
    assert len(clean) == 200 and np.mean(clean[-25:]) < 0.9 * np.mean(clean[:25])


def test_checkpoint_predicts_on_valid_unseen(real_run: Path, valid_shards: Path) -> None:
    from alfredmat.model import Collator, EpisodeDataset, load_split

    predictor = load_predictor(real_run)
    ds = EpisodeDataset(load_split(valid_shards / "valid_unseen", limit_episodes=40))
    batch = Collator(predictor.tokenizer)([ds[i] for i in range(len(ds))])
    predicted = predictor.teacher_forced_types(batch)
    accuracy = float((predicted == batch.type_target.numpy()).mean())
    assert accuracy > 1 / 8  # better than chance over the 8 subgoal types after 200 steps
