"""The demo's recipe: its settings are real train settings, and its evaluation subset is one annotation per
trial (checked against the generated split file, not against the selection code's own rule)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from alfredmat.demo import DemoConfig, train_overrides


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small generated mini-ALFRED (4 rooms, 3 trajectories each: 3 trials in each valid split)."""
    from alfredmat.synth.writer import SynthConfig
    from alfredmat.synth.writer import run as synth

    root = tmp_path_factory.mktemp("demo") / "alfred"
    synth(SynthConfig(root, scenes=4, episodes_per_scene=3, seed=1))
    return root


def test_demo_config_refuses_nonpositive_sizes() -> None:
    for field in ("epochs", "batch_size", "alpha", "eval_every", "threads", "jobs"):
        with pytest.raises(ValueError, match="at least 1"):
            DemoConfig(**{field: 0})


def test_train_overrides_are_train_settings(tmp_path: Path) -> None:
    """Every key resolves to a TrainConfig field with the demo's value (an unknown key would be refused)."""
    from alfredmat.train import resolve_config

    cfg = DemoConfig()
    tc = resolve_config(str(tmp_path / "run"), train_overrides(cfg, tmp_path / "shards", "l,g,s"))
    assert (tc.lm.name, tc.lm.frozen, tc.model.lm_frozen) == (cfg.lm, cfg.lm_frozen, cfg.lm_frozen)
    assert (tc.data.batch_size, tc.epochs, tc.optim.lr) == (cfg.batch_size, cfg.epochs, cfg.lr)
    assert (tc.adversarial.alpha, tc.data.shards) == (cfg.alpha, str(tmp_path / "shards" / "train"))


def test_eval_subset_is_one_annotation_per_trial(synth_root: Path) -> None:
    """DemoConfig.eval_every picks each trial of a split exactly once (oct21.json lists 3 annotations per trial)."""
    from alfredmat.alfred.splits import AlfredRoot
    from alfredmat.evaluate.job import select_episodes

    splits = json.loads((synth_root / "data" / "splits" / "oct21.json").read_text())
    for split in ("valid_seen", "valid_unseen"):
        trials = {e["task"] for e in splits[split]}
        picked = select_episodes(AlfredRoot.find(synth_root).episodes(split), DemoConfig().eval_every)
        assert sorted(e.task for e in picked) == sorted(trials), split


def test_demo_data_asks_held_out_rooms_only_for_trained_targets(tmp_path: Path) -> None:
    """The demo's mini-ALFRED (its scenes, episodes, targets_per_kind and seed): every valid_unseen task's
    object_target was the target of some training task (read from the written traj_data.json files)."""
    import glob

    from alfredmat.synth.writer import SynthConfig
    from alfredmat.synth.writer import run as synth

    cfg = DemoConfig()
    synth(SynthConfig(tmp_path, cfg.scenes, cfg.episodes_per_scene, cfg.seed, cfg.targets_per_kind))
    targets = {split: {json.loads(Path(f).read_text())["pddl_params"]["object_target"]
                       for f in glob.glob(str(tmp_path / "data" / "json_2.1.0" / split / "*" / "*" / "traj_data.json"))}
               for split in ("train", "valid_unseen")}
    assert targets["valid_unseen"] and targets["valid_unseen"] <= targets["train"]


def test_learning_table_reads_the_first_and_last_tenth(tmp_path: Path) -> None:
    """20 logged steps: the first tenth is steps 1-2, the last 19-20; the held-out accuracy is results.json's."""
    from alfredmat.demo import learning_table

    run = tmp_path / "hlsm"
    (run / "eval" / "valid_unseen").mkdir(parents=True)
    (run / "metrics.jsonl").write_text("".join(json.dumps({"step": k, "clean": 10.0 - k / 4, "loss": 99.0,
                                                           "type_acc": k / 50}) + "\n" for k in range(1, 21)))
    (run / "eval" / "valid_unseen" / "results.json").write_text(json.dumps({"teacher_forced": {"type_accuracy": 0.5}}))
    other = tmp_path / "mat-a7"
    other.mkdir()
    (other / "metrics.jsonl").write_text(json.dumps({"step": 1, "clean": 3.0, "type_acc": 0.25}) + "\n")
    rows = learning_table([run, other]).splitlines()
    assert rows[-2] == "| hlsm | 20 | 9.62 → 5.12 | 0.030 → 0.390 | 0.500 |"  # (9.75+9.5)/2, (5.25+5)/2; 1.5/50, 19.5/50
    assert rows[-1] == "| mat-a7 | 1 | 3.00 → 3.00 | 0.250 → 0.250 | — |"  # one step is both tenths; not evaluated
