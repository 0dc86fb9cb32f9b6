"""`alfredmat viz`: the recording changes nothing, one video frame per step, a summary naming every subgoal."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from sim_helpers import oid, runner
from typer.testing import CliRunner

from alfredmat.cli import app
from alfredmat.evaluate.job import EvalConfig, run
from alfredmat.sim.loop import run_episode
from alfredmat.sim.policy import STOP_SUBGOAL, EpisodeContext, Subgoal
from alfredmat.sim.recording import Recorder
from alfredmat.viz import draw_frame, summary_lines, write_summary, write_video


def _frames(video: Path) -> int:
    cap = cv2.VideoCapture(str(video))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


@pytest.fixture(scope="module")
def expert_eval(alfred_root: Path, tmp_path_factory) -> Path:
    """An expert evaluation of the first 3 valid_unseen episodes (its episodes.jsonl is the reference)."""
    out = tmp_path_factory.mktemp("eval") / "expert"
    run(EvalConfig(str(alfred_root), "unseen", str(out), "expert", limit=3))
    return out


def test_viz_reruns_the_recorded_episode_one_frame_per_step(expert_eval: Path, tmp_path: Path) -> None:
    line = json.loads((expert_eval / "episodes.jsonl").read_text().splitlines()[2])
    res = CliRunner().invoke(app, ["viz", "--eval", str(expert_eval), "--index", "2", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "equals episodes.jsonl" in res.output
    stem = f"{line['trial']}_{line['repeat_idx']}"
    video, png = tmp_path / f"{stem}.mp4", tmp_path / f"{stem}.png"
    assert _frames(video) == line["path_len"] > 4  # the opening spin and the expert's walk, one frame each
    assert png.stat().st_size > 10_000 and cv2.imread(str(png)) is not None
    by_name = CliRunner().invoke(app, ["viz", "--eval", str(expert_eval), "--episode",
                                       f"{line['trial']}:{line['repeat_idx']}", "--out", str(tmp_path / "b")])
    assert by_name.exit_code == 0 and _frames(tmp_path / "b" / f"{stem}.mp4") == line["path_len"]


def test_summary_names_every_subgoal(expert_eval: Path, alfred_root: Path) -> None:
    from alfredmat.alfred.inventory import inventory_for
    from alfredmat.alfred.splits import AlfredRoot
    from alfredmat.alfred.trajectory import read_trajectory
    from alfredmat.evaluate.job import evaluate_episode
    from alfredmat.sim.expert import expert_subgoals

    ar = AlfredRoot.find(alfred_root)
    ep = ar.episodes("valid_unseen")[1]
    cfg = EvalConfig(str(alfred_root), "unseen", "unused", "expert")
    inv = inventory_for(ar.root)
    rec_plain = evaluate_episode(ar, ep, cfg, None, inv)
    recorder = Recorder()
    assert evaluate_episode(ar, ep, cfg, None, inv, recorder=recorder) == rec_plain  # watching changes nothing
    rec = recorder.recording
    plan = expert_subgoals(read_trajectory(ar.traj_path(ep.split, ep.task)))
    lines = summary_lines(rec)
    assert len(rec.subgoals) == len(plan) + 1 == rec_plain["subgoals"] + 1  # the plan, then Stop
    for k, sg in enumerate(plan):
        assert any(ln.startswith(f"{k + 1}. {sg.action} {sg.object_class} ") and ln.endswith(" ok") for ln in lines)
    assert lines[-1] == f"{len(plan) + 1}. Stop"
    gc = f"met {rec_plain['completed_goal_conditions']} / {rec_plain['total_goal_conditions']}"
    assert any(gc in ln for ln in lines)


class _MaskPolicy:
    """Picks up the apple through a mask on its voxel, then tries a missing class, then stops."""

    observes = True

    def __init__(self, mask: np.ndarray) -> None:
        self.queue = [Subgoal("PickupObject", "Apple", mask=mask), Subgoal("PickupObject", "Watch"), STOP_SUBGOAL]

    def reset(self, ctx: EpisodeContext) -> None:
        pass

    def next_subgoal(self, obs) -> Subgoal:
        return self.queue.pop(0)


def test_recording_of_a_masked_subgoal_and_a_failure(tmp_path: Path) -> None:
    r = runner(observe=True, explore_steps=12)
    apple = r.world.objects[oid(r.world, "Apple")]
    mask = np.zeros(61 * 61 * 10, np.float32)
    mask[r.grid.flat(np.array([apple.position]))[0]] = 1.0
    recorder = Recorder()
    policy = recorder.attach(r, _MaskPolicy(mask), SimpleNamespace(task_id="tiny"), "pick up the apple")
    outcomes = run_episode(r, policy, EpisodeContext("tiny", 0, "pick up the apple"))
    recorder.finish(outcomes, {"repeat_idx": 0, "path_len": r.steps, "failures": r.failures,
                               "completed_goal_conditions": 0, "total_goal_conditions": 1})
    rec = recorder.recording
    assert len(rec.frames) == r.steps and [f.step for f in rec.frames] == list(range(1, r.steps + 1))
    pick, watch, stop = rec.subgoals
    ix, iz = int(pick.target_cell[0]), int(pick.target_cell[1])
    assert pick.success and pick.object_id == apple.object_id and pick.mask_2d[ix, iz] == 1.0
    assert pick.mask_2d.sum() == 1.0 and watch.mask_2d is None
    assert watch.success is False and watch.reason == "no Watch to act on" and stop.action == "Stop"
    assert rec.frames[-1].held == "Apple" and r.failures == 1  # the Watch failed without a step
    assert draw_frame(rec, len(rec.frames) - 1, [f.agent[:2] for f in rec.frames]).shape == (548, 1024, 3)
    assert write_video(rec, tmp_path / "t.mp4") == r.steps == _frames(tmp_path / "t.mp4")
    lines = write_summary(rec, tmp_path / "t.png")
    assert lines[4:] == [f"1. PickupObject Apple [{apple.object_id}] ok",
                         "2. PickupObject Watch FAILED: no Watch to act on", "3. Stop"]


def test_viz_errors_are_one_line(expert_eval: Path, alfred_root: Path, tmp_path: Path) -> None:
    cli = CliRunner()
    cases = {
        ("--eval", str(expert_eval), "--episode", "trial_nope:0"): "no episode trial_nope:0 in valid_unseen",
        ("--eval", str(expert_eval), "--index", "99999"): "--index 99999: valid_unseen has 821 episodes",
        ("--eval", str(tmp_path / "none"), "--index", "0"): "no config.toml",
        ("--run", str(tmp_path / "none"), "--alfred-root", str(alfred_root), "--index", "0"): "no such run directory",
        ("--policy", "expert", "--index", "0"): "--alfred-root is required",
        ("--eval", str(expert_eval)): "exactly one of --episode",
    }
    for args, why in cases.items():
        res = cli.invoke(app, ["viz", *args, "--out", str(tmp_path / "o")])
        assert res.exit_code == 2 and why in res.output and len(res.output.strip().splitlines()) == 1, (args, res.output)
    tampered = tmp_path / "tampered"
    tampered.mkdir()
    (tampered / "config.toml").write_text((expert_eval / "config.toml").read_text())
    lines = (expert_eval / "episodes.jsonl").read_text().splitlines()
    bad = json.loads(lines[0]) | {"path_len": 7}
    (tampered / "episodes.jsonl").write_text(json.dumps(bad) + "\n")
    res = cli.invoke(app, ["viz", "--eval", str(tampered), "--index", "0", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "differs from episodes.jsonl: path_len" in res.output
